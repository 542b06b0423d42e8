"""Helpers shared by the render backends: reading a shard's poses, chunking, encoding views.

Both backends (``local_backend``, ``ray_backend``) render a shard chunk by chunk and encode
each chunk's views in one batch, so their features are equal bit for bit; this module is the
one place that defines how.
"""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np

from pose2clip.clip.options import ClipOptions
from pose2clip.formats.canonical import POSE_FIELDS
from pose2clip.formats.store import PoseStore
from pose2clip.render.rig import VIEW_YAWS_DEG

NUM_VIEWS = len(VIEW_YAWS_DEG)


def chunks(n: int, size: int) -> list[slice]:
    """Consecutive slices of at most ``size`` covering range(n)."""
    return [slice(s, min(s + size, n)) for s in range(0, n, size)]


def read_poses(store: PoseStore, rows: np.ndarray) -> dict[str, np.ndarray]:
    """The canonical pose fields of these store rows (an empty batch for no rows)."""
    data = store.read(rows) if len(rows) else store.read(slice(0, 0))
    return {k: data[k] for k in POSE_FIELDS}


def encode_views(encoder, images: np.ndarray) -> np.ndarray:
    """Features (N, V, D) of images (N, V, H, W, 3)."""
    n, v = images.shape[:2]
    return encoder.encode(images.reshape(n * v, *images.shape[2:])).reshape(n, v, -1)


def no_features(encoder) -> np.ndarray:
    """The features array of a shard without rows: shape (0, views, D)."""
    return np.zeros((0, NUM_VIEWS, encoder.dim), np.float32)


_ENCODERS: dict[str, object] = {}


def shared_encoder(clip: ClipOptions):
    """The encoder for these options, built once per process (the last one built is kept)."""
    key = json.dumps(asdict(clip), sort_keys=True)
    if key not in _ENCODERS:
        _ENCODERS.clear()
        from pose2clip.render.clip_encoder import ClipImageEncoder

        _ENCODERS[key] = ClipImageEncoder.from_options(clip)
    return _ENCODERS[key]
