"""Render-and-encode pipeline: a pose store in, feature shards and their index out (docs/render.md).

Plan: the first ``limit`` rows of the store are cut into shards of ``shard_size`` consecutive
rows; poses refused by ``check_poses`` are left out of their shard and listed in
``refused.json``. Shard ``i`` always holds the same rows, so a rerun of the same command
skips the shards that the index lists with a matching checksum and redoes the rest; the
result equals an uninterrupted run. Settings that change the features (CLIP model and
weights, body, renderer, rig, pose store, plan) are stored in the index; a rerun with other
settings into the same directory is refused.

Every ``auto`` option (workers, encoder threads, chunk size, autocast) is resolved for this
machine first (``options.resolve_options``); the shard attributes record the resolved values.

Backends (one signature, ``ShardProducer``): ``local`` (:mod:`pose2clip.render.local_backend`)
renders in worker processes (one thread each) that feed the CLIP encoder in this process,
chunk by chunk, so rendering and encoding overlap; ``ray`` (:mod:`pose2clip.render.ray_backend`)
runs whole shards on Ray actors that each hold a renderer and an encoder. Either way this
process writes the shards and the index, so nothing but it needs the output disk.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from pose2clip import __version__
from pose2clip.formats.atomic import write_text_atomic
from pose2clip.formats.canonical import POSE_FIELDS
from pose2clip.formats.shards import (
    REFUSED_NAME,
    file_sha256,
    read_index,
    shard_name,
    shard_number,
    write_index,
    write_shard,
)
from pose2clip.formats.store import PoseStore
from pose2clip.render.encode import NUM_VIEWS, shared_encoder
from pose2clip.render.machine import this_machine
from pose2clip.render.options import BACKENDS, RenderError, RenderOptions, resolve_options
from pose2clip.render.pose_checks import Refusal, check_poses
from pose2clip.render.views import render_provenance

_CHECK_BLOCK = 65536

#: A backend: (store, rows of every shard, pending shard numbers, options, progress bar) ->
#: (shard number, features (N, 5, D)) of each pending shard, in any order.
ShardProducer = Callable[[PoseStore, Sequence[np.ndarray], list[int], RenderOptions, object],
                         Iterator[tuple[int, np.ndarray]]]


@dataclass
class ShardPlan:
    """Which store rows go to which shard, and which rows were refused."""

    shards: list[np.ndarray]
    refusals: list[Refusal]
    rows_considered: int


def plan_shards(store: PoseStore, limit: int | None, shard_size: int) -> ShardPlan:
    """Cut the first ``limit`` rows of the store into shards, leaving out refused poses."""
    if shard_size < 1:
        raise ValueError(f"shard size must be at least 1, got {shard_size}")
    total = len(store) if limit is None else min(int(limit), len(store))
    refusals: list[Refusal] = []
    for start in range(0, total, _CHECK_BLOCK):
        rows = np.arange(start, min(start + _CHECK_BLOCK, total))
        refusals += check_poses(store.read(slice(rows[0], rows[-1] + 1)), rows)
    refused = np.array([r.pose_row for r in refusals], np.int64)
    shards = []
    for start in range(0, total, shard_size):
        rows = np.arange(start, min(start + shard_size, total))
        shards.append(rows[~np.isin(rows, refused)])
    return ShardPlan(shards, refusals, total)


def shard_rows(store: PoseStore, rows: np.ndarray) -> dict[str, np.ndarray]:
    """The shard row fields (pose, provenance, strings) of these store rows."""
    data = store.read(rows) if len(rows) else {k: v[:0] for k, v in store.read(slice(0, 0)).items()}
    seq = data["sequence_id"]
    out = {name: data[name] for name in (*POSE_FIELDS, "root_height", "sequence_id", "frame")}
    out["pose_row"] = np.asarray(rows, np.int64)
    out["sequence"] = np.asarray(store.sequence_names, dtype=object)[seq]
    out["source"] = np.asarray(store.sequence_sources, dtype=object)[seq]
    out["split"] = np.asarray(store.sequence_splits, dtype=object)[seq]
    return out


def render_pose_store(poses_path: str | os.PathLike, out_dir: str | os.PathLike, options: RenderOptions | None = None) -> dict:
    """Render and encode a pose store into feature shards; resume where a previous run stopped.

    Returns a summary: shards planned/written/skipped, rows written, refused poses, seconds
    and poses per second of this run, and the resolved workers, encoder threads, chunk size
    and autocast dtype.
    """
    options = options or RenderOptions()
    if options.backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {options.backend!r}")
    out_dir = Path(out_dir)
    started = time.perf_counter()
    with PoseStore(poses_path) as store:  # a bad store fails before the encoder is built
        encoder = shared_encoder(options.clip)
        options = resolve_options(options, this_machine(), encoder.autocast, encoder.device)
        options = replace(options, render=options.render.sized(encoder.input_size[0]))
        plan = plan_shards(store, options.limit, options.shard_size)
        attrs = _attrs(poses_path, store, options)
        index = _open_index(out_dir, attrs, plan)
        _write_json(out_dir / REFUSED_NAME, _refusal_report(store, plan.refusals))
        finished = _finished_shards(out_dir, index)
        pending = [i for i in range(len(plan.shards)) if i not in finished]
        todo_rows = sum(len(plan.shards[i]) for i in pending)
        producer = _backend(options.backend)
        bar = _progress(todo_rows, options.progress)
        written = 0
        try:
            for i, features in producer(store, plan.shards, pending, options, bar):
                try:
                    entry = write_shard(out_dir, i, shard_rows(store, plan.shards[i]), features, attrs)
                except OSError as exc:
                    raise RenderError(
                        f"writing shard {out_dir / shard_name(i)} failed ({exc}); the {len(index['shards'])} "
                        "finished shards are intact; free space and rerun the same command to resume"
                    ) from exc
                index["shards"] = [e for e in index["shards"] if e["file"] != entry["file"]] + [entry]
                write_index(out_dir, index)
                written += entry["rows"]
        finally:
            bar.close()
    seconds = time.perf_counter() - started
    return {
        "out_dir": str(out_dir),
        "shards_planned": len(plan.shards),
        "shards_written": len(pending),
        "shards_skipped": len(finished),
        "rows_written": written,
        "rows_planned": sum(len(s) for s in plan.shards),
        "refused": len(plan.refusals),
        "seconds": seconds,
        "poses_per_s": written / seconds if seconds > 0 else 0.0,
        "workers": options.workers,
        "encoder_threads": 1 if encoder.cuda else options.encoder_threads,
        "chunk_size": options.chunk_size,
        "clip_autocast": encoder.autocast,
    }


def _attrs(poses_path, store: PoseStore, options: RenderOptions) -> dict:
    """Everything that determines the features, stored in every shard and in the index."""
    encoder_info = shared_encoder(options.clip).provenance()
    return {
        "package_version": __version__,
        "pose_store": Path(poses_path).name,
        "pose_store_sha256": file_sha256(poses_path),
        "pose_store_rows": len(store),
        "shard_size": options.shard_size,
        "limit": -1 if options.limit is None else int(options.limit),
        "chunk_size": options.chunk_size,
        "views": NUM_VIEWS,
        **render_provenance(options.render),
        **encoder_info,
    }


def _open_index(out_dir: Path, attrs: dict, plan: ShardPlan) -> dict:
    """The output directory's index, checked against this run's settings (or a new one)."""
    index = read_index(out_dir)
    plan_info = {"shards": len(plan.shards), "rows": sum(len(s) for s in plan.shards), "refused": len(plan.refusals)}
    normal = json.loads(json.dumps(attrs))
    if index["shards"]:
        old = index.get("attrs", {})
        changed = sorted(k for k in set(old) | set(normal) if old.get(k) != normal.get(k))
        if changed or index.get("plan") != plan_info:
            raise RenderError(
                f"{out_dir / 'index.json'}: the finished shards were made with other settings "
                f"(differing: {changed or ['plan']}); use a new output directory or the same settings"
            )
    out_dir.mkdir(parents=True, exist_ok=True)
    return dict(index, attrs=normal, plan=plan_info)


def _finished_shards(out_dir: Path, index: dict) -> set[int]:
    """Shard numbers the index lists whose files exist with the recorded checksum."""
    kept = [e for e in index["shards"] if (out_dir / e["file"]).is_file() and file_sha256(out_dir / e["file"]) == e["sha256"]]
    index["shards"] = kept
    return {shard_number(e["file"]) for e in kept}


def _refusal_report(store: PoseStore, refusals: list[Refusal]) -> list[dict]:
    """Refusals with the sequence name and source frame of each refused pose."""
    rows = np.array([r.pose_row for r in refusals], np.int64)
    frames = store.read(rows)["frame"] if len(rows) else []
    return [
        asdict(r) | {"sequence": store.sequence_names[store.sequence_id[r.pose_row]], "frame": int(f)}
        for r, f in zip(refusals, frames, strict=True)
    ]


def _write_json(path: Path, value) -> None:
    """Replace ``path`` with ``value`` as indented JSON, atomically."""
    write_text_atomic(path, json.dumps(value, indent=1))


def _progress(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="pose", desc="render+encode", disable=not enabled, file=sys.stderr, smoothing=0.1)


def _backend(name: str) -> ShardProducer:
    """The shard producer of a backend (imported on use: Ray is heavy)."""
    if name == "ray":
        from pose2clip.render.ray_backend import ray_shards

        return ray_shards
    from pose2clip.render.local_backend import local_shards

    return local_shards
