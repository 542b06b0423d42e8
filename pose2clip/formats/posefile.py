"""Canonical pose files (``.npz``): the format for rollout poses and of the embedded sample.

One file holds one or more canonical sequences (schema ``pose2clip.posefile/1``):

- ``schema``: the string above;
- ``sequence_names``, ``sources``, ``fps``: one entry per sequence;
- ``sequence_index (T,)`` int: which sequence each frame belongs to;
- ``frame (T,)`` int: the frame's index in its original recording;
- ``root_orient (T,3)``, ``body_pose (T,21,3)``, ``hand_pose (T,30,3)``, ``transl (T,3)``,
  ``betas (T,10)`` float32, already canonical (y-up, heading removed, feet on the ground).

Poses recorded from RL rollouts, re-oriented to the canonical frame and written in this
format, flow into ``pose2clip data build`` like any other source (kind ``canonical``);
``grove train --save-poses-every N`` records them (``grove_rl.rollouts.poses``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pose2clip.formats.atomic import atomic_path
from pose2clip.formats.canonical import POSE_FIELDS, PoseSequence
from pose2clip.formats.errors import PoseDataError
from pose2clip.formats.npyio import read_npz

SCHEMA = "pose2clip.posefile/1"


def save_pose_file(path: str | os.PathLike, sequences: Sequence[PoseSequence]) -> Path:
    """Write canonical sequences to one ``.npz`` pose file, atomically."""
    path = Path(path)
    if not sequences:
        raise ValueError(f"{path}: nothing to save (no sequences)")
    for seq in sequences:
        seq.validate()
    arrays = {
        name: np.concatenate([getattr(s, name) for s in sequences]).astype(np.float32)
        for name in POSE_FIELDS
    }
    arrays["frame"] = np.concatenate([s.frame for s in sequences])
    arrays["sequence_index"] = np.concatenate(
        [np.full(len(s), i, np.int32) for i, s in enumerate(sequences)]
    )
    arrays["sequence_names"] = np.array([s.sequence for s in sequences])
    arrays["sources"] = np.array([s.source for s in sequences])
    arrays["fps"] = np.array([s.fps for s in sequences], np.float32)
    arrays["schema"] = np.array(SCHEMA)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, suffix=".tmp.npz") as tmp:  # numpy adds ".npz" to names without it
        np.savez_compressed(tmp, **arrays)
    return path


def load_pose_file(path: str | os.PathLike) -> list[PoseSequence]:
    """Read a canonical pose file; raise PoseDataError naming the field on any problem."""
    path = Path(path)
    required = [*POSE_FIELDS, "frame", "sequence_index", "sequence_names", "sources", "fps"]
    arrays = read_npz(path, "a canonical pose .npz file", ["schema", *required])  # other members are never read
    schema = str(arrays.get("schema", ""))
    if schema != SCHEMA:
        raise PoseDataError(str(path), "schema", repr(SCHEMA), repr(schema) if schema else "no schema key")
    for key in required:
        if key not in arrays:
            raise PoseDataError(str(path), key, "a key of the canonical pose file", "no such key")
    index = arrays["sequence_index"]
    _check_lengths(path, arrays)
    sequences = []
    for i, name in enumerate(arrays["sequence_names"]):
        rows = index == i
        seq = PoseSequence(
            **{k: arrays[k][rows] for k in POSE_FIELDS},
            frame=arrays["frame"][rows],
            source=str(arrays["sources"][i]),
            sequence=str(name),
            fps=float(arrays["fps"][i]),
            file=str(path),
        )
        seq.validate()
        sequences.append(seq)
    return sequences


def _check_lengths(path: Path, arrays) -> None:
    """Every per-frame array as long as ``sequence_index``, every per-sequence one as ``sequence_names``,
    and each frame's sequence index one of the sequences (a mismatch is a ``PoseDataError``, not an IndexError)."""
    def rows(key: str) -> int | None:
        return len(arrays[key]) if np.ndim(arrays[key]) else None

    frames, names = rows("sequence_index"), rows("sequence_names")
    for key, count, unit, of in [*((k, frames, "frame", "sequence_index") for k in [*POSE_FIELDS, "frame"]),
                                 *((k, names, "sequence", "sequence_names") for k in ["sources", "fps"])]:
        if count is None or rows(key) != count:
            found = f"{rows(key)} rows" if rows(key) is not None else "a scalar"
            raise PoseDataError(str(path), key, f"one row per {unit} ({count} rows, as {of!r})", found)
    index = arrays["sequence_index"]
    if frames and (not np.issubdtype(index.dtype, np.integer) or index.min() < 0 or index.max() >= names):
        raise PoseDataError(str(path), "sequence_index", f"integers in [0, {names - 1}] (one per sequence)",
                            f"values from {index.min()} to {index.max()} ({index.dtype})")
