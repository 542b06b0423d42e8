"""Benchmark: building a pose store from AMASS-format files made by the generator.

Writes ``--files`` AMASS files (SMPL-H and SMPL-X alternately) of ``--frames-per-file``
frames at 120 fps (240,000 frames by default; a quarter of them in held poses, as in real
mocap) and builds a pose store from them with the paper's AMASS rate (1 of 5):

- ``build``: ``build_pose_store`` as shipped (parallel workers, the rate applied before
  canonicalising, vectorised de-duplication), without and with de-duplication;
- ``no-cache``: the same without the resume cache (``resume=False``), to show its cost;
- ``naive``: the straightforward way in one process: load and canonicalise every frame, then
  keep 1 of 5, then de-duplicate frame by frame against the last kept frame.

Each configuration runs ``--repeat`` times, each time in a fresh process, so its peak
memory (max RSS of the main process and of its worker processes) is its own; the fastest run
is shown (other jobs share the CPUs). Prints frames per second (source frames read and
frames written) and an estimate for the paper's 1.7 M-frame mix.

    .venv/bin/python benchmarks/bench_data.py [--files 20] [--frames-per-file 12000]
    .venv/bin/python benchmarks/bench_data.py --smoke  # 4 files of 600 frames, one run each (seconds; for tests)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

RATE = 5
SMOKE = {"files": 4, "frames_per_file": 600, "repeat": 1}  # --smoke: every configuration, tiny files
DEDUP_DEG = 1.0
PAPER_FRAMES = 1_703_901  # Table A3, after downsampling
MANIFEST = """schema = "pose2clip.manifest/1"
name = "bench"
root = "data"
[split]
val_fraction = 0.05
seed = 0
[sources.amass]
kind = "amass"
files = ["AMASS/**/*.npz"]
rate = {rate}
dedup_deg = {dedup}
"""


def add_holds(motion, seed: int, share: float = 0.25):
    """Freeze stretches of 1 to 3 s (about ``share`` of the frames), as held poses in real mocap."""
    rng = np.random.default_rng(seed)
    held = 0
    while held < share * len(motion):
        length = int(rng.uniform(1, 3) * motion.fps)
        start = int(rng.integers(0, max(1, len(motion) - length)))
        for name in ("root_orient", "body_pose", "hand_pose", "transl"):
            getattr(motion, name)[start : start + length] = getattr(motion, name)[start]
        held += length
    return motion


def make_files(directory: Path, files: int, frames: int) -> int:
    """Write the AMASS files (4 distinct motions, each on several world paths); return total frames."""
    from pose2clip.testing.generator import random_motion, write_amass_npz

    motions = [add_holds(random_motion(frames, seed=s, fps=120.0), seed=s) for s in range(min(4, files))]
    for i in range(files):
        variant = "smplh" if i % 2 == 0 else "smplx"
        write_amass_npz(directory / f"data/AMASS/S{i % 4}/{i:03d}_poses.npz", motions[i % len(motions)], variant, seed=i)
    for dedup in (0.0, DEDUP_DEG):
        (directory / f"dedup{dedup:g}.toml").write_text(MANIFEST.format(rate=RATE, dedup=dedup))
    return files * frames


def naive_dedup(seq, threshold_deg: float):
    """De-duplication by its definition, one frame at a time."""
    rotvecs = np.concatenate([seq.root_orient[:, None], seq.body_pose, seq.hand_pose], 1).astype(np.float64)
    kept = [0]
    for i in range(1, len(seq)):
        angle = (Rotation.from_rotvec(rotvecs[i]).inv() * Rotation.from_rotvec(rotvecs[kept[-1]])).magnitude()
        if np.degrees(angle).max() > threshold_deg:
            kept.append(i)
    return seq.take(np.asarray(kept))


def naive_build(directory: Path, dedup: float, out: Path) -> int:
    """Load every frame, canonicalise, then downsample and de-duplicate, in one process."""
    from pose2clip.sources.amass import load_amass
    from pose2clip.dataset.split import assign_splits
    from pose2clip.formats.store import write_pose_store

    sequences = []
    for path in sorted((directory / "data").glob("AMASS/**/*.npz")):
        for seq in load_amass(path):
            seq = seq.take(slice(None, None, RATE))
            sequences.append(naive_dedup(seq, dedup) if dedup > 0 else seq)
    write_pose_store(out, sequences, assign_splits(sequences, 0.05, 0), {})
    return sum(len(s) for s in sequences)


def run_one(directory: Path, mode: str, dedup: float) -> dict:
    """Run one configuration in this process and return its figures."""
    from pose2clip.dataset.build import build_pose_store, scan_manifest

    out = directory / f"{mode}-{dedup:g}.h5"
    manifest = directory / f"dedup{dedup:g}.toml"
    start = time.perf_counter()
    if mode == "scan":
        report = scan_manifest(manifest)
        written = report["sources"]["amass"]["frames_at_rate"]
    elif mode in ("build", "no-cache"):
        report = build_pose_store(manifest, None, out, resume=mode == "build")
        written = report["frames"]
    else:
        written = naive_build(directory, dedup, out)
    seconds = time.perf_counter() - start
    # VmHWM starts afresh at exec (ru_maxrss would carry the parent's peak over); the workers'
    # figure (ru_maxrss of the waited-for children) includes the pages they share with this process.
    hwm_kib = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM:"))
    child_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {"mode": mode, "dedup": dedup, "seconds": seconds, "written": written,
            "peak_main_mib": hwm_kib / 1024, "peak_worker_mib": child_kib / 1024}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=20)
    parser.add_argument("--frames-per-file", type=int, default=12000)
    parser.add_argument("--skip-naive", action="store_true")
    parser.add_argument("--repeat", type=int, default=2, help="runs per configuration; the fastest is shown")
    parser.add_argument("--smoke", action="store_true",
                        help=f"tiny sizes ({SMOKE}): checks that the benchmark runs, figures meaningless")
    parser.add_argument("--one", nargs=3, metavar=("DIR", "MODE", "DEDUP"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.smoke:  # the smoke sizes, unless given on the command line
        parser.set_defaults(**SMOKE)
        args = parser.parse_args()
    if args.one:
        print(json.dumps(run_one(Path(args.one[0]), args.one[1], float(args.one[2]))))
        return

    print(f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, Python {platform.python_version()}, numpy {np.__version__}")
    with tempfile.TemporaryDirectory(prefix="bench_data_") as tmp:
        directory = Path(tmp)
        start = time.perf_counter()
        total = make_files(directory, args.files, args.frames_per_file)
        print(f"wrote {args.files} AMASS files, {total:,} frames at 120 fps, in {time.perf_counter() - start:.1f} s; "
              f"rate 1/{RATE}, de-dup threshold {DEDUP_DEG} degrees when on; fastest of {args.repeat} runs each")
        configs = [("scan", 0.0), ("build", 0.0), ("build", DEDUP_DEG), ("no-cache", DEDUP_DEG)]
        if not args.skip_naive:
            configs += [("naive", 0.0), ("naive", DEDUP_DEG)]
        print(f"{'way':<9}{'de-dup':>8}{'seconds':>10}{'source fr/s':>14}{'written':>10}{'written fr/s':>14}"
              f"{'peak main MiB':>15}{'peak worker MiB':>17}")
        results = {}
        for mode, dedup in configs:
            runs = [
                json.loads(subprocess.run([sys.executable, __file__, "--one", tmp, mode, str(dedup)], check=True,
                                          capture_output=True, text=True).stdout.strip().splitlines()[-1])
                for _ in range(args.repeat)
            ]
            r = results[mode, dedup] = min(runs, key=lambda run: run["seconds"])
            print(f"{mode:<9}{'on' if dedup else 'off':>8}{r['seconds']:>10.1f}{total / r['seconds']:>14,.0f}"
                  f"{r['written']:>10,}{r['written'] / r['seconds']:>14,.0f}{r['peak_main_mib']:>15.0f}"
                  f"{r['peak_worker_mib']:>17.0f}")
        best = results["build", DEDUP_DEG]
        at_rate = args.files * -(-args.frames_per_file // RATE)  # frames canonicalised
        print(f"frames kept by the rate: {at_rate:,}; estimate for the paper's mix ({PAPER_FRAMES:,} frames "
              f"after its rates): {PAPER_FRAMES / (at_rate / best['seconds']) / 60:.1f} min")
        if ("naive", DEDUP_DEG) in results:
            naive = results["naive", DEDUP_DEG]
            print(f"speed-up over the naive way (de-dup on): {naive['seconds'] / best['seconds']:.1f}x")


if __name__ == "__main__":
    main()
