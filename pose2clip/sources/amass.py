"""AMASS ``.npz`` motion files -> canonical poses.

Two releases are read (z-up worlds, axis-angle):

- SMPL-H: ``poses (N,156)`` = root 0:3, body 3:66, hands 66:156 (left then right, 15 joints
  each); ``trans (N,3)``; ``betas (16,)``; ``gender``; ``mocap_framerate``; ``dmpls``.
- SMPL-X: ``poses (N,165)`` = root 0:3, body 3:66, jaw 66:69, eyes 69:75, hands 75:165;
  ``mocap_frame_rate``; also the split keys ``root_orient (N,3)``, ``pose_body (N,63)``,
  ``pose_hand (N,90)``, read when ``poses`` is absent.

Pose-only files (``pose_body`` of shape (63,) or (T, 63) without ``root_orient`` and ``trans``,
as MoSh++'s support files are) hold body poses without a root: they stand upright (the root
turned from SMPL's y-up frame into the z-up world), one frame per pose, at ``fps`` (default
``POSE_ONLY_FPS``).

Files without motion (``shape.npz``, SMPL-X ``*_stagei.npz``: shape values and no motion key)
load as no sequence at all; a file with motion keys (``trans``, a frame rate) but no poses is
an error. Only the members listed in ``READ_KEYS`` are read: the releases' other members
(object-valued ones among them) are never unpickled.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pose2clip.formats.canonical import PoseSequence, canonicalize
from pose2clip.formats.errors import PoseDataError
from pose2clip.formats.npyio import NpzArrays, numeric, read_npz

EXPECTED_FILE = "an AMASS .npz archive (SMPL-H or SMPL-X release)"
POSE_ONLY_FPS = 30.0  # frame rate given to pose-only files (their poses are no motion)
FRAME_RATE_KEYS = ("mocap_framerate", "mocap_frame_rate")
SPLIT_POSE_KEYS = ("root_orient", "pose_body", "pose_hand")
# The members read; the rest of a release's keys (markers, latent labels, a dict of marker
# vertex ids in SMPL-X files, ...) are never touched, whatever they hold.
READ_KEYS = ("poses", *SPLIT_POSE_KEYS, "trans", "betas", *FRAME_RATE_KEYS)
# Keys that only a file with motion carries: their presence means the file is not shape-only.
MOTION_KEYS = ("poses", *SPLIT_POSE_KEYS, "trans", *FRAME_RATE_KEYS, "dmpls", "pose_jaw", "pose_eye")
# Column layout of ``poses`` by width: (root, body, hands) slices.
POSE_LAYOUTS: dict[int, tuple[slice, slice, slice]] = {
    156: (slice(0, 3), slice(3, 66), slice(66, 156)),  # SMPL-H
    165: (slice(0, 3), slice(3, 66), slice(75, 165)),  # SMPL-X: jaw 66:69, eyes 69:75
}


def read_amass(path: str | Path, fps: float | None = None) -> PoseSequence | None:
    """The motion of an AMASS file in its own z-up world (not canonical), validated.

    Args:
        path: the ``.npz`` file.
        fps: frame rate to assume when the file records none (otherwise such a file is an
            error: its frame rate is unknown).

    Returns:
        The raw sequence, or None for a shape-only file.
    """
    path = Path(path)
    arrays = read_npz(path, EXPECTED_FILE, READ_KEYS)
    if "pose_body" in arrays and not {"poses", "root_orient", "trans"} & set(arrays.names):
        return _pose_only(path, arrays, fps)
    motion = _pose_columns(path, arrays)
    if motion is None:
        return None
    root, body, hands = motion
    n = len(root)
    if n == 0:
        raise PoseDataError(str(path), "poses", "at least one frame", "0 frames")
    trans = _array(path, arrays, "trans", (n, 3), f"shape ({n}, 3)")
    seq = PoseSequence(
        root_orient=root,
        body_pose=body.reshape(n, 21, 3),
        hand_pose=hands.reshape(n, 30, 3),
        transl=trans,
        betas=_betas(path, arrays, n),
        source="amass",
        sequence=path.name.removesuffix(".npz"),
        fps=_frame_rate(path, arrays, fps),
        file=str(path),
    )
    seq.validate()
    return seq


def load_amass(path: str | Path, step: int = 1, fps: float | None = None) -> list[PoseSequence]:
    """Canonical poses of an AMASS file: one sequence, or none for a shape-only file.

    Args:
        path: the ``.npz`` file.
        step: keep one frame of every ``step`` (before canonicalising, which is the costly
            part); ``frame`` keeps the indices of the source file.
        fps: frame rate to assume when the file records none.
    """
    if int(step) != step or step < 1:
        raise ValueError(f"step must be a positive integer, got {step!r}")
    raw = read_amass(path, fps=fps)
    if raw is None:
        return []
    return [canonicalize(raw.take(slice(None, None, int(step))), up="z")]


def _pose_only(path: Path, arrays: NpzArrays, fps: float | None) -> PoseSequence:
    """A pose-only file's poses, standing upright in the z-up world (root turned +90 degrees about x)."""
    body = numeric(path, "pose_body", arrays["pose_body"])
    body = body[None] if body.ndim == 1 else body
    if body.ndim != 2 or body.shape[1] != 63 or len(body) == 0:
        raise PoseDataError(str(path), "pose_body", "shape (63,) or (T, 63) (a pose-only file)", f"shape {body.shape}")
    n = len(body)
    seq = PoseSequence(
        root_orient=np.tile([np.pi / 2, 0.0, 0.0], (n, 1)), body_pose=body.reshape(n, 21, 3),
        transl=np.zeros((n, 3)), betas=_betas(path, arrays, n), source="amass",
        sequence=path.name.removesuffix(".npz"), fps=_frame_rate(path, arrays, POSE_ONLY_FPS if fps is None else fps),
        file=str(path),
    )
    seq.validate()
    return seq


def _pose_columns(path: Path, arrays: NpzArrays) -> tuple[np.ndarray, ...] | None:
    """(root (N,3), body (N,63), hands (N,90)) from ``poses`` or the split SMPL-X keys."""
    if "poses" in arrays:
        poses = numeric(path, "poses", arrays["poses"])
        if poses.ndim != 2 or poses.shape[1] not in POSE_LAYOUTS:
            raise PoseDataError(
                str(path), "poses", "shape (N, 156) (SMPL-H) or (N, 165) (SMPL-X)", f"shape {poses.shape}"
            )
        return tuple(poses[:, cols] for cols in POSE_LAYOUTS[poses.shape[1]])
    if "pose_body" in arrays or "root_orient" in arrays:
        n = len(arrays.get("pose_body", arrays.get("root_orient")))
        root = _array(path, arrays, "root_orient", (n, 3), f"shape ({n}, 3)")
        body = _array(path, arrays, "pose_body", (n, 63), f"shape ({n}, 63)")
        hands = (
            _array(path, arrays, "pose_hand", (n, 90), f"shape ({n}, 90)")
            if "pose_hand" in arrays
            else np.zeros((n, 90))
        )
        return root, body, hands
    motion_keys = [k for k in MOTION_KEYS if k in arrays.names]
    if "betas" in arrays and not motion_keys:
        return None  # a shape-only file
    raise PoseDataError(
        str(path), "poses", "a motion key ('poses', or 'root_orient' + 'pose_body') or shape-only 'betas'",
        f"no pose key among {sorted(arrays.names)}" + (
            f" (a motion file: it has {motion_keys}, but its poses are missing)" if motion_keys else ""),
    )


def _array(path: Path, arrays: dict[str, np.ndarray], key: str, shape: tuple[int, ...], expected: str) -> np.ndarray:
    if key not in arrays:
        raise PoseDataError(str(path), key, f"a key {key!r} of {expected}", "no such key")
    value = numeric(path, key, arrays[key])
    if value.shape != shape:
        raise PoseDataError(str(path), key, expected, f"shape {value.shape}")
    return value


def _betas(path: Path, arrays: dict[str, np.ndarray], n: int) -> np.ndarray | None:
    if "betas" not in arrays:
        return None
    betas = numeric(path, "betas", arrays["betas"])
    if betas.ndim == 1 and betas.size >= 1:
        return betas
    if betas.ndim == 2 and betas.shape[0] == n and betas.shape[1] >= 1:
        return betas
    raise PoseDataError(str(path), "betas", f"shape (K,) or ({n}, K)", f"shape {betas.shape}")


def _frame_rate(path: Path, arrays: dict[str, np.ndarray], default: float | None) -> float:
    key = next((k for k in FRAME_RATE_KEYS if k in arrays), None)
    if key is None:
        if default is None:
            raise PoseDataError(
                str(path), FRAME_RATE_KEYS[0], "a frame rate ('mocap_framerate' or 'mocap_frame_rate')",
                "no frame-rate key (pass the loader option fps to assume one)",
            )
        return float(default)
    value = numeric(path, key, arrays[key])
    if value.size != 1 or not np.isfinite(value).all() or float(value.reshape(-1)[0]) <= 0:
        raise PoseDataError(str(path), key, "one positive, finite frame rate", repr(value.tolist()))
    return float(value.reshape(-1)[0])
