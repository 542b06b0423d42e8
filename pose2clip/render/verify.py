"""`pose2clip shards verify`: check a shard directory against its index and the shard schema.

Checks: the index schema; every listed shard exists with the recorded SHA-256 and row count;
each shard has the schema attribute and every field with the right shape and dtype kind;
``features_mean`` is the mean of ``features``; no NaN/Inf; no pose row appears twice; the
index lists as many shards as its plan made.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np

from pose2clip.data.canonical import POSE_FIELDS
from pose2clip.data.shards import INDEX_NAME, ROW_FIELDS, SHARD_SCHEMA, STRING_FIELDS, file_sha256, read_index

_SCALAR_FIELDS = {"root_height": "f", "pose_row": "i", "sequence_id": "i", "frame": "i"}


def verify_shards(directory: str | os.PathLike) -> list[str]:
    """Problems found in a shard directory (an empty list when it is sound)."""
    directory = Path(directory)
    if not (directory / INDEX_NAME).is_file():
        return [f"{directory / INDEX_NAME}: no shard index (not a shard directory, or no shard finished yet)"]
    try:
        index = read_index(directory)
    except ValueError as exc:  # includes JSON decoding errors
        return [f"{directory / INDEX_NAME}: {exc}"]
    problems: list[str] = []
    seen_rows: dict[int, str] = {}
    dim = None
    for entry in index["shards"]:
        path = directory / entry["file"]
        if not path.is_file():
            problems.append(f"{path}: listed in the index but missing")
            continue
        if file_sha256(path) != entry["sha256"]:
            problems.append(f"{path}: SHA-256 differs from the index (file changed or corrupted)")
            continue
        try:
            with h5py.File(path, "r") as f:
                shard_problems, rows, d = _check_shard(path, f, entry["rows"], dim)
        except OSError as exc:
            problems.append(f"{path}: unreadable HDF5 file ({exc})")
            continue
        problems += shard_problems
        dim = dim or d
        for r in rows:
            if int(r) in seen_rows:
                problems.append(f"{path}: pose_row {int(r)} also in {seen_rows[int(r)]}")
            else:
                seen_rows[int(r)] = entry["file"]
    planned = index.get("plan", {}).get("shards")
    if planned is not None and planned != len(index["shards"]):
        problems.append(
            f"{directory / INDEX_NAME}: {len(index['shards'])} of {planned} planned shards finished "
            "(incomplete run; rerun to resume)"
        )
    return problems


def _check_shard(path: Path, f: h5py.File, rows: int, dim: int | None) -> tuple[list[str], np.ndarray, int | None]:
    problems = []
    if f.attrs.get("schema") != SHARD_SCHEMA:
        problems.append(f"{path}: attribute 'schema': expected {SHARD_SCHEMA!r}, found {f.attrs.get('schema')!r}")
    missing = [k for k in (*ROW_FIELDS, *STRING_FIELDS, "features", "features_mean") if k not in f]
    if missing:
        return problems + [f"{path}: fields {missing} missing"], np.zeros(0, np.int64), dim
    shapes = {name: (rows, *shape) for name, shape in POSE_FIELDS.items()}
    shapes |= {name: (rows,) for name in (*_SCALAR_FIELDS, *STRING_FIELDS)}
    for name, shape in shapes.items():
        if f[name].shape != shape:
            problems.append(f"{path}: field {name!r}: expected shape {shape}, found {f[name].shape}")
    for name, kind in _SCALAR_FIELDS.items():
        if f[name].dtype.kind != kind:
            problems.append(f"{path}: field {name!r}: expected dtype kind {kind!r}, found {f[name].dtype}")
    features, mean = f["features"][...], f["features_mean"][...]
    if features.ndim != 3 or features.shape[0] != rows or features.shape[1] != 5:
        problems.append(f"{path}: field 'features': expected shape ({rows}, 5, D), found {features.shape}")
    elif dim is not None and features.shape[2] != dim:
        problems.append(f"{path}: field 'features': feature dimension {features.shape[2]}, other shards have {dim}")
    mean_shape = features.shape[:1] + features.shape[2:]
    if mean.shape != mean_shape:
        problems.append(f"{path}: field 'features_mean': expected shape {mean_shape}, found {mean.shape}")
    elif features.ndim == 3 and not np.allclose(mean, features.mean(axis=1), rtol=1e-5, atol=1e-5):
        problems.append(f"{path}: field 'features_mean' is not the mean of 'features' over the views")
    for name in (*POSE_FIELDS, "root_height", "features", "features_mean"):
        values = f[name][...]
        bad = ~np.isfinite(values.reshape(len(values), -1)).all(axis=1) if len(values) else np.zeros(0, bool)
        if bad.any():
            problems.append(f"{path}: field {name!r}: NaN/Inf in {int(bad.sum())} rows (first row {int(np.argmax(bad))})")
    return problems, f["pose_row"][...], features.shape[2] if features.ndim == 3 else None
