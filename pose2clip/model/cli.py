"""`pose2clip cluster`, `fit` (flags from ``ClusterOptions`` / ``FitOptions``) and `import-reference`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

from tyro.conf import Positional, arg

from pose2clip.cli_app import Command
from pose2clip.model.options import ClusterOptions, FitOptions


@dataclass
class ClusterArgs:
    """k-means++ clusters of the shards' training poses (fit makes them too)."""

    shard_dir: Annotated[Positional[Path], arg(metavar="SHARD_DIR")]
    """directory of feature shards (with index.json)"""
    options: Annotated[ClusterOptions, arg(name="")] = field(default_factory=ClusterOptions)
    out: Annotated[Path | None, arg(aliases=("-o",))] = None
    """directory for the clusters file (None: SHARD_DIR)"""
    force: bool = False
    """cluster again even if a current clusters file exists"""


@dataclass
class FitArgs:
    """Train Pose2CLIP on feature shards; the best checkpoint is chosen by validation cosine."""

    shard_dir: Annotated[Positional[Path], arg(metavar="SHARD_DIR")]
    """directory of feature shards (with index.json)"""
    out: Annotated[Path, arg(aliases=("-o",))]
    """checkpoint directory (best/, last/, logs/, summary.json)"""
    options: Annotated[FitOptions, arg(name="")] = field(default_factory=FitOptions)


@dataclass
class ImportReferenceArgs:
    """Convert a GROVE authors' Pose2CLIP .pth (a pickled module) into a checkpoint, running none of its code."""

    file: Annotated[Positional[Path], arg(metavar="FILE")]
    """the authors' file (pose2clip.pth, blender_model.pth, calm.pth, hybrid.pth; docs/model.md)"""
    out: Annotated[Path, arg(aliases=("-o",))]
    """checkpoint directory to write (config.json, model.safetensors, README.md)"""
    encoding: str | None = None
    """the input encoding to record (None: by the input width, 45 grove_calm15_euler, 73 grove_smpl24_euler_height)"""
    clip_model: str = "ViT-B-32"
    """the open_clip model the features were distilled from (the text tower's; the released files': ViT-B-32)"""
    clip_pretrained: str = "laion2b_s34b_b79k"
    """its weights: an open_clip tag or a local file (the released files': laion2b_s34b_b79k)"""
    clip_random_seed: int | None = None
    """the seed of random CLIP weights (--clip-pretrained random; smoke tests only)"""
    force: bool = False
    """replace a checkpoint already in OUT"""


def run_cluster(args: ClusterArgs) -> int:
    """Cluster the shards and print where the files went and the inertia."""
    from pose2clip.model.shard_clusters import ensure_clusters

    o = args.options
    path, info = ensure_clusters(args.shard_dir, o.encoding, o.clusters, o.seed, args.force, args.out)
    print(f"{'reused' if info['reused'] else 'wrote'} {path} ({info['algorithm']}, k={info['k']})")
    print(f"inertia: {info['inertia']:.6g}")
    if not info["reused"]:
        print(f"cluster sizes: {info['smallest']}..{info['largest']} training poses; histogram {path.with_suffix('.png')}")
    return 0


def run_fit(args: FitArgs) -> int:
    """Train and print the summary's headline figures."""
    from pose2clip.model.fit import fit

    summary = fit(args.shard_dir, args.out, args.options)
    if summary["global_rank"] != 0:  # DDP: the other processes stay quiet
        return 0
    print(f"Pose2CLIP: {summary['parameters']:,} parameters; {summary['train_poses']} training poses, "
          f"{summary['val_poses']} held-out")
    print(format_comparison(summary))
    print(f"best checkpoint: {summary['best_dir']}")
    return 0


def run_import_reference(args: ImportReferenceArgs) -> int:
    """Convert, load back, and print what was written."""
    from pose2clip.model.reference import import_reference

    clip = (args.clip_model, args.clip_pretrained, args.clip_random_seed)
    out, config = import_reference(args.file, args.out, args.encoding, clip, args.force)
    widths = " -> ".join(str(w) for w in [config.input_dim, *config.hidden, config.output_dim])
    print(f"wrote {out}: {widths}, ReLU, raw inputs; encoding {config.encoding}")
    print(f"source: {config.source.get('release', config.source['file'])} (sha256 {config.source['sha256'][:12]}, "
          f"saved on {config.source['saved_on'] or 'no storage'})")
    return 0


def format_comparison(summary: dict) -> str:
    """A small table of the best epoch's figures next to the two trivial predictors."""
    best = summary["best"]
    rows = [("Pose2CLIP", "val"), ("mean feature", "baseline_mean"), ("nearest pose", "baseline_nearest")]
    lines = [f"{'':14s} {'mse':>9s} {'cosine':>7s} {'top1':>6s} {'top5':>6s}   ({summary['eval_poses']} held-out poses)"]
    for label, prefix in rows:
        f = {k: best.get(f"{prefix}/{k}", float("nan")) for k in ("mse", "cosine", "top1", "top5")}
        lines.append(f"{label:14s} {f['mse']:9.5f} {f['cosine']:7.4f} {f['top1']:6.3f} {f['top5']:6.3f}")
    lines.append(f"all held-out poses: cosine {best.get('val/cosine_all', float('nan')):.4f} (epoch {best.get('epoch')})")
    return "\n".join(lines)


COMMANDS = (
    Command("cluster", ClusterArgs, run_cluster),
    Command("fit", FitArgs, run_fit),
    Command("import-reference", ImportReferenceArgs, run_import_reference),
)
