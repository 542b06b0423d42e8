"""The high-quality render of the evaluation: the render stage's five-view mannequin, and its
features read back from existing shards when the poses were already rendered."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from pose2clip.formats.canonical import POSE_FIELDS
from pose2clip.render.views import RenderSpec


class HQRenders:
    """Five-view renders of canonical poses by :class:`pose2clip.render.views.ViewRenderer` (the
    renders Pose2CLIP is trained on), cached per pose batch; the renderer is built on first use.

    Args:
        spec: body, renderer, GL platform and image size (default: the mannequin through pyrender; an unset
            size is the default CLIP's input size: pass ``spec.sized(input size)`` for another CLIP's).
        progress: show a progress bar while rendering.
    """

    def __init__(self, spec: RenderSpec | None = None, progress: bool = False) -> None:
        self.spec, self.progress = (spec or RenderSpec()).sized(), progress
        self._renderer = None
        self._cache: dict[str, np.ndarray] = {}

    def images(self, poses: Mapping[str, np.ndarray]) -> np.ndarray:
        """RGB renders (P, 5, H, W, 3) uint8 of canonical poses (view 0 is the front)."""
        from tqdm import tqdm

        from pose2clip.eval.methods.sim import pose_digest
        from pose2clip.render.encode import chunks
        from pose2clip.render.views import ViewRenderer

        key = pose_digest(poses)
        if key not in self._cache:
            if self._renderer is None:
                self._renderer = ViewRenderer(self.spec)
            n = len(poses["root_orient"])
            parts = []
            with tqdm(total=n, desc="high-quality renders", unit="pose", disable=not self.progress, leave=False) as bar:
                for part in chunks(n, 8):
                    parts.append(self._renderer.render({k: np.asarray(poses[k])[part] for k in POSE_FIELDS}))
                    bar.update(part.stop - part.start)
            size = self.spec.image_size
            self._cache = {key: np.concatenate(parts) if parts else np.zeros((0, 5, size, size, 3), np.uint8)}
        return self._cache[key]

    def forget(self) -> None:
        """Drop the cached renders (the benchmark times each method from cold)."""
        self._cache.clear()

    def close(self) -> None:
        """Free the renderer's GL context (if one was built)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


@dataclass
class ShardFeatures:
    """Features of eval poses found in a shard directory.

    Attributes:
        found: (P,) bool, the pose's fields equal a shard row's exactly.
        features: (P, D) the rows' ``features_mean`` (raw; zeros where not found).
    """

    found: np.ndarray
    features: np.ndarray


def shard_features(directory: str | os.PathLike, poses: Mapping[str, np.ndarray], clip, spec: RenderSpec) -> ShardFeatures:
    """Look the poses up in a shard directory by their pose fields, exactly (float32 bytes), shard by shard.

    The shards are verified first (:class:`pose2clip.model.shardset.ShardSet`); their CLIP
    (model, weights, random seed) must be ``clip``'s (a :class:`SharedClip`) and their render
    (body, renderer, image size) ``spec``'s, or the features are not this run's high-quality
    render: a ``ValueError`` names the directory and the field.
    """
    import h5py

    from pose2clip.formats.shards import read_index
    from pose2clip.model.shardset import ShardSet

    shards = ShardSet(directory)
    same, why = clip.same_as(str(shards.clip["clip_model"]), str(shards.clip["clip_pretrained"]),
                             shards.clip_random_seed)
    if not same:
        raise ValueError(f"{shards.directory}: field 'clip_model'/'clip_pretrained': the shards' CLIP is not this run's "
                         f"({why}); pass the shards' --clip-* options or leave out --shards")
    attrs = read_index(shards.directory).get("attrs", {})
    render = {"body": spec.body, "renderer": spec.renderer, "image_size": spec.image_size}
    recorded = {"body": attrs.get("body"), "renderer": str(attrs.get("renderer", "")).split(" ")[0].split("-")[0],
                "image_size": attrs.get("image_size")}
    for field, value in render.items():
        if recorded[field] != value:
            raise ValueError(f"{shards.directory / 'index.json'}: field {field!r}: expected {value!r} (this run's "
                             f"high-quality render), found {recorded[field]!r}")
    wanted: dict[bytes, list[int]] = {}
    for i, key in enumerate(_row_keys(poses)):
        wanted.setdefault(key, []).append(i)
    rows = np.full(len(poses["root_orient"]), -1, np.int64)
    for s, path in enumerate(shards.files):  # one shard's pose fields in memory at a time
        with h5py.File(path, "r") as f:
            keys = _row_keys({k: f[k][:] for k in POSE_FIELDS})
        for local, key in enumerate(keys):
            for i in wanted.get(key, ()):
                if rows[i] < 0:
                    rows[i] = shards.offsets[s] + local
    found = rows >= 0
    features = np.zeros((len(rows), shards.feature_dim), np.float32)
    if found.any():
        features[found] = shards.read_rows("features_mean", rows[found])
    return ShardFeatures(found, features)


def _row_keys(poses: Mapping[str, np.ndarray]) -> list[bytes]:
    """One key per pose: the float32 bytes of its canonical fields, in POSE_FIELDS order."""
    flat = np.concatenate([np.asarray(poses[k], np.float32).reshape(len(poses[k]), -1) for k in POSE_FIELDS], axis=1)
    return [row.tobytes() for row in np.ascontiguousarray(flat)]
