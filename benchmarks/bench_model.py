"""Benchmark: Pose2CLIP inference, training throughput, the data loader, k-means, and encodings.

One run prints, each next to the naive way measured in the same run:

- ``inference``: poses/s of ``Pose2CLIP.encode`` (the paper's widths) at batch 1, 64 and 4096 on
  CPU, from pre-encoded inputs and from canonical poses (the torch encoding included; the
  encoding alone too), against one plain forward pass over all 4096 (no chunking), and
  against rendering five 224x224 views of the mannequin with the project's renderer
  (pyrender/OSMesa) and encoding them with open_clip ViT-B-32 (random weights: the same
  compute as trained ones);
- ``training``: samples/s of a training step (batch 512: forward, MSE, backward, Adam) and of
  the data loader alone (targets in memory; streamed from the HDF5 shards), against a naive
  loader that fetches item by item and collates;
- ``kmeans``: k-means++ of synthetic 73-D points into 500 clusters with the shipped
  ``cluster_encodings`` (MiniBatchKMeans at this size) in a fresh process, its time and peak
  memory (max RSS), against full-batch KMeans on a subset (extrapolated, stated as such);
- ``encodings``: the same training budget with Euler and 6-D encodings on synthetic shards
  whose targets are a smooth function of the joint positions, for upright motion and for
  tumbling motion (lying / upside down, where Euler angles wrap), two seeds; held-out cosine.

    .venv/bin/python benchmarks/bench_model.py [--kmeans-points 1700000] [--threads 1]
    .venv/bin/python benchmarks/bench_model.py --skip render training kmeans encodings  # inference only
    .venv/bin/python benchmarks/bench_model.py --smoke  # every part at tiny sizes, a tiny CLIP (seconds; for tests)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import torch
from smoke_clip import tiny_clip_config  # benchmarks/: the --smoke run's CLIP

from pose2clip.model.clustering import MINIBATCH_ABOVE


@dataclass(frozen=True)
class Sizes:
    """How much each part measures; ``--smoke`` shrinks them all (same code, tiny sizes)."""

    min_seconds: float = 1.0  # per inference rate
    render_repeats: int = 3
    train_sequences: int = 400
    train_frames: int = 50
    train_batches: int = 40
    train_clusters: int = 100
    step_seconds: float = 3.0  # per training-step rate
    kmeans_points: int = 1_700_000
    kmeans_subset: int = 100_000  # points for the full-batch comparison
    kmeans_k: int = 500
    encoding_sequences: int = 300
    encoding_epochs: int = 30
    encoding_epoch_length: int = 2048
    encoding_eval_poses: int = 400
    encoding_clusters: int = 50
    encoding_seeds: tuple[int, ...] = (1, 2)


# k-means above MINIBATCH_ABOVE points, so the smoke run takes the shipped MiniBatchKMeans path too.
SMOKE = Sizes(min_seconds=0.05, render_repeats=1, train_sequences=20, train_frames=10, train_batches=2,
              train_clusters=10, step_seconds=0.1, kmeans_points=MINIBATCH_ABOVE + 5000, kmeans_subset=2000,
              kmeans_k=20, encoding_sequences=20, encoding_epochs=1, encoding_epoch_length=128,
              encoding_eval_poses=40, encoding_clusters=5, encoding_seeds=(1,))


def machine() -> str:
    """A line naming the machine the figures come from."""
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU used"
    return (f"{platform.platform()}; {platform.processor() or platform.machine()}; {os.cpu_count()} CPUs; "
            f"torch {torch.__version__} with {torch.get_num_threads()} thread(s); {gpu}; "
            f"load average at start {os.getloadavg()[0]:.1f} (other processes share the CPUs)")


def rate(fn, items: int, min_seconds: float = 1.0, warmup: int = 2) -> float:
    """Items per second of ``fn()`` (which handles ``items`` items), repeated for ``min_seconds``."""
    for _ in range(warmup):
        fn()
    count, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < min_seconds or count < 3:
        fn()
        count += 1
    return count * items / elapsed


def bench_inference(min_seconds: float = 1.0) -> dict:
    """Poses/s of ``Pose2CLIP.encode`` at batch 1, 64 and 4096: from pre-encoded arrays, from
    canonical poses (the torch encoding path included), the encoding alone, and one plain pass;
    each rate measured for at least ``min_seconds``."""
    from pose2clip.model.encodings import encode_poses_torch
    from pose2clip.testing.generator import random_poses
    from pose2clip.model.config import Pose2CLIPConfig
    from pose2clip.model.network import Pose2CLIP

    model = Pose2CLIP(Pose2CLIPConfig()).eval()
    poses = random_poses(4096, seed=0).arrays()
    x = encode_poses_torch(poses, "smpl24_euler_height")
    out = {"parameters": model.num_parameters()}
    with torch.inference_mode():
        for batch in (1, 64, 4096):
            some = {k: v[:batch] for k, v in poses.items()}
            out[f"mlp_batch{batch}_poses_per_s"] = rate(lambda b=batch: model.encode(x[:b]), batch, min_seconds)
            out[f"from_poses_batch{batch}_poses_per_s"] = rate(lambda p=some: model.encode(p), batch, min_seconds)
            out[f"encoding_only_batch{batch}_poses_per_s"] = rate(
                lambda p=some: encode_poses_torch(p, "smpl24_euler_height"), batch, min_seconds)
        out["naive_single_pass_batch4096_poses_per_s"] = rate(lambda: model(x), 4096, min_seconds)
    return out


def bench_render_encode(repeats: int = 3, clip_model: str = "ViT-B-32") -> dict:
    """Seconds per pose of the naive way: render 5 views with the project's renderer, then CLIP them."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    from pose2clip.testing.generator import random_poses
    from pose2clip.render.clip_encoder import ClipImageEncoder
    from pose2clip.render.views import RenderSpec, ViewRenderer

    renderer = ViewRenderer(RenderSpec())
    encoder = ClipImageEncoder(clip_model, "random", device="cpu")
    poses = random_poses(repeats + 1, seed=1).arrays()
    one = lambda i: encoder.encode(renderer.render({k: v[i : i + 1] for k, v in poses.items()})[0])  # noqa: E731
    one(repeats)  # warm-up
    start = time.perf_counter()
    for i in range(repeats):
        one(i)
    render_start = time.perf_counter()
    for i in range(repeats):
        renderer.render({k: v[i : i + 1] for k, v in poses.items()})
    render_s = (time.perf_counter() - render_start) / repeats
    total_s = (render_start - start) / repeats
    renderer.close()
    return {"render_encode_s_per_pose": total_s, "render_only_s_per_pose": render_s,
            "renderer": "pose2clip.render ViewRenderer (mannequin, pyrender OSMesa, 5 x 224x224)",
            "encoder": f"open_clip {Path(clip_model).stem} pretrained=None (random weights), fp32, 5 images"}


class ItemByItem(torch.utils.data.Dataset):
    """The naive loader's dataset: one item per call, collated by the DataLoader."""

    def __init__(self, inner) -> None:
        self.inner = inner

    def __len__(self) -> int:
        return len(self.inner)

    def __getitem__(self, i: int):
        return self.inner[i]


def bench_training(work: Path, sequences: int, frames: int, batches: int = 40, clusters: int = 100,
                   step_seconds: float = 3.0) -> dict:
    """Samples/s of the data loader (in memory, streamed, item by item) and of one training step."""
    from pose2clip.model.datamodule import DataOptions, ShardDataModule
    from pose2clip.model.network import Pose2CLIP
    from pose2clip.model.config import Pose2CLIPConfig
    from pose2clip.model.shard_clusters import ensure_clusters
    from pose2clip.testing.synthetic import write_synthetic_shards

    shards = write_synthetic_shards(work / "shards", sequences=sequences, frames=frames, shard_rows=5000)
    cpath, _ = ensure_clusters(shards, "smpl24_euler_height", clusters)
    out = {}
    for name, budget in (("in_memory", 1 << 34), ("streamed", 0)):
        dm = ShardDataModule(shards, DataOptions("smpl24_euler_height", str(cpath), batch_size=512,
                                                 epoch_length=512 * batches, memory_budget_bytes=budget))
        dm.setup("fit")
        loader = dm.train_dataloader()
        start = time.perf_counter()
        n = sum(len(b["x"]) for b in loader)
        out[f"loader_{name}_samples_per_s"] = n / (time.perf_counter() - start)
        if name == "in_memory":
            naive = torch.utils.data.DataLoader(ItemByItem(dm.train_set), batch_size=512, sampler=loader.sampler)
            start = time.perf_counter()
            n = sum(len(b["x"]) for b in naive)
            out["loader_naive_item_by_item_samples_per_s"] = n / (time.perf_counter() - start)
            batch = next(iter(loader))
            model = Pose2CLIP(Pose2CLIPConfig(input_mean=dm.input_mean.tolist(), input_std=dm.input_std.tolist()))
            optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)

            def step():
                optimizer.zero_grad()
                loss = torch.nn.functional.mse_loss(model(batch["x"]), batch["y"])
                loss.backward()
                optimizer.step()

            out["train_step_samples_per_s"] = rate(step, 512, min_seconds=step_seconds)
    out["train_poses"] = sequences * frames
    out["loader_over_step"] = out["loader_in_memory_samples_per_s"] / out["train_step_samples_per_s"]
    out["streamed_loader_over_step"] = out["loader_streamed_samples_per_s"] / out["train_step_samples_per_s"]
    return out


KMEANS_CHILD = r"""
import json, sys, time
import numpy as np
from pose2clip.model.clustering import cluster_encodings
n, d, k, mode = int(sys.argv[1]), 73, int(sys.argv[2]), sys.argv[3]
rng = np.random.default_rng(0)
sizes = rng.pareto(1.2, 3000) + 1  # uneven blobs, like common and rare poses
centres = rng.normal(0, 1, (3000, d)).astype(np.float32)
which = rng.choice(3000, size=n, p=sizes / sizes.sum())
x = centres[which] + rng.normal(0, 0.3, (n, d)).astype(np.float32)
def hwm():  # peak RSS of this process in GiB (ru_maxrss would include the parent's, kept across exec)
    line = [l for l in open("/proc/self/status") if l.startswith("VmHWM")][0]
    return int(line.split()[1]) / 2**20
base = hwm()
start = time.perf_counter()
if mode == "shipped":
    r = cluster_encodings(x, np.ones(n, bool), k=k, seed=0)
    inertia, algorithm = r.inertia, r.algorithm
else:
    from sklearn.cluster import KMeans
    m = KMeans(n_clusters=k, init="k-means++", n_init=1, random_state=0).fit(x)
    inertia, algorithm = float(m.inertia_), f"KMeans ({m.n_iter_} iterations)"
seconds = time.perf_counter() - start
peak = hwm()
print(json.dumps({"points": n, "k": k, "seconds": seconds, "inertia": inertia, "algorithm": algorithm,
                  "peak_rss_gib": peak, "rss_with_data_before_gib": base}))
"""


def bench_kmeans(points: int, subset: int, k: int = 500) -> dict:
    """Seconds and peak memory of the shipped k-means on ``points`` points, and full-batch KMeans on ``subset``."""
    def child(n: int, mode: str) -> dict:
        done = subprocess.run([sys.executable, "-c", KMEANS_CHILD, str(n), str(k), mode],
                              capture_output=True, text=True, env=dict(os.environ))
        if done.returncode != 0:
            raise RuntimeError(f"k-means child ({mode}, {n} points) exited {done.returncode}:\n{done.stderr}")
        return json.loads(done.stdout.strip().splitlines()[-1])

    shipped = child(points, "shipped")
    naive = child(subset, "naive")
    shipped_subset = child(subset, "shipped")
    naive["extrapolated_seconds_at_full_size"] = naive["seconds"] * points / subset
    return {"shipped": shipped, "naive_full_batch_subset": naive, "shipped_subset": shipped_subset}


def bench_encodings(work: Path, sizes: Sizes = Sizes()) -> dict:
    """Best held-out cosine per encoding on upright motion and on tumbling motion, per seed."""
    from pose2clip.model.fit import fit
    from pose2clip.model.options import FitOptions
    from pose2clip.testing.synthetic import write_synthetic_shards

    out: dict = {}
    for data in ("upright", "tumbling"):
        for seed in sizes.encoding_seeds:
            shards = write_synthetic_shards(work / f"enc-{data}-{seed}", sequences=sizes.encoding_sequences,
                                            frames=10, shard_rows=1000, seed=seed, tumbling=data == "tumbling")
            for encoding in ("smpl24_euler_height", "smpl24_rot6d_height", "amp15_euler", "amp15_rot6d"):
                summary = fit(shards, work / f"fit-{data}-{seed}-{encoding}", FitOptions(
                    encoding=encoding, clusters=sizes.encoding_clusters, max_epochs=sizes.encoding_epochs,
                    epoch_length=sizes.encoding_epoch_length, batch_size=128, lr=1e-3,
                    eval_poses=sizes.encoding_eval_poses, progress_bar=False, seed=seed))
                best = summary["best"]
                out.setdefault(data, {}).setdefault(encoding, []).append(
                    {k: round(best[k], 4) for k in ("val/cosine_all", "val/top1", "val/top5")})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--kmeans-points", type=int, help=f"default {Sizes.kmeans_points:,}")
    parser.add_argument("--kmeans-subset", type=int,
                        help=f"points for the full-batch comparison (default {Sizes.kmeans_subset:,})")
    parser.add_argument("--train-sequences", type=int, help=f"default {Sizes.train_sequences}")
    parser.add_argument("--train-frames", type=int, help=f"default {Sizes.train_frames}")
    parser.add_argument("--skip", nargs="*", default=[], choices=("inference", "render", "training", "kmeans", "encodings"))
    parser.add_argument("--smoke", action="store_true",
                        help="every part at tiny sizes (seconds): checks that the benchmark runs, figures meaningless")
    args = parser.parse_args()
    given = {name: getattr(args, name) for name in ("kmeans_points", "kmeans_subset", "train_sequences", "train_frames")
             if getattr(args, name) is not None}
    sizes = replace(SMOKE if args.smoke else Sizes(), **given)
    torch.set_num_threads(args.threads)
    os.environ["OMP_NUM_THREADS"] = str(args.threads)  # the k-means child processes
    print(f"machine: {machine()}", flush=True)
    results: dict = {"machine": machine()}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if "inference" not in args.skip:
            results["inference"] = bench_inference(sizes.min_seconds)
            print("inference:", json.dumps(results["inference"], indent=1), flush=True)
        if "render" not in args.skip:
            clip_model = tiny_clip_config(work) if args.smoke else "ViT-B-32"
            results["render"] = bench_render_encode(sizes.render_repeats, clip_model)
            inf = results.get("inference", {})
            if inf:
                per_pose = results["render"]["render_encode_s_per_pose"]
                results["render"]["speedup_batch4096"] = per_pose * inf["mlp_batch4096_poses_per_s"]
                results["render"]["speedup_batch1"] = per_pose * inf["mlp_batch1_poses_per_s"]
                results["render"]["speedup_from_poses_batch4096"] = per_pose * inf["from_poses_batch4096_poses_per_s"]
            print("render+encode:", json.dumps(results["render"], indent=1), flush=True)
        if "training" not in args.skip:
            results["training"] = bench_training(work, sizes.train_sequences, sizes.train_frames, sizes.train_batches,
                                                 sizes.train_clusters, sizes.step_seconds)
            print("training:", json.dumps(results["training"], indent=1), flush=True)
        if "kmeans" not in args.skip:
            results["kmeans"] = bench_kmeans(sizes.kmeans_points, sizes.kmeans_subset, sizes.kmeans_k)
            print("kmeans:", json.dumps(results["kmeans"], indent=1), flush=True)
        if "encodings" not in args.skip:
            results["encodings"] = bench_encodings(work, sizes)
            print("encodings:", json.dumps(results["encodings"], indent=1), flush=True)
    print("RESULTS", json.dumps(results))


if __name__ == "__main__":
    main()
