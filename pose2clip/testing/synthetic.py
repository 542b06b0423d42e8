"""Synthetic feature shards whose targets are a known smooth function of the pose.

They stand in for rendered shards where a learning check must be fast and its answer known.
Each view's "feature" is a fixed random function of the body's geometry seen from that view
(the body turned about the vertical axis, as the renderer's five views are), so the target
depends on the pose, not on how its angles are written, and the views differ as real views do.
Two teachers (:data:`TEACHERS`):

- ``"smooth"``: a random two-layer network of the joint positions and the pelvis height, plus
  a common offset as real CLIP features share one. Its cosines are all high and nearly flat
  among similar poses (two arms-up poses, raised forward or sideways: 0.994 and 0.996), and it
  cannot see a limb's twist about its own bone.
- ``"kernel"``: random Fourier features (Rahimi and Recht) of body points: the joints and, on
  each joint's frame, points 10 cm along its x and z axes (a twist moves them, as it turns a
  rendered body's surface), relative to the pelvis. The cosine of two poses' features is then
  close to ``exp(-d^2 / (2 s^2))``, ``d`` the distance between their point sets and ``s``
  :data:`KERNEL_SCALE`: 1 for the same pose, falling with every body point's displacement, and
  still sloping from the rest pose to one with both arms raised (``d^2`` about 14 m^2: the 72
  points move). Each view has its own random
  features, so the views' mean feature keeps that cosine (with shared ones, a pose's view turned
  by 90 degrees would match the other pose's front view: an arm raised forward would look
  like one raised sideways). It is the teacher a pose imitation check needs: the reward's
  optimum among reachable poses is the goal.
- a Pose2CLIP checkpoint directory (:func:`checkpoint_features`): each view's feature is the
  checkpoint's raw prediction for the pose turned by the view's angle about the vertical axis.
  With a checkpoint distilled from real CLIP features (e.g. the GROVE authors' models converted
  by ``pose2clip import-reference``) the shards carry real CLIP geometry, and their attributes
  name that checkpoint's CLIP model, so a fit on them gets its text tower.

Shards follow pose2clip.formats.shards exactly.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from pose2clip.formats.canonical import PoseSequence, canonicalize, root_height
from pose2clip.formats.shards import write_index, write_shard
from pose2clip.render.rig import VIEW_YAWS_DEG
from pose2clip.skeleton import forward_kinematics
from pose2clip.testing.generator import random_motion


#: The synthetic teachers (module docstring).
TEACHERS = ("smooth", "kernel")
#: Length scale (m) of the kernel teacher's Gaussian kernel. (Mixtures of scales, 0.75 to 4 m, split the
#: features into blocks, whose random-feature noise, about 1/sqrt(2 * block width), then changed which of
#: two early arm raises the teacher preferred from one seed to the next.)
KERNEL_SCALE = 2.0
#: Distance (m) of the kernel teacher's axis points from their joint.
AXIS_POINT_OFFSET = 0.1


def synthetic_features(root_orient: np.ndarray, body_pose: np.ndarray, height: np.ndarray, dim: int = 512,
                       seed: int = 0, views: tuple[float, ...] = VIEW_YAWS_DEG, teacher: str = "smooth") -> np.ndarray:
    """Features (N, V, dim) float32 of each pose seen from each view, by ``teacher``.

    ``"smooth"``: ``c + W2 tanh(W1 p_v)``, ``p_v`` the 24 joints relative to the pelvis turned by
    the view's angle about y plus the pelvis height, ``c`` a common offset. ``"kernel"``:
    ``sqrt(2 / dim) cos(W q_v / s + b)`` of the body points ``q_v`` (joints and axis points,
    relative to the pelvis, turned by the view), ``W`` standard normal and ``b`` uniform in
    [0, 2 pi), drawn for each view, ``s`` :data:`KERNEL_SCALE` (the pelvis height unused). A
    checkpoint directory: :func:`checkpoint_features` (``dim`` and ``seed`` unused: the
    checkpoint's width, no randomness).
    """
    if teacher not in TEACHERS:
        if is_checkpoint_teacher(teacher):
            return checkpoint_features(root_orient, body_pose, height, teacher, views)
        raise ValueError(f"teacher: expected one of {TEACHERS} or a Pose2CLIP checkpoint directory, found {teacher!r}")
    rng = np.random.default_rng(seed)
    pos, rot = forward_kinematics(root_orient, body_pose)
    rel = pos - pos[:, :1]
    if teacher == "kernel":
        points = np.concatenate([rel] + [rel + AXIS_POINT_OFFSET * rot[..., axis] for axis in (0, 2)], axis=1)
        return _kernel_features(_seen_from(points, views), dim, rng)
    return _smooth_features(_seen_from(rel, views), np.asarray(height), dim, rng)


def is_checkpoint_teacher(teacher: str) -> bool:
    """Whether ``teacher`` names a checkpoint directory (one with config.json) rather than a synthetic teacher."""
    return teacher not in TEACHERS and (Path(teacher) / "config.json").is_file()


def checkpoint_features(root_orient: np.ndarray, body_pose: np.ndarray, height: np.ndarray,
                        checkpoint: str | os.PathLike, views: tuple[float, ...] = VIEW_YAWS_DEG) -> np.ndarray:
    """Features (N, V, D) float32: the checkpoint's raw predictions of each pose turned by each view's angle about y.

    The poses are canonical (y-up); ``height`` is their pelvis height. The model runs in its own
    encoding (``Pose2CLIP.prepare``), on the CPU, in batches.
    """
    import torch

    from pose2clip.model.network import Pose2CLIP

    model = Pose2CLIP.from_pretrained(checkpoint)
    root = Rotation.from_rotvec(np.asarray(root_orient, np.float64))
    out = []
    with torch.no_grad():
        for angle in views:
            turned = (Rotation.from_euler("y", angle, degrees=True) * root).as_rotvec()
            poses = {"root_orient": turned, "body_pose": body_pose, "root_height": np.asarray(height, np.float64)}
            x = model.prepare(poses)
            out.append(torch.cat([model(x[i:i + 4096]) for i in range(0, len(x), 4096)]).numpy())
    return np.stack(out, axis=1).astype(np.float32)


def _seen_from(points: np.ndarray, views: tuple[float, ...]) -> list[np.ndarray]:
    """Per view, the points (N, P, 3) turned by its angle (degrees) about y, flattened to (N, 3P)."""
    seen = []
    for angle in np.radians(views):
        c, s = np.cos(angle), np.sin(angle)
        turn = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        seen.append((points @ turn.T).reshape(len(points), -1))
    return seen


def _smooth_features(seen: list[np.ndarray], height: np.ndarray, dim: int, rng: np.random.Generator) -> np.ndarray:
    """The smooth teacher's features (N, V, dim) of the joints seen from each view and the pelvis height."""
    w1 = rng.normal(0, 0.4, (73, 128))
    w2 = rng.normal(0, 1.0 / np.sqrt(128), (128, dim))
    common = rng.normal(0, 0.25, dim)
    return np.stack([common + np.tanh(np.concatenate([p, height[:, None]], axis=1) @ w1) @ w2 for p in seen],
                    axis=1).astype(np.float32)


def _kernel_features(seen: list[np.ndarray], dim: int, rng: np.random.Generator) -> np.ndarray:
    """The kernel teacher's random Fourier features (N, V, dim) of the body points seen from each view."""
    weights = [rng.normal(0, 1 / KERNEL_SCALE, (p.shape[1], dim)) for p in seen]
    phases = [rng.uniform(0, 2 * np.pi, dim) for _ in seen]
    return np.stack([np.sqrt(2 / dim) * np.cos(p @ w + b) for p, w, b in zip(seen, weights, phases)],
                    axis=1).astype(np.float32)


def tumble(seq: PoseSequence, rng: np.random.Generator) -> PoseSequence:
    """The motion tipped over about x by a random angle (uniform in +-180 degrees, drifting by up
    to +-30 degrees over the sequence), then canonicalised again: lying, rolling and upside-down
    poses, where the pelvis's Euler angles wrap."""
    angle = rng.uniform(-np.pi, np.pi) + np.linspace(0, rng.uniform(-0.5, 0.5), len(seq))
    tip = Rotation.from_euler("x", angle[:, None])
    return canonicalize(replace(seq, root_orient=(tip * Rotation.from_rotvec(seq.root_orient)).as_rotvec()))


def write_synthetic_shards(directory: str | os.PathLike, sequences: int = 40, frames: int = 50,
                           val_every: int = 5, shard_rows: int = 1000, dim: int = 512, seed: int = 0,
                           attrs: dict | None = None, tumbling: bool = False,
                           motions: list[PoseSequence] | None = None, teacher: str = "smooth") -> Path:
    """Write shards of ``sequences`` smooth random motions (generator.random_motion) of ``frames`` frames.

    Every ``val_every``-th sequence is in the 'val' split (so validation is by sequence).
    ``tumbling`` tips each sequence over (see ``tumble``). ``motions``: canonical sequences
    to add after the random ones (e.g. the poses a simulated body reaches; same features, same
    split rule). ``teacher``: :data:`TEACHERS` or a Pose2CLIP checkpoint directory. ``attrs`` are
    added to each shard's attributes (default ``clip_model`` "synthetic-<teacher>", ``clip_pretrained``
    "seed-<seed>"; for a checkpoint teacher its ``clip_model``, ``clip_pretrained`` and ``teacher``).
    """
    directory = Path(directory)
    rng = np.random.default_rng(seed)
    seqs = [random_motion(frames, seed=seed * 100_003 + i, name=f"synthetic-{i:05d}") for i in range(sequences)]
    if tumbling:
        seqs = [tumble(s, rng) for s in seqs]
    seqs += list(motions or [])
    cols: dict[str, list] = {k: [] for k in ("root_orient", "body_pose", "hand_pose", "transl", "betas", "frame")}
    meta: dict[str, list] = {"sequence_id": [], "sequence": [], "source": [], "split": []}
    for i, seq in enumerate(seqs):
        for k in cols:
            cols[k].append(getattr(seq, k))
        t = len(seq)
        meta["sequence_id"].append(np.full(t, i, np.int32))
        meta["sequence"] += [seq.sequence] * t
        meta["source"] += ["synthetic"] * t
        meta["split"] += ["val" if i % val_every == val_every - 1 else "train"] * t
    rows = {k: np.concatenate(v) for k, v in cols.items()}
    rows["sequence_id"] = np.concatenate(meta["sequence_id"])
    rows |= {k: np.asarray(meta[k]) for k in ("sequence", "source", "split")}
    rows["root_height"] = root_height(rows["transl"])
    rows["pose_row"] = np.arange(len(rows["frame"]), dtype=np.int64)
    features = synthetic_features(rows["root_orient"], rows["body_pose"], rows["root_height"], dim, seed,
                                  teacher=teacher)
    shard_attrs = {"clip_model": f"synthetic-{teacher}", "clip_pretrained": f"seed-{seed}"}
    if is_checkpoint_teacher(teacher):
        from pose2clip.model.config import Pose2CLIPConfig

        config = Pose2CLIPConfig.load(Path(teacher) / "config.json")
        shard_attrs = {"clip_model": config.clip_model, "clip_pretrained": config.clip_pretrained,
                       "teacher": str(teacher)}
    shard_attrs |= attrs or {}
    entries = []
    for index, start in enumerate(range(0, len(features), shard_rows)):
        part = slice(start, start + shard_rows)
        entries.append(write_shard(directory, index, {k: v[part] for k, v in rows.items()}, features[part], shard_attrs))
    write_index(directory, {"attrs": shard_attrs, "shards": entries})
    return directory
