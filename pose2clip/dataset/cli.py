"""`pose2clip data scan|build`: inspect a manifest's files, build the canonical pose store."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

from tyro.conf import Positional, arg

from pose2clip.cli_app import Command


@dataclass
class ScanArgs:
    """Files and frames found per source vs the manifest's expectation; bad files."""

    manifest: Annotated[Positional[Path], arg(metavar="MANIFEST")]
    """manifest TOML (datasets/manifests/*.toml)"""
    root: Path | None = None
    """data root (None: the manifest's own root)"""
    workers: Annotated[int | None, arg(aliases=("-j",))] = None
    """worker processes that read the motion files (None: one per CPU)"""
    json: Annotated[Path | None, arg(metavar="FILE")] = None
    """also write the report as JSON to FILE"""
    progress: bool = True
    """show a progress bar"""


@dataclass(kw_only=True)
class BuildArgs(ScanArgs):
    """Build the canonical pose store (HDF5) with its split and report."""

    out: Annotated[Path, arg(aliases=("-o",))]
    """pose store to write (e.g. poses.h5)"""
    resume: bool = True
    """keep OUT.parts/ after a crash and reuse it on the next run"""


def run_scan(args: ScanArgs) -> int:
    """Print the scan summary; exit status 1 when no readable frame was found."""
    from pose2clip.dataset.build import scan_manifest

    report = scan_manifest(args.manifest, args.root, workers=args.workers, progress=args.progress)
    _save_json(args.json, report)
    print(f"manifest {report['manifest']} ({report['manifest_file']}), root {report['root']}")
    print(f"{'source':<16}{'kind':<10}{'files':>8}{'ok':>8}{'empty':>7}{'bad':>6}{'frames':>12}"
          f"{'at rate':>12}{'expected':>12}")
    for name, row in report["sources"].items():
        expected = row["expected_frames"]
        print(f"{name:<16}{row['kind']:<10}{row['files_found']:>8}{row['files_ok']:>8}{row['files_empty']:>7}"
              f"{row['files_bad']:>6}{row['frames']:>12,}{row['frames_at_rate']:>12,}"
              f"{'-' if expected is None else format(expected, ','):>12}{_ratio(row['frames_at_rate'], expected)}")
    _print_problems(report)
    return 0 if any(r["frames"] for r in report["sources"].values()) else 1


def run_build(args: BuildArgs) -> int:
    """Build the store and print its summary; exit status 1 when nothing could be built."""
    from pose2clip.dataset.build import build_pose_store

    report = build_pose_store(args.manifest, args.root, args.out, workers=args.workers, resume=args.resume,
                              progress=args.progress)
    _save_json(args.json, report)
    print(f"manifest {report['manifest']}, root {report['root']}")
    print(f"{'source':<16}{'files':>8}{'ok':>8}{'empty':>7}{'bad':>6}{'sequences':>11}{'at rate':>12}"
          f"{'dup. removed':>14}{'frames':>12}")
    for name, row in report["sources"].items():
        print(f"{name:<16}{row['files_found']:>8}{row['files_ok']:>8}{row['files_empty']:>7}{row['files_bad']:>6}"
              f"{row['sequences']:>11,}{row['frames_at_rate']:>12,}{row['duplicates_removed']:>14,}"
              f"{row['frames']:>12,}")
    split = report["split"]
    print(f"split (val fraction {split['val_fraction']}, seed {split['seed']}): "
          f"train {split['train']['sequences']:,} sequences / {split['train']['frames']:,} frames, "
          f"val {split['val']['sequences']:,} sequences / {split['val']['frames']:,} frames")
    _print_problems(report)
    if not report["written"]:
        print("pose2clip data build: error: no frame could be loaded; nothing was written", file=sys.stderr)
        return 1
    print(f"wrote {report['output']}: {report['frames']:,} frames in {report['sequences']:,} sequences "
          f"({report['load_seconds']:.1f} s)")
    return 0


def _ratio(found: int, expected: int | None) -> str:
    return f"  ({100 * found / expected:.1f}% of expected)" if expected else ""


def _print_problems(report: dict) -> None:
    for name, row in report["sources"].items():
        for glob in row["unmatched_globs"]:
            print(f"missing: source {name}: no file matches {glob!r}")
    for bad in report["bad_files"]:
        print(f"bad file (source {bad['source']}): {bad['error']}")
    for kept in report.get("implausible_kept_files", []):
        print(f"kept although implausible (source {kept['source']}, keep_implausible): {kept['file']}: "
              + "; ".join(kept["problems"]))


def _save_json(path: Path | None, report: dict) -> None:
    if path:
        with open(path, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=1, sort_keys=True)


COMMANDS = (
    Command("data scan", ScanArgs, run_scan),
    Command("data build", BuildArgs, run_build),
)
