"""The local backend: render worker processes (one thread each) feed the CLIP encoder here.

Shards are cut into chunks of ``chunk_size`` poses; at most two chunks per worker are in
flight, and their images come back in order. Encoding overlaps rendering:

- on CPU, ``encoder_threads`` threads of one torch thread each encode whole chunks side by
  side (one more chunk waits ready for them). Threads that never wait on each other keep
  every core busy however the scheduler shares the cores with the render workers, which a
  multi-threaded forward pass (whose threads meet at every operation) does not;
- on CUDA, one thread encodes chunk after chunk while ``ClipImageEncoder.encode_stream``
  stages the next ones (pinned memory, non-blocking copies on a side stream).

Every chunk is one encoding job whatever the thread count, so the features do not depend on
it. ``workers = 0`` renders in this process. Memory stays bounded by the chunks in flight.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np

from pose2clip.formats.store import PoseStore
from pose2clip.parallel import ordered_map, worker_pool
from pose2clip.render.encode import (
    chunks,
    encode_views,
    no_features,
    read_poses,
    shared_encoder,
)
from pose2clip.render.options import RenderError, RenderOptions
from pose2clip.render.views import init_worker, render_in_worker


def local_shards(
    store: PoseStore, shards: Sequence[np.ndarray], pending: list[int], options: RenderOptions, bar
) -> Iterator[tuple[int, np.ndarray]]:
    """(shard number, features (N, 5, D)) of each pending shard, in order (``options`` resolved: no ``auto``)."""
    from pose2clip.render.contact_sheet import save_contact_sheets

    encoder = shared_encoder(options.clip)
    tasks = [(i, part) for i in pending for part in chunks(len(shards[i]), options.chunk_size)]
    feats: dict[int, list[np.ndarray]] = {}
    left = {i: len(chunks(len(shards[i]), options.chunk_size)) for i in pending}
    for i in pending:
        if left[i] == 0:
            yield i, no_features(encoder)

    def rendered() -> Iterator[np.ndarray]:
        jobs = (read_poses(store, shards[i][part]) for i, part in tasks)
        for (i, part), images in zip(tasks, _render(jobs, options), strict=True):
            if options.save_images:
                save_contact_sheets(options.save_images, shards[i][part], images)
            yield images

    for (i, _), features in zip(tasks, _encode(encoder, rendered(), options.encoder_threads), strict=True):
        feats.setdefault(i, []).append(features)
        bar.update(len(features))
        left[i] -= 1
        if left[i] == 0:
            yield i, np.concatenate(feats.pop(i))


def _encode(encoder, images: Iterator[np.ndarray], threads: int) -> Iterator[np.ndarray]:
    """Features (N, 5, D) of each chunk's images (N, 5, H, W, 3), in order."""
    if encoder.cuda:
        shapes: list[tuple[int, int]] = []

        def flat() -> Iterator[np.ndarray]:
            for views in images:
                shapes.append(views.shape[:2])
                yield views.reshape(-1, *views.shape[2:])

        for features in encoder.encode_stream(flat()):
            yield features.reshape(*shapes.pop(0), -1)
        return
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)  # each encoder thread is one core's worth; see the module docstring
    pool = ThreadPoolExecutor(threads, thread_name_prefix="clip-encode", initializer=torch.set_num_threads, initargs=(1,))
    try:
        yield from ordered_map(lambda views: encode_views(encoder, views), images, pool, threads + 1)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        torch.set_num_threads(before)


def _render(jobs: Iterator[dict], options: RenderOptions) -> Iterator[np.ndarray]:
    """Images of each pose batch, in order, from ``options.workers`` processes (or this one)."""
    if options.workers == 0:
        init_worker(options.render)
        yield from map(render_in_worker, jobs)
        return
    pool = worker_pool(options.workers, "spawn", init_worker, (options.render,))
    try:
        yield from ordered_map(render_in_worker, jobs, pool, 2 * options.workers)
    except BrokenProcessPool as exc:
        raise RenderError(
            "a render worker process died (killed, or out of memory); the finished shards are intact; "
            "rerun the same command to resume"
        ) from exc
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
