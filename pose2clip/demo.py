"""`pose2clip demo`: the whole Pose2CLIP path on the embedded CMU sample, offline.

It builds the canonical pose store from the sample manifest (``datasets/manifests/sample.toml``
of a source checkout), renders the first poses from five views and encodes them with a
randomly initialised CLIP ViT-B/32 (no pretrained weights can be downloaded here, so the
features mean nothing; pass ``--clip-pretrained`` or ``--clip-weights`` to use real ones),
trains Pose2CLIP on the shards, reloads the checkpoint and prints a summary of each stage.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np
from tyro.conf import arg

from pose2clip.checkout import find_in_checkout
from pose2clip.cli_app import Command
from pose2clip.clip.options import RANDOM, ClipOptions

SAMPLE_MANIFEST = Path("datasets") / "manifests" / "sample.toml"
"""Where the sample manifest lies in a source checkout (the wheel does not carry datasets/)."""


@dataclass
class DemoOptions:
    """The whole path (data build, render + encode, fit, reload) on the embedded CMU sample."""

    out: Annotated[Path, arg(aliases=("-o",))] = Path("out/demo")
    """output folder"""
    manifest: Path | None = None
    """manifest to build from (None: the sample manifest of the source checkout)"""
    limit: int = 240
    """poses to render and train on (the first rows of the store)"""
    workers: Annotated[int, arg(aliases=("-j",))] = 1
    """render processes"""
    max_epochs: int = 30
    """training epochs"""
    threads: int = 1
    """torch CPU threads of the training"""
    progress: bool = True
    """show progress bars"""
    clip: ClipOptions = field(default_factory=lambda: ClipOptions(pretrained=RANDOM, autocast="auto"))
    """the CLIP image encoder (random weights by default: offline smoke run); --seed also seeds the fit"""


def find_sample_manifest(start: Path | None = None) -> Path:
    """The sample manifest of the source checkout that holds ``start`` (default: the working directory).

    Looks in ``start`` and its parents, then in the checkout this package was imported from
    (see ``pose2clip.checkout.find_in_checkout``); a ``FileNotFoundError`` says where it looked
    when none has it.
    """
    return find_in_checkout(SAMPLE_MANIFEST, __file__, "the sample manifest", "pass --manifest PATH", start)


def run_demo(options: DemoOptions) -> dict:
    """Run data build -> render + encode -> fit -> reload on a manifest; return each stage's summary."""
    manifest = options.manifest or find_sample_manifest()  # before the heavy imports: a missing one fails fast
    from pose2clip.dataset.build import build_pose_store
    from pose2clip.formats.store import PoseStore
    from pose2clip.model.fit import fit
    from pose2clip.model.network import Pose2CLIP
    from pose2clip.model.options import FitOptions
    from pose2clip.render.options import RenderOptions
    from pose2clip.render.pipeline import render_pose_store

    out = Path(options.out)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {}

    start = time.perf_counter()
    poses = out / "poses.h5"
    report = build_pose_store(manifest, None, poses, progress=options.progress)
    summary["data"] = {"store": str(poses), "seconds": round(time.perf_counter() - start, 1),
                       **{k: report[k] for k in ("frames", "sequences", "split", "bad_files")}}
    _print_stage("1. canonical pose store", summary["data"])

    start = time.perf_counter()
    shards = out / "shards"
    render = render_pose_store(poses, shards, RenderOptions(
        clip=options.clip, workers=options.workers, limit=options.limit, shard_size=max(1, options.limit // 2),
        progress=options.progress))
    summary["render"] = {"shards": str(shards), "seconds": round(time.perf_counter() - start, 1), **render}
    _print_stage("2. five-view renders + CLIP features", summary["render"])

    start = time.perf_counter()
    model_dir = out / "model"
    fitted = fit(shards, model_dir, FitOptions(max_epochs=options.max_epochs, clusters=20, batch_size=64,
                                               seed=options.clip.seed, progress_bar=False, threads=options.threads,
                                               overwrite=True))  # a rerun of the demo replaces its own model
    summary["fit"] = {k: fitted[k] for k in ("parameters", "train_poses", "val_poses", "best", "baselines", "best_dir")}
    summary["fit"]["seconds"] = round(time.perf_counter() - start, 1)
    _print_stage("3. Pose2CLIP training", summary["fit"])

    model = Pose2CLIP.from_pretrained(fitted["best_dir"])
    with PoseStore(poses) as store:
        rows = store.read(np.arange(min(4, len(store))))
    features = model.encode(rows)
    summary["model"] = {"parameters": model.num_parameters(), "encoded": list(features.shape),
                        "norms": [round(float(x), 4) for x in features.norm(dim=1)]}
    _print_stage("4. reloaded checkpoint, poses -> CLIP space", summary["model"])
    (out / "demo_summary.json").write_text(json.dumps(summary, indent=1, default=str))
    return summary


def _print_stage(title: str, info: dict) -> None:
    print(f"\n== {title} ==")
    for key, value in info.items():
        text = json.dumps(value, default=str) if isinstance(value, (dict, list)) else str(value)
        print(f"  {key}: {text if len(text) < 300 else text[:297] + '...'}")


def _run(options: DemoOptions) -> int:
    run_demo(options)
    return 0


COMMANDS = (Command("demo", DemoOptions, _run),)
