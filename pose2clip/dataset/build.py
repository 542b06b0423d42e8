"""Scanning a manifest's files and building the canonical pose store from them.

``scan_manifest`` reads every file (without canonicalising, where the source allows) and
reports files and frames found per source against the manifest's expectations, with the globs
that matched nothing and the files that could not be read.

``build_pose_store`` loads every file into canonical poses, keeps one frame in ``rate``
(before canonicalising, for loaders that take a ``step``), de-duplicates, names each sequence
by its file's path under the data root, optionally cuts sequences into segments, splits them
by sequence and appends them to the pose store as each file's result arrives, in the planned
file order (``store.PoseStoreWriter``, atomic), so the main process holds a few files' poses
at a time, not the whole store; the build report is saved with the store. A bad file is
listed in the report with its error and the build goes on with the others. Files are loaded
in parallel worker processes.

Resuming: each finished file's poses are kept in ``OUT.parts/`` (canonical pose files, keyed
by the file's path, size, modification time and the source's settings); a build that was
killed picks them up instead of loading those files again. The folder is removed once the
store is written.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from pathlib import Path

from tqdm import tqdm

from pose2clip import __version__
from pose2clip.dataset.downsample import deduplicate, downsample
from pose2clip.dataset.manifest import (
    Manifest,
    SplitRule,
    find_source_files,
    load_manifest,
)
from pose2clip.dataset.split import segment, split_of
from pose2clip.formats.atomic import write_text_atomic
from pose2clip.formats.canonical import PoseSequence
from pose2clip.formats.errors import PoseDataError
from pose2clip.formats.posefile import load_pose_file, save_pose_file
from pose2clip.formats.store import SPLITS, PoseStoreWriter
from pose2clip.parallel import ordered_map, worker_pool
from pose2clip.sources.amass import read_amass
from pose2clip.sources.motionx import read_motionx
from pose2clip.sources.registry import get_loader

SCAN_SCHEMA = "pose2clip.scan-report/1"
BUILD_SCHEMA = "pose2clip.build-report/1"
# Readers that count frames without canonicalising (the costly step), by source kind.
FRAME_COUNTERS: dict[str, Callable[..., PoseSequence | list[PoseSequence] | None]] = {
    "amass": read_amass,
    "motionx": read_motionx,
    "canonical": load_pose_file,
}
_CACHE_VERSION = 2  # 2: entries carry the mocap import report


@dataclass(frozen=True)
class FileTask:
    """One file of one source, with everything a worker needs to load it."""

    source: str
    kind: str
    path: Path
    relpath: str
    options: dict
    rate: int
    dedup_deg: float


def _as_manifest(manifest: Manifest | str | os.PathLike) -> Manifest:
    return manifest if isinstance(manifest, Manifest) else load_manifest(manifest)


def plan_files(manifest: Manifest, root: Path) -> tuple[list[FileTask], dict[str, list[str]]]:
    """The file tasks of every source in manifest order, and the globs of each source that matched nothing.

    A file matched by two sources is a PoseDataError naming both (it would be stored twice).
    """
    if not root.is_dir():
        raise PoseDataError(str(root), "root", "an existing data directory", "no such directory")
    tasks, unmatched, owner = [], {}, {}
    for spec in manifest.sources:
        files, unmatched[spec.name] = find_source_files(spec, root)
        for p in files:
            rel = p.relative_to(root).as_posix()
            if rel in owner:
                raise PoseDataError(
                    str(manifest.path), f"sources.{spec.name}.files",
                    f"globs that match no file of another source (or an `exclude` in one of them)",
                    f"{rel!r}, which sources.{owner[rel]}.files matches too",
                )
            owner[rel] = spec.name
        options = spec.loader_options(root)
        tasks += [
            FileTask(spec.name, spec.kind, p, p.relative_to(root).as_posix(), options, spec.rate, spec.dedup_deg)
            for p in files
        ]
    return tasks, unmatched


def _error_entry(task: FileTask, exc: Exception) -> dict:
    entry = {"source": task.source, "file": task.relpath, "status": "bad", "error": str(exc)}
    if isinstance(exc, PoseDataError):
        entry |= {"field": exc.field, "expected": exc.expected, "found": exc.found}
    else:
        entry["error"] = f"{task.path}: {type(exc).__name__}: {exc}"
    return entry


# Report keys that describe one run, not the store: left out of the stored report, so the same
# inputs give the same file, byte for byte (the render's resume keys on the store's SHA-256).
RUN_ONLY_KEYS = ("load_seconds",)
NO_MOTION = "holds no motion (for example an AMASS shape-only file: shape values and no motion key)"


def _check_not_dangling(path: Path) -> None:
    if path.is_symlink() and not path.exists():
        raise PoseDataError(str(path), "file", "a motion file", f"a dangling symbolic link to {os.readlink(path)}")


def _status(seqs: list[PoseSequence]) -> dict:
    """The entry fields saying whether a file gave motion, and why not when it did not."""
    return {"status": "ok"} if seqs else {"status": "empty", "reason": NO_MOTION}


def _scan_file(task: FileTask) -> dict:
    """Frames of one file (raw, and after the rate), or its error."""
    try:
        _check_not_dangling(task.path)
        reader = FRAME_COUNTERS.get(task.kind) or get_loader(task.kind)
        result = reader(task.path, **task.options)
    except Exception as exc:  # every failure of one file is reported, the scan goes on
        return _error_entry(task, exc)
    seqs = [] if result is None else [result] if isinstance(result, PoseSequence) else list(result)
    return {
        "source": task.source,
        "file": task.relpath,
        **_status(seqs),
        "sequences": len(seqs),
        "frames": sum(len(s) for s in seqs),
        "frames_at_rate": sum(math.ceil(len(s) / task.rate) for s in seqs),
    } | _import_entry(seqs)


def _import_entry(seqs: list[PoseSequence]) -> dict:
    """What a mocap loader recognised and checked (``PoseSequence.import_report``), for the file's report entry."""
    reports = [s.import_report for s in seqs if s.import_report is not None]
    if not reports:
        return {}
    entry = {"import": reports[0] if len(reports) == 1 else reports}
    if not all(r.get("plausible", True) for r in reports):
        entry["implausible_kept"] = 1
    return entry


def _load_file(task: FileTask) -> list[PoseSequence]:
    """Canonical, downsampled sequences of one file, named and attributed for the store."""
    loader = get_loader(task.kind)
    if "step" in inspect.signature(loader).parameters:
        seqs = loader(task.path, step=task.rate, **task.options)
    else:
        seqs = [downsample(s, task.rate) for s in loader(task.path, **task.options)]
    named = []
    for s in seqs:
        name = task.relpath if len(seqs) == 1 else f"{task.relpath}#{s.sequence}"
        s = replace(s, source=task.source, sequence=name, file=task.relpath)
        s.validate()
        named.append(s)
    return named


def _cache_key(task: FileTask) -> str:
    stat = task.path.stat()
    ident = [task.relpath, stat.st_size, stat.st_mtime_ns, task.kind, task.options, task.rate, task.dedup_deg,
             _CACHE_VERSION, __version__]
    return hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:32]


def _build_file(job: tuple[FileTask, Path | None]) -> tuple[dict, list[PoseSequence]]:
    """Load, thin and de-duplicate one file (or take it from the resume cache)."""
    task, cache = job
    try:
        _check_not_dangling(task.path)
        key = _cache_key(task) if cache else None
        if key and (cache / f"{key}.json").exists():
            entry = json.loads((cache / f"{key}.json").read_text())
            seqs = load_pose_file(cache / f"{key}.npz") if entry["sequences"] else []
            return entry | {"cached": True}, [replace(s, file=task.relpath) for s in seqs]
        seqs = _load_file(task)
        at_rate = sum(len(s) for s in seqs)
        removed = 0
        for i, s in enumerate(seqs):
            seqs[i], n = deduplicate(s, task.dedup_deg)
            removed += n
    except Exception as exc:  # every failure of one file is reported, the build goes on
        return _error_entry(task, exc), []
    entry = {
        "source": task.source,
        "file": task.relpath,
        **_status(seqs),
        "sequences": len(seqs),
        "frames_at_rate": at_rate,
        "duplicates_removed": removed,
        "frames": at_rate - removed,
    } | _import_entry(seqs)
    if key:
        if seqs:
            save_pose_file(cache / f"{key}.npz", seqs)
        write_text_atomic(cache / f"{key}.json", json.dumps(entry))
    return entry | {"cached": False}, seqs


def _run(func: Callable, jobs: list, workers: int | None, progress: bool, what: str) -> Iterator:
    """Results of ``func`` over ``jobs`` in order, in worker processes when that pays.

    At most ``2 * workers`` jobs are in flight, so finished results waiting for an earlier,
    slower one are few, whatever the number of jobs.
    """
    workers = min(workers or os.cpu_count() or 1, len(jobs))
    bar = tqdm(total=len(jobs), unit="file", desc=what, disable=not progress)
    try:
        pool = worker_pool(workers, "fork") if workers > 1 else None
        done = 0  # counted here: a disabled progress bar counts nothing
        try:
            for result in ordered_map(func, jobs, pool, 2 * workers):
                yield result
                done += 1
                bar.update()
        except BrokenProcessPool as exc:
            raise RuntimeError(
                f"a worker process died while loading files (killed, or out of memory?); "
                f"{done} of {len(jobs)} files were done"
            ) from exc
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
    finally:
        bar.close()


def _source_summary(manifest: Manifest, entries: Iterable[dict], unmatched: dict[str, list[str]],
                    counts: tuple[str, ...]) -> dict[str, dict]:
    summary = {
        spec.name: {
            "kind": spec.kind, "rate": spec.rate, "dedup_deg": spec.dedup_deg,
            "expected_frames": spec.expected_frames, "expected_files": spec.expected_files,
            "files_found": 0, "files_ok": 0, "files_empty": 0, "files_bad": 0, "sequences": 0,
            "implausible_kept": 0,
            "unmatched_globs": unmatched.get(spec.name, []),
        } | {c: 0 for c in counts}
        for spec in manifest.sources
    }
    for entry in entries:
        row = summary[entry["source"]]
        row["files_found"] += 1
        row[f"files_{entry['status']}"] += 1
        for c in ("sequences", "implausible_kept", *counts):
            row[c] += entry.get(c, 0)
    return summary


def scan_manifest(
    manifest: Manifest | str | os.PathLike,
    root: str | os.PathLike | None = None,
    *,
    workers: int | None = None,
    progress: bool = False,
) -> dict:
    """Files and frames found per source against the manifest's expectations.

    Args:
        manifest: a ``Manifest`` or the path of a manifest TOML file.
        root: data root (default: the manifest's ``root``).
        workers: worker processes (default: one per CPU).
        progress: show a progress bar on stderr.

    Returns:
        The scan report (JSON-serialisable): per source the files found, readable, empty
        (shape-only) and bad, frames raw and after the rate next to ``expected_frames``, the
        globs that matched nothing; the list of bad files with their errors; ``imports``, per
        mocap file what was recognised and checked; ``implausible_kept_files``.
    """
    manifest = _as_manifest(manifest)
    data_root = manifest.resolve_root(root)
    tasks, unmatched = plan_files(manifest, data_root)
    entries = list(_run(_scan_file, tasks, workers, progress, "scan"))
    return {
        "schema": SCAN_SCHEMA,
        "manifest": manifest.name,
        "manifest_file": str(manifest.path),
        "root": str(data_root),
        "sources": _source_summary(manifest, entries, unmatched, ("frames", "frames_at_rate")),
        "bad_files": [e for e in entries if e["status"] == "bad"],
        "skipped_files": [_skipped(e) for e in entries if e["status"] == "empty"],
        "implausible_kept_files": _implausible(entries),
        "imports": _imports(entries),
    }


def build_pose_store(
    manifest: Manifest | str | os.PathLike,
    root: str | os.PathLike | None,
    out: str | os.PathLike,
    *,
    workers: int | None = None,
    resume: bool = True,
    progress: bool = False,
) -> dict:
    """Build the canonical pose store ``out`` from a manifest's files; return the build report.

    Args:
        manifest: a ``Manifest`` or the path of a manifest TOML file.
        root: data root (None: the manifest's ``root``).
        out: the pose store to write (HDF5, see ``pose2clip.formats.store``).
        workers: worker processes for loading (default: one per CPU).
        resume: keep finished files in ``OUT.parts/`` and reuse them after a crash.
        progress: show a progress bar on stderr.

    Returns:
        The build report (also saved in the store): per source files found / ok / empty /
        bad, sequences, frames after the rate, duplicates removed, frames kept and the
        expectations, ``implausible_kept`` (files kept under ``keep_implausible``); ``bad_files``
        with each error; ``imports``: per mocap file its map, up axis, unit, the joints whose rest
        correction came from the geometry and the plausibility gate's measures;
        ``implausible_kept_files`` with the gate's reasons; the split; ``written`` (False when no
        frame could be loaded, in which case nothing is written and no ``OUT.parts/`` is left).
    """
    start = time.perf_counter()
    manifest = _as_manifest(manifest)
    data_root = manifest.resolve_root(root)
    out = Path(out)
    tasks, unmatched = plan_files(manifest, data_root)
    cache = out.with_name(out.name + ".parts") if resume else None
    if cache:
        cache.mkdir(parents=True, exist_ok=True)
    entries, pieces = [], []
    with PoseStoreWriter(out) as writer:
        for entry, seqs in _run(_build_file, [(t, cache) for t in tasks], workers, progress, "build"):
            entries.append(entry)
            pieces += _write_pieces(writer, seqs, manifest.split)
        report = {
            "schema": BUILD_SCHEMA,
            "manifest": manifest.name,
            "manifest_file": str(manifest.path),
            "root": str(data_root),
            "package_version": __version__,
            "sources": _source_summary(manifest, entries, unmatched,
                                       ("frames_at_rate", "duplicates_removed", "frames")),
            "bad_files": [e for e in entries if e["status"] == "bad"],
            "skipped_files": [_skipped(e) for e in entries if e["status"] == "empty"],
            "implausible_kept_files": _implausible(entries),
            "imports": _imports(entries),
            "files_from_resume_cache": sum(bool(e.get("cached")) for e in entries),
            "split": _split_summary(pieces, manifest.split),
            "sequences": len(pieces),
            "frames": sum(frames for _, frames in pieces),
            "load_seconds": round(time.perf_counter() - start, 3),
            "written": False,
            "output": str(out),
        }
        if report["frames"] == 0:
            writer.discard()
            if cache:
                shutil.rmtree(cache, ignore_errors=True)  # nothing was loaded: no resume folder left behind
            return report
        report["written"] = True
        writer.report = {k: v for k, v in report.items() if k not in RUN_ONLY_KEYS}
    if cache:
        shutil.rmtree(cache, ignore_errors=True)
    return report


def _imports(entries: list[dict]) -> list[dict]:
    """Per mocap file: what its loader recognised (map, up axis, unit, rest corrections) and the gate's measures."""
    return [{"source": e["source"], "file": e["file"], "import": e["import"]} for e in entries if "import" in e]


def _implausible(entries: list[dict]) -> list[dict]:
    """Files kept under ``keep_implausible`` although they failed the plausibility gate, with its reasons."""
    out = []
    for e in entries:
        if e.get("implausible_kept"):
            reports = e["import"] if isinstance(e["import"], list) else [e["import"]]
            problems = [p for r in reports for p in r["plausibility"]["problems"]]
            out.append({"source": e["source"], "file": e["file"], "problems": problems})
    return out


def _skipped(entry: dict) -> dict:
    return {k: entry[k] for k in ("source", "file", "reason")}


def _write_pieces(writer: PoseStoreWriter, seqs: list[PoseSequence], rule: SplitRule) -> list[tuple[str, int]]:
    """Cut one file's sequences into pieces, split them by name and append them; return (split, frames) of each."""
    written = []
    for seq in seqs:
        for piece in segment(seq, rule.segment_seconds):
            split = split_of(piece.sequence, rule.val_fraction, rule.seed)
            writer.append(piece, split)
            written.append((split, len(piece)))
    return written


def _split_summary(pieces: list[tuple[str, int]], rule: SplitRule) -> dict:
    """The split rule and, per split, the sequences and frames (from each piece's split and frame count)."""
    summary = {"val_fraction": rule.val_fraction, "seed": rule.seed, "segment_seconds": rule.segment_seconds}
    for name in SPLITS:
        chosen = [frames for split, frames in pieces if split == name]
        summary[name] = {"sequences": len(chosen), "frames": sum(chosen)}
    return summary
