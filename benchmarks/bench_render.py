"""Benchmark of the render stage: end-to-end throughput against the machine's compute bound.

Prints, for this machine (CPU model, cores, native bf16, GPU):
- the stage costs measured alone: render core-time per pose (five views, one core, one thread),
  encode core-time per pose at each precision (one torch thread); on CUDA the GPU's encode rate;
- the bound: on CPU ``cores / (t_render + t_encode)`` poses/s (every core busy with useful
  work); on CUDA ``min(cores / t_render, GPU encode rate)``;
- ``render_pose_store``'s steady poses/s with 1 and 2 render workers and ``--workers auto`` at
  each precision (CPU: fp32 and bf16; CUDA: fp16), and its % of the bound (goal >= 85%); the
  stage costs are re-measured just before each run (the machine may be shared);
- the projection for the paper mix (datasets/manifests/paper_mix.toml: 1,703,901 poses x 5
  views) at the measured rate and at the bound;
- the renderer reused vs the naive way (a new renderer and scene per image).

CLIP is ViT-B-32 with random weights (speed does not depend on them). Steady poses/s is
``n / (t(2n) - t(n))``, which cancels the fixed start-up (worker spawn, first context).

Run: ``.venv/bin/python benchmarks/bench_render.py [--poses 16] [--precisions none,bf16]``;
``--smoke``: a tiny CLIP model, 64 px images, a few poses, one run per setting (<= ~30 s).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
import tomllib
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("LP_NUM_THREADS", "1")  # the render cost is one core's: llvmpipe in this process too

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
VIEWS = 5
TINY = {  # the smoke run's CLIP: the same code path, a fraction of the cost
    "embed_dim": 32,
    "vision_cfg": {"image_size": 64, "layers": 1, "width": 64, "head_width": 32, "patch_size": 16},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}
NAMES = {"none": "fp32", "bf16": "bf16", "fp16": "fp16"}


def paper_mix_poses() -> int:
    """Poses of the paper mix: the sum of the manifest's expected frames."""
    manifest = tomllib.loads((ROOT / "datasets/manifests/paper_mix.toml").read_text())
    return sum(int(source["expected_frames"]) for source in manifest["sources"].values())


def cpu_seconds() -> float:
    """CPU seconds of this process and its finished children (render workers are reaped first)."""
    import multiprocessing
    import resource

    deadline = time.monotonic() + 30
    while multiprocessing.active_children() and time.monotonic() < deadline:  # joins the workers that exited
        time.sleep(0.02)
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def render_cost(spec, poses: dict, repeat: int) -> float:
    """CPU seconds per pose (body posing + five views) of one renderer in this process (one llvmpipe thread)."""
    from pose2clip.render.views import ViewRenderer

    renderer = ViewRenderer(spec)
    try:
        renderer.render({k: v[:1] for k, v in poses.items()})  # warm-up
        n = len(next(iter(poses.values())))
        start = time.process_time()
        for _ in range(repeat):
            renderer.render(poses)
        return (time.process_time() - start) / (repeat * n)
    finally:
        renderer.close()


def encode_cost(encoder, images: np.ndarray, repeat: int) -> float:
    """Seconds per pose of encoding these views (N, 5, H, W, 3): CPU seconds of one torch thread on CPU; on
    CUDA wall seconds of the GPU (its rate)."""
    import torch

    from pose2clip.render.encode import encode_views

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        if encoder.cuda:
            flat = images.reshape(-1, *images.shape[2:])
            list(encoder.encode_stream([flat]))  # warm-up
            start = time.perf_counter()
            list(encoder.encode_stream([flat] * repeat))
            torch.cuda.synchronize()
        else:
            encoder.encode(images[0, :1])  # warm-up
            start = time.process_time()
            for _ in range(repeat):
                encode_views(encoder, images)
            return (time.process_time() - start) / (repeat * len(images))
        return (time.perf_counter() - start) / (repeat * len(images))
    finally:
        torch.set_num_threads(before)


def pipeline_rate(store: Path, folder: Path, options, n: int, steady: bool) -> tuple[float, float, dict]:
    """(poses/s, CPU seconds per pose, summary) of ``render_pose_store``: steady, from runs of n and 2n poses
    (``n / (t(2n) - t(n))``), or from one n-pose run."""
    from pose2clip.render.pipeline import render_pose_store

    wall, cpu, summary = {}, {}, {}
    for size in (n, 2 * n) if steady else (n,):
        cpu_start, start = cpu_seconds(), time.perf_counter()
        summary = render_pose_store(store, folder / f"run-{time.monotonic_ns()}", replace(options, limit=size))
        wall[size], cpu[size] = time.perf_counter() - start, cpu_seconds() - cpu_start
    if steady:
        return n / (wall[2 * n] - wall[n]), (cpu[2 * n] - cpu[n]) / n, summary
    return n / wall[n], cpu[n] / n, summary


def precision_cosines(model: str, spec, poses: dict, precisions: tuple[str, ...], cores: int) -> dict[str, np.ndarray]:
    """Cosines of each view's features at each precision to the fp32 ones.

    Returns {precision: {name: cosines}}: ``view`` per view (N*5,), ``mean`` of the five-view means (N,), and
    ``centred`` per view after subtracting the fp32 features' mean over all renders: renders of one figure
    share a large common component (the cosine between two *different* poses' fp32 features, ``poses``, is
    printed to show it), which the plain cosine hides the error behind.
    """
    from concurrent.futures import ThreadPoolExecutor

    import torch

    from pose2clip.render.clip_encoder import ClipImageEncoder
    from pose2clip.render.views import ViewRenderer

    renderer = ViewRenderer(spec)
    images = renderer.render(poses)
    renderer.close()
    parts = np.array_split(images.reshape(-1, *images.shape[2:]), max(1, cores * 2))
    features = {}
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    with ThreadPoolExecutor(cores, initializer=torch.set_num_threads, initargs=(1,)) as pool:
        for precision in ("none", *precisions):
            encoder = ClipImageEncoder(model, pretrained="random", autocast=precision)
            features[precision] = np.concatenate(list(pool.map(encoder.encode, parts))).reshape(*images.shape[:2], -1)
    torch.set_num_threads(before)

    def cos(a, b):
        return (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)

    ref = features["none"]
    centre = ref.reshape(-1, ref.shape[-1]).mean(0)
    out = {p: {"view": cos(features[p], ref).ravel(), "mean": cos(features[p].mean(1), ref.mean(1)),
               "centred": cos(features[p] - centre, ref - centre).ravel()} for p in precisions}
    out["none"] = {"poses": cos(ref[:-1], ref[1:]).ravel()}  # consecutive poses, same view
    return out


def bench_naive(spec, poses: dict, n_naive: int) -> tuple[float, float]:
    """(ms/pose reused renderer, ms/pose naive: a new renderer and scene per image), pyrender."""
    from pose2clip.render.bodies import MannequinBody
    from pose2clip.render.pyrender_backend import PyrenderRenderer, render_views_naive

    body = MannequinBody()
    verts = body.vertices(poses)
    renderer = PyrenderRenderer(body.faces, body.num_vertices, spec.image_size)
    renderer.render_views(verts[0])
    start = time.perf_counter()
    for v in verts:
        renderer.render_views(v)
    reused = (time.perf_counter() - start) / len(verts)
    renderer.close()
    start = time.perf_counter()
    for v in verts[:n_naive]:
        render_views_naive(body.faces, v, spec.image_size)
    return 1e3 * reused, 1e3 * (time.perf_counter() - start) / n_naive


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--poses", type=int, default=16, help="poses per pipeline measurement (steady: n and 2n)")
    parser.add_argument("--precisions", default=None,
                        help="comma-separated autocast dtypes (default: none,bf16 on CPU, fp16 on CUDA)")
    parser.add_argument("--emulated-bf16-poses", type=int, default=2,
                        help="poses per pipeline measurement in bf16 on a CPU without native bf16 (about 10 s/pose)")
    parser.add_argument("--naive-poses", type=int, default=2)
    parser.add_argument("--cosine-poses", type=int, default=40,
                        help="poses (x5 views) whose bf16/fp16 features are compared with fp32 (0: skip)")
    parser.add_argument("--gl", default="osmesa", choices=("osmesa", "egl"), help="GL platform of the renderers")
    parser.add_argument("--smoke", action="store_true", help="tiny CLIP and images, few poses, one run per setting")
    args = parser.parse_args()

    import torch  # noqa: F401  (before GL: pose2clip.render loads triton first, see pose2clip/gl.py)

    from pose2clip.clip.options import ClipOptions
    from pose2clip.formats.store import write_pose_store
    from pose2clip.render.encode import shared_encoder
    from pose2clip.render.machine import choose_layout, this_machine
    from pose2clip.render.options import RenderOptions, resolve_options
    from pose2clip.render.views import RenderSpec, ViewRenderer
    from pose2clip.testing.generator import random_poses

    machine = this_machine()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine: {machine.describe()}; torch {torch.__version__} "
          f"(cpu capability {torch.backends.cpu.get_cpu_capability()}); load average {load:.1f} at start")
    cuda = machine.gpu is not None
    precisions = (args.precisions or ("fp16" if cuda else "none,bf16")).split(",")
    n = 2 if args.smoke else args.poses
    tmp = tempfile.TemporaryDirectory()
    folder = Path(tmp.name)
    if args.smoke:
        config = folder / "tiny-bench.json"
        config.write_text(json.dumps(TINY))
        model, spec = str(config), RenderSpec(image_size=64, gl_platform=args.gl)
    else:
        model, spec = "ViT-B-32", RenderSpec(image_size=224, gl_platform=args.gl)
    seq = random_poses(max(4, 2 * n, 4 * machine.cores * 64 if cuda else 0), seed=1)
    store = write_pose_store(folder / "poses.h5", [seq], ["train"])
    sample = {k: getattr(seq, k)[:4] for k in ("root_orient", "body_pose", "hand_pose", "transl", "betas")}
    views = ViewRenderer(spec)
    images = views.render(sample)
    views.close()
    render_repeat = 1 if args.smoke else 3
    print(f"{'paper mix':44s} {paper_mix_poses():,} poses x {VIEWS} views")
    print("columns: stage core-times alone (CPU ms/pose; CUDA encode: GPU wall ms/pose); bound; layout = render "
          "workers + encoder threads; the pipeline's steady poses/s, its % of the bound (wall: needs a quiet machine), "
          "its CPU ms/pose, the stages' share of that (core-time efficiency), the cores it kept busy; the paper mix "
          "at the pipeline's rate and at the bound")
    print(f"{'setting':22s} {'render':>7s} {'encode':>8s} {'bound':>7s} {'layout':>6s} {'poses/s':>7s} {'%bound':>6s} "
          f"{'cpu ms':>7s} {'eff':>5s} {'busy':>5s}  paper mix")
    for precision in precisions:
        clip = ClipOptions(model, pretrained="random", autocast=precision)
        encoder = shared_encoder(clip)
        slow = not cuda and precision == "bf16" and not machine.native_bf16
        size = min(n, args.emulated_bf16_poses) if slow and not args.smoke else n
        # CUDA: only the default split, over enough poses to give every worker chunks (1 or 2 workers would take
        # minutes of GPU-machine time); the smoke run leaves auto to the tests
        for workers in ("auto",) if cuda else (1, 2) if args.smoke else (1, 2, "auto"):
            t_render = render_cost(spec, sample, render_repeat)
            batch = np.tile(images, (16, 1, 1, 1, 1)) if cuda else images[: (1 if slow else 4)]  # CUDA: a 64-pose chunk
            t_encode = encode_cost(encoder, batch, 1 if slow or args.smoke else 10 if cuda else 3)
            if cuda:
                bound = min(machine.cores / t_render, 1 / t_encode)
            else:
                bound = machine.cores / (t_render + t_encode)
            options = resolve_options(RenderOptions(render=spec, clip=clip, workers=workers, progress=False),
                                      machine, encoder.autocast, encoder.device)
            if cuda:
                size = max(n, 2 * options.workers * options.chunk_size)
            options = replace(options, shard_size=max(1, size // 2))
            rate, cpu, summary = pipeline_rate(store, folder, options, size, steady=not args.smoke)
            hours = paper_mix_poses() / 3600
            label = f"{NAMES[encoder.autocast]}, workers {workers}"
            layout = f"{summary['workers']}+{summary['encoder_threads']}"
            useful = t_render if cuda else t_render + t_encode
            print(f"{label:22s} {1e3 * t_render:7.1f} {1e3 * t_encode:8.1f} {bound:7.2f} {layout:>6s} {rate:7.2f} "
                  f"{100 * rate / bound:5.0f}% {1e3 * cpu:7.1f} {100 * useful / cpu:4.0f}% {cpu * rate:5.2f}  "
                  f"{hours / rate:.1f} h / {hours / bound:.1f} h", flush=True)
        measured = choose_layout(machine.cores, t_render, 0.0 if cuda else t_encode, cuda)
        auto = resolve_options(RenderOptions(render=spec, clip=clip), machine, encoder.autocast, encoder.device)
        print(f"  --workers auto from the costs just measured: {measured.render_workers} render workers + "
              f"{measured.encoder_threads} encoder threads (from the reference costs: {auto.workers}+"
              f"{1 if cuda else auto.encoder_threads})")
    cosine_poses = 2 if args.smoke else args.cosine_poses
    if cosine_poses:
        pose_set = random_poses(cosine_poses, seed=7)
        pose_set = {k: getattr(pose_set, k) for k in sample}
        found = precision_cosines(model, spec, pose_set, ("bf16", "fp16"), machine.cores)
        model = Path(model).stem
        where = "on the GPU" if cuda else "on this CPU"
        poses = found.pop("none")["poses"]
        print(f"fp32 features of two different poses (same view), {model} random weights: cosine mean "
              f"{poses.mean():.6f}, min {poses.min():.6f}")
        for precision, c in found.items():
            print(f"{NAMES[precision]} vs fp32 features {where}, {model} random weights, {len(c['view'])} renders: "
                  f"cosine per view mean {c['view'].mean():.6f}, min {c['view'].min():.6f}; five-view means: mean "
                  f"{c['mean'].mean():.6f}, min {c['mean'].min():.6f}; centred per view: mean {c['centred'].mean():.4f}, "
                  f"1st percentile {np.percentile(c['centred'], 1):.4f}, min {c['centred'].min():.4f}", flush=True)
    reused, naive = bench_naive(spec, sample, 1 if args.smoke else args.naive_poses)
    print(f"{'pyrender reused / naive, ms per pose':44s} {reused:.1f} / {naive:.1f} ({naive / reused:.1f}x)")
    tmp.cleanup()


if __name__ == "__main__":
    main()
