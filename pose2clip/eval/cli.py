"""`pose2clip eval`: score the paper's six methods against human ratings and write the report.

POSES and TEXTS are the evaluation set (``pose2clip.eval.evalset``), RATINGS the raters' CSV
(``pose2clip.eval.ratings``); every input is checked before any method runs
(``pose2clip.eval.inputs``). Each selected method gives a (P, T) similarity matrix
(``pose2clip.eval.methods``); each is scored against the mean rating (the matrix score, its
bootstrap 95% interval over poses, per text) beside its chance level, the human ceiling and
its normalised score (``pose2clip.eval.bounds``); every pair of methods is tested by one
paired two-level bootstrap with Holm's correction and the methods ranked
(``pose2clip.eval.ranking``), with their rank agreement (``pose2clip.eval.rank_agreement``);
the report's six files are written to OUT (``pose2clip.eval.report``). ``--realism`` adds the
render-realism probe on every render-based method's renders (``pose2clip.eval.realism``;
needs the ``realism`` extra)."""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any

from tyro.conf import OmitArgPrefixes, Positional, arg

from pose2clip.checks import at_least, within
from pose2clip.cli_app import Command
from pose2clip.clip.options import ClipOptions
from pose2clip.eval.methods.registry import VlmRmSettings, method_specs, methods_help, parse_method_names
from pose2clip.render.views import RenderSpec


@dataclass
class EvalOptions:
    """Which methods, which CLIP, which renders, and how the scores are resampled."""

    methods: Annotated[str, arg(help=methods_help())] = "all"
    """comma-separated methods, or all (the help lists the registered ones)"""
    pose2clip: Annotated[str | None, arg(metavar="CKPT")] = None
    """Pose2CLIP checkpoint (a directory or a Hugging Face hub id) (without it, 'all' leaves pose2clip out)"""
    shards: Annotated[Path | None, arg(metavar="DIR")] = None
    """feature shards (`pose2clip render`) to read hq_render features from, for the poses they hold"""
    realism: bool = False
    """also run the render-realism probe (MediaPipe Pose; the 'realism' extra) on every render"""
    render: Annotated[OmitArgPrefixes[RenderSpec], arg(name="renderer")] = field(default_factory=RenderSpec)
    """the high-quality render (body, renderer); image size and GL also of the simulator render"""
    clip: ClipOptions = field(default_factory=ClipOptions)
    """the CLIP of every method (Pose2CLIP: its checkpoint's CLIP); --seed also seeds the bootstrap"""
    vlm_rm_alpha: float = 0.5
    """VLM-RM's projection strength alpha, in [0, 1]"""
    vlm_rm_baseline: str = "a humanoid robot"
    """VLM-RM's baseline text"""
    vlm_rm_robot_goal: bool = True
    """VLM-RM's goal is the text with the robot subject (as text_prompt; VLM-RM's own goals), not as given"""
    resamples: int = 9999
    """bootstrap resamples of the intervals and the ranking, and permutations of the chance level"""
    confidence: float = 0.95
    """confidence level of the intervals"""
    resample_texts: bool = False
    """the ranking's bootstrap also draws the texts (its conclusions then reach to other texts like these)"""
    threads: int | None = None
    """torch CPU threads (None: torch's default)"""
    progress: bool = True
    """show progress bars"""
    overwrite: bool = False
    """replace a report already in OUT (without it, eval refuses to write over one)"""

    def __post_init__(self) -> None:
        parse_method_names(self.methods)
        within(self, "vlm_rm_alpha", 0.0, 1.0)
        within(self, "confidence", 0.5, 0.999)
        at_least(self, 100, "resamples")
        at_least(self, 1, "threads", optional=True)

    def method_names(self) -> tuple[str, ...]:
        """The methods to run: ``methods`` parsed; ``all`` leaves out the methods that need a checkpoint when
        none is given."""
        names = parse_method_names(self.methods)
        if self.pose2clip is not None:
            return names
        specs = method_specs()
        need = [n for n in names if "checkpoint" in specs[n].needs]
        if self.methods.strip() == "all":
            return tuple(n for n in names if n not in need)
        if need:
            raise ValueError(f"--methods: method {need[0]!r} needs a checkpoint: pass --pose2clip CKPT")
        return names


@dataclass
class EvalArgs:
    """Score methods against human ratings (similarity-matrix score, intervals, per text) and write a report."""

    poses: Annotated[Positional[Path], arg(metavar="POSES")]
    """evaluation poses: a canonical pose file, one one-frame sequence per pose (datasets/eval/poses.npz)"""
    texts: Annotated[Positional[Path], arg(metavar="TEXTS")]
    """evaluation texts: CSV text_id,text,group (datasets/eval/texts.csv)"""
    ratings: Annotated[Positional[Path], arg(metavar="RATINGS")]
    """ratings: CSV rater,pose_id,text_id,score (score in [0, 1]; `pose2clip rate` writes the page that collects them)"""
    out: Annotated[Path, arg(aliases=("-o",))]
    """report folder (report.md, report.json, matrices.png, forest.png, scores.csv, scores.tex)"""
    options: Annotated[EvalOptions, arg(name="")] = field(default_factory=EvalOptions)


def run_eval(args: EvalArgs) -> dict[str, Any]:
    """Run the evaluation: load, compute every method's matrix, score, probe realism, write the report.

    Returns the run's summary (method -> score and interval, seconds, notes, report paths).
    Bad inputs raise before any model is built (``pose2clip.eval.inputs``: ``PoseDataError``
    naming file, row and field; OUT a file or holding an earlier report).
    """
    from pose2clip.eval.inputs import load_eval_inputs
    from pose2clip.eval.ratings import agreement
    from pose2clip.eval.report import REPORT_FILES

    o = args.options
    names = o.method_names()
    vlm_rm = VlmRmSettings(o.vlm_rm_alpha, o.vlm_rm_baseline, o.vlm_rm_robot_goal)
    specs = method_specs()
    robot = any(specs[n].robot_texts(vlm_rm) for n in names)
    inputs = load_eval_inputs(args.poses, args.texts, args.ratings, out=args.out, overwrite=o.overwrite,
                              report_files=REPORT_FILES, robot_rewrite=robot, clip_model=o.clip.model,
                              extra_texts=[("--vlm-rm-baseline", o.vlm_rm_baseline)] if "vlm_rm" in names else [])
    poses, texts, ratings = inputs.poses, inputs.texts, inputs.ratings
    probe = _realism_probe() if o.realism else None
    if o.shards is not None and not Path(o.shards).is_dir():
        raise FileNotFoundError(f"--shards {o.shards}: no such shard directory")

    import numpy as np
    import torch
    from tqdm import tqdm

    from pose2clip.eval.bounds import chance_level, human_ceiling, normalized_score
    from pose2clip.eval.methods.clip import SharedClip
    from pose2clip.eval.methods.hq import HQRenders
    from pose2clip.eval.methods.registry import MethodParts, build_method, probe_renders
    from pose2clip.eval.methods.sim import SimRenders
    from pose2clip.eval.rank_agreement import DEFAULT_RESAMPLES as RANK_RESAMPLES
    from pose2clip.eval.rank_agreement import rank_agreement
    from pose2clip.eval.ranking import rank_methods
    from pose2clip.eval.report import write_report
    from pose2clip.eval.score import per_text_intervals, score_method

    if o.threads:
        torch.set_num_threads(o.threads)
    clip = SharedClip(o.clip, o.progress)
    render = o.render.sized(clip.image.input_size[0])  # unset: the CLIP's input size
    needs = {need for n in names for need in specs[n].needs}
    sim = SimRenders(render.image_size, render.gl_platform, o.progress) if "sim" in needs else None
    hq = HQRenders(render, o.progress)  # its front views are the report's thumbnails
    parts = MethodParts(clip, sim, hq, o.pose2clip, o.shards, vlm_rm)
    matrices: dict[str, np.ndarray] = {}
    seconds: dict[str, float] = {}
    notes: list[str] = []
    try:
        for name in tqdm(names, desc="methods", unit="method", disable=not o.progress):
            start = time.perf_counter()
            method = build_method(name, parts)
            matrix = np.asarray(method.similarity(poses.poses, texts.texts), np.float64)
            if matrix.shape != (len(poses), len(texts.texts)) or not np.isfinite(matrix).all():
                raise RuntimeError(f"method {name!r} gave a matrix of shape {matrix.shape} "
                                   f"{'with NaN/Inf ' if matrix.size and not np.isfinite(matrix).all() else ''}"
                                   f"(expected a finite ({len(poses)}, {len(texts.texts)}))")
            matrices[name], seconds[name] = matrix, time.perf_counter() - start
            notes += _method_notes(method, poses.ids)
        thumbnails = hq.images(poses.poses)[:, 0]
        realism = probe_renders(names, parts, poses.poses, probe) if probe else None
    finally:
        if sim is not None:
            sim.close()
        hq.close()

    results = [score_method(n, matrices[n], ratings.ground_truth, texts.ids, o.resamples, o.clip.seed, o.confidence)
               for n in names]
    chance = {r.name: chance_level(matrices[r.name], ratings.ground_truth, r.score.value, r.name, texts.ids,
                                   o.resamples, o.clip.seed, o.confidence) for r in results}
    ceiling = human_ceiling(ratings, o.resamples, o.clip.seed, o.confidence)
    text_intervals = {n: per_text_intervals(matrices[n], ratings.ground_truth, n, texts.ids, o.resamples, o.clip.seed,
                                            o.confidence) for n in names}
    normalized = {n: normalized_score(matrices[n], ratings.ground_truth, chance[n], ratings, n, texts.ids,
                                      o.resamples, o.clip.seed, o.confidence) for n in names}
    ranking = rank_methods(matrices, ratings, texts.ids, o.resamples, o.clip.seed, o.confidence, o.resample_texts) \
        if len(matrices) > 1 else None
    ranks = {n: rank_agreement(matrices[n], ratings.ground_truth, min(o.resamples, RANK_RESAMPLES), o.clip.seed,
                               o.confidence) for n in names}
    run = {
        "methods": list(names), "clip": clip.provenance(), "pose2clip_checkpoint": o.pose2clip,
        "render": asdict(render), "shards": None if o.shards is None else str(o.shards),
        "vlm_rm": asdict(parts.vlm_rm), "seconds": {n: round(s, 2) for n, s in seconds.items()},
        "poses": str(args.poses), "texts": str(args.texts), "ratings": str(args.ratings), "seed": o.clip.seed,
        "bootstrap_resamples": o.resamples, "notes": notes,
        "seconds_note": "a render shared by several methods (and its CLIP encoding) is timed on the first that uses it",
    }
    files = write_report(args.out, results, ratings.ground_truth, poses.ids, texts.ids, texts.texts,
                         thumbnails=thumbnails, agreement=agreement(ratings), realism=realism, run=run,
                         chance=chance, ceiling=ceiling, normalized=normalized, ranking=ranking, rank_agreement=ranks,
                         per_text_interval=text_intervals)
    summary = {
        "scores": {r.name: {"score": round(r.score.value, 4), "low": round(r.score.low, 4),
                            "high": round(r.score.high, 4), "chance": round(chance[r.name].mean, 4),
                            "normalized": None if normalized[r.name] is None else round(normalized[r.name].value, 4)}
                   for r in results},
        "ceiling": None if ceiling is None else round(ceiling.value, 4),
        "seconds": run["seconds"], "notes": notes,
        "report": [str(files.markdown), str(files.json), str(files.png), str(files.csv), str(files.tex),
                   str(files.forest)],
    }
    return summary


def _method_notes(method, pose_ids: list[str]) -> list[str]:
    """What a method has to say about its run: Pose2CLIP's text tower, the poses found in the shards."""
    notes = []
    if getattr(method, "note", None):
        notes.append(f"{method.name}: {method.note}")
    found = getattr(method, "from_shards", None)
    if found is not None:
        hits = [p for p, f in zip(pose_ids, found) if f]
        listed = ", ".join(hits[:20]) + (f" and {len(hits) - 20} more" if len(hits) > 20 else "")
        notes.append(f"{method.name}: {len(hits)} of {len(pose_ids)} poses read from the shards {method.shards}"
                     + (f" ({listed}); the rest rendered and encoded" if hits else "; all rendered and encoded"))
    return notes


def _realism_probe():
    """The realism probe (``probe_realism``), checked to be runnable: a clear error when the ``realism`` extra is absent."""
    from pose2clip.eval.realism import import_mediapipe, probe_realism

    try:
        import_mediapipe()
    except ImportError as exc:
        raise RuntimeError(f"--realism: {exc}") from exc
    return probe_realism


def _run(args: EvalArgs) -> int:
    summary = run_eval(args)
    for name, s in summary["scores"].items():
        normalized = "n/a" if s["normalized"] is None else f"{s['normalized']:.3f}"
        print(f"{name:14s} {s['score']:.3f}  [{s['low']:.3f}, {s['high']:.3f}]  chance {s['chance']:.3f}  "
              f"normalised {normalized}  ({summary['seconds'][name]:.1f} s)")
    if summary["ceiling"] is not None:
        print(f"human ceiling  {summary['ceiling']:.3f}")
    for note in summary["notes"]:
        print(f"note: {note}", file=sys.stderr)
    print("wrote " + ", ".join(summary["report"]))
    return 0


COMMANDS = (Command("eval", EvalArgs, _run),)
__all__ = ["COMMANDS", "EvalArgs", "EvalOptions", "run_eval"]
