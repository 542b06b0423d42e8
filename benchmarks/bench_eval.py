"""Benchmark of the evaluation's six methods: seconds per pose-text matrix entry and per pose.

Each method computes its (P, T) matrix from cold (no render or feature cached from another
method), the methods taking turns ``--repeat`` times and the best time of each kept (other
processes on a shared machine only ever add time), on P poses of the shipped evaluation set and its T texts, with one CLIP model (random
ViT-B-32 by default: the real model's size and compute; speed does not depend on the weights)
and, for Pose2CLIP, a checkpoint of the paper's widths (random weights, saved and loaded
through ``from_pretrained``). Printed per method: seconds for the whole matrix, per entry
(/ P T) and per pose (/ P), the text-encoding share (the same for every method), and Pose2CLIP's
speed-up over each render-based method measured in the same run (whole matrix, and the pose
side alone: a render method's matrix time less its text encoding, against ``Pose2CLIP.encode``
of the same poses timed alone).

Run: ``.venv/bin/python benchmarks/bench_eval.py [--poses 8] [--repeat 3] [--clip-model ViT-B-32] [--threads N]``;
``--smoke``: 2 poses x 3 texts, 64 px views, a tiny CLIP (``smoke_clip.py``), one run, one thread (seconds; checks
that it runs, for tests).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
os.environ.setdefault("MUJOCO_GL", "osmesa")

from smoke_clip import tiny_clip_config  # noqa: E402  (benchmarks/: the --smoke run's CLIP)

from pose2clip.render.machine import this_machine  # noqa: E402

SMOKE = {"poses": 2, "texts": 3, "repeat": 1, "image_size": 64, "threads": 1}  # --smoke: every method, tiny sizes


def machine() -> str:
    """One line naming the machine (CPU model, cores, native bf16, GPU) and its load when the run starts."""
    return f"{this_machine().describe()}; load average {os.getloadavg()[0]:.1f} at start"


def timed_methods(n_poses: int, repeat: int, clip_model: str, image_size: int, n_texts: int | None = None) -> dict:
    """Seconds of each method's matrix (the best of ``repeat`` cold runs), of encoding the texts alone and of
    ``Pose2CLIP.encode`` of the poses alone; every run's seconds under ``runs``. ``n_texts``: the first texts of
    the shipped set only (None: all)."""
    import numpy as np

    from pose2clip.clip.options import ClipOptions
    from pose2clip.eval.evalset import load_eval_poses, load_texts, shipped_eval_set
    from pose2clip.eval.methods import METHOD_NAMES, MethodParts, build_method
    from pose2clip.eval.methods.clip import SharedClip
    from pose2clip.eval.methods.hq import HQRenders
    from pose2clip.eval.methods.prompts import robot_prompt
    from pose2clip.eval.methods.sim import SimRenders
    from pose2clip.model.config import Pose2CLIPConfig
    from pose2clip.model.network import Pose2CLIP
    from pose2clip.render.views import RenderSpec

    poses_file, texts_file = shipped_eval_set()
    every = load_eval_poses(poses_file)
    pick = np.linspace(0, len(every) - 1, n_poses).round().astype(int)  # spread over key poses and CMU frames
    poses = {k: v[pick] for k, v in every.poses.items()}
    texts = load_texts(texts_file).texts[:n_texts]
    clip = SharedClip(ClipOptions(model=clip_model, pretrained="random"))
    with tempfile.TemporaryDirectory() as tmp:
        config = Pose2CLIPConfig(hidden=[256, 1024], output_dim=clip.dim, clip_model=clip.image.model_name,
                                 clip_pretrained="random", clip_random_seed=clip.image.seed)
        Pose2CLIP(config).save_pretrained(Path(tmp) / "ckpt")
        sim, hq = SimRenders(image_size), HQRenders(RenderSpec(image_size=image_size))
        parts = MethodParts(clip, sim, hq, Path(tmp) / "ckpt")
        methods = {name: build_method(name, parts) for name in METHOD_NAMES}
        warm = {k: v[:1] for k, v in poses.items()}
        for method in methods.values():  # warm-up: GL contexts, shaders, first CLIP passes
            method.similarity(warm, texts[:1])
        runs: dict[str, list[float]] = {name: [] for name in [*methods, "texts", "robot", "encode"]}
        robot_texts = [robot_prompt(t) for t in texts] + ["a humanoid robot"]
        for _ in range(repeat):  # round-robin, so that a busy moment of the machine falls on every method alike
            for name, method in methods.items():
                clip.forget()
                sim.forget()
                hq.forget()
                start = time.perf_counter()
                matrix = method.similarity(poses, texts)
                runs[name].append(time.perf_counter() - start)
                assert matrix.shape == (n_poses, len(texts)) and np.isfinite(matrix).all()
            for key, batch in (("texts", texts), ("robot", robot_texts)):
                start = time.perf_counter()
                clip.encode_texts(batch)
                runs[key].append(time.perf_counter() - start)
            for _ in range(10):
                start = time.perf_counter()
                methods["pose2clip"].model.encode(poses)
                runs["encode"].append(time.perf_counter() - start)
        sim.close()
        hq.close()
    best = {k: float(np.min(v)) for k, v in runs.items()}  # the other processes on the machine only ever add time
    return {"poses": n_poses, "texts": len(texts), "clip": clip.provenance()["clip_model"], "repeat": repeat,
            "seconds": {name: best[name] for name in methods}, "runs": runs,
            "text_seconds": {"texts": best["texts"], "robot": best["robot"]},
            "pose2clip_encode_seconds": best["encode"], "image_size": image_size}


def report(result: dict) -> dict:
    """Per-entry and per-pose seconds and Pose2CLIP's speed-ups, printed as a table; returned as a dict."""
    from pose2clip.eval.methods.registry import VlmRmSettings, method_specs

    p, t = result["poses"], result["texts"]
    seconds, text = result["seconds"], result["text_seconds"]
    specs = method_specs()
    render_methods = [n for n, s in specs.items() if s.render is not None]  # from the registry

    def text_share(name: str) -> float:
        return text["robot"] if specs[name].robot_texts(VlmRmSettings()) else text["texts"]

    ours = seconds["pose2clip"]
    ours_pose_side = result["pose2clip_encode_seconds"]  # measured alone: Pose2CLIP.encode of the P poses
    rows = {}
    print(f"{p} poses x {t} texts = {p * t} entries; CLIP {result['clip']} (random weights), "
          f"{result['image_size']} px views; text encoding {text['texts']:.3f} s")
    print(f"{'method':14s} {'matrix s':>9s} {'s/entry':>9s} {'s/pose':>8s} {'pose side s':>12s} "
          f"{'P2C speed-up':>13s} {'pose side':>10s}")
    for name, s in seconds.items():
        pose_side = ours_pose_side if name == "pose2clip" else max(s - text_share(name), 1e-9)
        row = {"matrix_s": s, "s_per_entry": s / (p * t), "s_per_pose": s / p, "pose_side_s": pose_side}
        if name in render_methods:
            row["pose2clip_speedup"], row["pose2clip_speedup_pose_side"] = s / ours, pose_side / ours_pose_side
        rows[name] = row
        up = f"{row['pose2clip_speedup']:12.0f}x {row['pose2clip_speedup_pose_side']:9.0f}x" if name in render_methods else ""
        print(f"{name:14s} {s:9.3f} {row['s_per_entry']:9.2e} {row['s_per_pose']:8.4f} {pose_side:12.4f} {up}")
    return rows


def main() -> None:
    """Measure and print."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--poses", type=int, default=8, help="poses of the shipped evaluation set (spread over it)")
    parser.add_argument("--repeat", type=int, default=3, help="cold runs per method (the best is shown)")
    parser.add_argument("--clip-model", default="ViT-B-32",
                        help="open_clip model or model-config JSON (random weights); --smoke: a tiny config")
    parser.add_argument("--image-size", type=int, default=224, help="view size in pixels")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    parser.add_argument("--texts", type=int, default=None, help="the first N texts of the shipped set (default: all)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    parser.add_argument("--smoke", action="store_true",
                        help=f"tiny sizes ({SMOKE}): checks that the benchmark runs, figures meaningless")
    args = parser.parse_args()
    if args.smoke:  # the smoke sizes, unless given on the command line
        parser.set_defaults(**SMOKE)
        args = parser.parse_args()
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"machine: {machine()}; torch {torch.get_num_threads()} thread(s)")
    with tempfile.TemporaryDirectory() as tmp:
        tiny = args.smoke and args.clip_model == parser.get_default("clip_model")
        clip_model = tiny_clip_config(tmp) if tiny else args.clip_model
        result = timed_methods(args.poses, args.repeat, clip_model, args.image_size, args.texts)
    rows = report(result)
    if args.json:
        args.json.write_text(json.dumps({"machine": machine(), **result, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
