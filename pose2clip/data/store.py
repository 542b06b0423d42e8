"""The canonical pose store: one HDF5 file of canonical poses with provenance and split.

Layout (schema ``pose2clip.poses/1``, documented in docs/formats.md):

``/poses/{root_orient (N,3), body_pose (N,21,3), hand_pose (N,30,3), transl (N,3),
betas (N,10), root_height (N,)}`` float32; ``/poses/sequence_id (N,)`` int32 and
``/poses/frame (N,)`` int64 (the frame index in the source file);
``/sequences/{name, source, file, split}`` strings and ``/sequences/fps`` float32, one row
per sequence; root attributes ``schema``, ``package_version``, ``report`` (JSON).

The file is written under a temporary name and renamed when complete, so a crash never
leaves a store that looks whole.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import h5py
import numpy as np

from pose2clip import __version__
from pose2clip.data.canonical import POSE_FIELDS, PoseSequence, root_height
from pose2clip.data.errors import PoseDataError

SCHEMA = "pose2clip.poses/1"
SPLITS = ("train", "val")
_STR = h5py.string_dtype()


def write_pose_store(
    path: str | os.PathLike,
    sequences: Iterable[PoseSequence],
    splits: Sequence[str],
    report: dict | None = None,
) -> Path:
    """Write canonical sequences (with one split name each) to a pose store, atomically.

    Returns the final path. Rows are the frames of the sequences in order.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    path.parent.mkdir(parents=True, exist_ok=True)
    sequences = list(sequences)
    if len(splits) != len(sequences):
        raise ValueError(f"{len(sequences)} sequences but {len(splits)} split names")
    for s in splits:
        if s not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {s!r}")
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = SCHEMA
            f.attrs["package_version"] = __version__
            f.attrs["report"] = json.dumps(report or {}, sort_keys=True)
            poses = f.create_group("poses")
            for name, shape in POSE_FIELDS.items():
                data = _concat([getattr(s, name) for s in sequences], (0, *shape), np.float32)
                poses.create_dataset(name, data=data, chunks=True if len(data) else None)
            transl = poses["transl"][...]
            poses.create_dataset("root_height", data=root_height(transl) if len(transl) else np.zeros(0, np.float32))
            ids = [np.full(len(s), i, np.int32) for i, s in enumerate(sequences)]
            poses.create_dataset("sequence_id", data=_concat(ids, (0,), np.int32))
            poses.create_dataset("frame", data=_concat([s.frame for s in sequences], (0,), np.int64))
            seqs = f.create_group("sequences")
            for key in ("sequence", "source", "file"):
                seqs.create_dataset("name" if key == "sequence" else key, data=[getattr(s, key) for s in sequences], dtype=_STR)
            seqs.create_dataset("split", data=list(splits), dtype=_STR)
            seqs.create_dataset("fps", data=np.array([s.fps for s in sequences], np.float32))
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _concat(parts: list[np.ndarray], empty_shape: tuple[int, ...], dtype) -> np.ndarray:
    return np.concatenate(parts).astype(dtype) if parts else np.zeros(empty_shape, dtype)


class PoseStore:
    """Read access to a pose store file; rows are poses, ``sequences`` the per-sequence table."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"{self.path}: pose store not found (make one with `pose2clip data build`)")
        try:
            self._file = h5py.File(self.path, "r")
        except OSError as exc:
            raise PoseDataError(str(self.path), "file", "an HDF5 pose store", f"an unreadable file ({exc})") from exc
        schema = self._file.attrs.get("schema")
        if schema != SCHEMA:
            raise PoseDataError(str(self.path), "schema", repr(SCHEMA), repr(schema))
        seqs = self._file["sequences"]
        self.sequence_names = [s.decode() if isinstance(s, bytes) else s for s in seqs["name"][...]]
        self.sequence_sources = [s.decode() if isinstance(s, bytes) else s for s in seqs["source"][...]]
        self.sequence_splits = [s.decode() if isinstance(s, bytes) else s for s in seqs["split"][...]]
        self.sequence_fps = seqs["fps"][...]
        self.sequence_id = self._file["poses/sequence_id"][...]

    def __len__(self) -> int:
        return int(self._file["poses/root_orient"].shape[0])

    def __enter__(self) -> "PoseStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the underlying HDF5 file."""
        self._file.close()

    @property
    def report(self) -> dict:
        """The build report saved with the store."""
        return json.loads(self._file.attrs.get("report", "{}"))

    def split_of_rows(self) -> np.ndarray:
        """Split name (N,) of every row, from its sequence."""
        return np.asarray(self.sequence_splits, dtype=object)[self.sequence_id]

    def rows(self, split: str | None = None) -> np.ndarray:
        """Row indices of one split ('train' or 'val'), or all rows."""
        if split is None:
            return np.arange(len(self))
        wanted = np.array([s == split for s in self.sequence_splits], bool)
        return np.flatnonzero(wanted[self.sequence_id]) if len(wanted) else np.zeros(0, np.int64)

    def read(self, rows: np.ndarray | slice | None = None) -> dict[str, np.ndarray]:
        """Pose arrays (and sequence_id, frame, root_height) for the given rows (sorted ints or a slice)."""
        sel = slice(None) if rows is None else rows
        if isinstance(sel, np.ndarray):
            sel = np.asarray(sel, np.int64)
        group = self._file["poses"]
        return {name: group[name][sel] for name in group}
