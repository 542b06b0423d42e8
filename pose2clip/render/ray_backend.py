"""The Ray backend: whole shards rendered and encoded on Ray actors, one CPU each.

Each actor holds one ``ViewRenderer`` and one CLIP encoder for its whole life and returns the
features of a shard; the driver writes the shards and the index, so only the driver needs the
output disk. Workers must be able to import pose2clip and read any local CLIP weights or
model-config file at the same path. ``ray.init(address=...)`` joins an existing cluster;
without an address a local cluster with ``workers`` CPUs is started (and stopped afterwards).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import replace

import numpy as np

from pose2clip.formats.store import PoseStore
from pose2clip.render.encode import chunks, encode_views, no_features, read_poses, shared_encoder
from pose2clip.render.options import RenderError, RenderOptions


class ShardEncoder:
    """A renderer and an encoder reused for every shard given to this (actor) process."""

    def __init__(self, spec, clip) -> None:
        os.environ.setdefault("LP_NUM_THREADS", "1")
        import torch

        from pose2clip.render.clip_encoder import ClipImageEncoder
        from pose2clip.render.views import ViewRenderer

        torch.set_num_threads(1)
        self.views = ViewRenderer(spec)
        self.encoder = ClipImageEncoder.from_options(clip)

    def features(self, shard: int, poses: dict, rows: np.ndarray, chunk_size: int, save_images: str | None):
        """(shard, features (N, 5, D)) of one shard's poses, encoded chunk by chunk like the local backend."""
        from pose2clip.render.contact_sheet import save_contact_sheets

        out = [no_features(self.encoder)]
        for part in chunks(len(rows), chunk_size):
            images = self.views.render({k: v[part] for k, v in poses.items()})
            out.append(encode_views(self.encoder, images))
            if save_images:
                save_contact_sheets(save_images, rows[part], images)
        return shard, np.concatenate(out)


def ray_shards(
    store: PoseStore, shards: Sequence[np.ndarray], pending: list[int], options: RenderOptions, bar
) -> Iterator[tuple[int, np.ndarray]]:
    """(shard number, features (N, 5, D)) of pending shards as Ray actors finish them (any order)."""
    import ray
    from ray.exceptions import RayActorError, RayTaskError
    from ray.util import ActorPool

    # the actors use the precision the driver resolved (and records), whatever their own CPU has
    clip = replace(options.clip, autocast=shared_encoder(options.clip).autocast)
    started_here = not ray.is_initialized()
    if started_here:
        kwargs = {} if options.ray_address else {"num_cpus": max(1, options.workers), "include_dashboard": False}
        ray.init(address=options.ray_address, log_to_driver=False, **kwargs)
    try:
        actor_class = ray.remote(num_cpus=1)(ShardEncoder)
        actors = [actor_class.remote(options.render, clip) for _ in range(max(1, options.workers))]
        pool = ActorPool(actors)

        def submit(actor, shard):
            rows = shards[shard]
            return actor.features.remote(shard, read_poses(store, rows), rows, options.chunk_size, options.save_images)

        try:
            for shard, features in pool.map_unordered(submit, pending):
                bar.update(len(features))
                yield shard, features
        except (RayActorError, RayTaskError) as exc:
            raise RenderError(f"a Ray worker failed ({exc}); the finished shards are intact; rerun to resume") from exc
    finally:
        if started_here:
            ray.shutdown()
