"""Every benchmark still runs: each ``benchmarks/bench_*.py`` with ``--smoke`` (tiny sizes, the same
measurement code) exits 0 after printing the machine and its figures.

Benchmarks are found by glob, so a new one is covered without editing this file; one that does
not accept ``--smoke`` fails here. Each smoke run takes up to about 30 s on a quiet 2-core machine,
hence ``heavy`` (CI runs these; ``make test-fast`` leaves them out).
"""

from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = sorted((ROOT / "benchmarks").glob("bench_*.py"))
TIMEOUT_S = 300  # a smoke run should take <= ~30 s on a quiet 2-core machine; room for a busy CI box
# Benchmarks of an optional package: skipped where it cannot be imported.
OPTIONAL = {"bench_physics_backends.py": "mujoco_warp"}
MACHINE_LINE = re.compile(r"\b\d+ (?:CPUs?|cores?)\b", re.IGNORECASE)  # e.g. "2 CPUs", "16 cores"
NUMBER = re.compile(r"\d+(?:[.,]\d+)*")


def test_benchmarks_are_found():
    """The glob sees the benchmarks (a broken path would silently leave the smoke test with nothing to run)."""
    names = {path.name for path in BENCHMARKS}
    assert {"bench_data.py", "bench_model.py", "bench_eval.py", "bench_render.py", "bench_envs.py"} <= names


def run_smoke(script: Path) -> tuple[subprocess.CompletedProcess, float, float]:
    """Run ``script --smoke``; returns the finished process, its wall seconds and its CPU seconds (children too)."""
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "osmesa")
    env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    try:
        done = subprocess.run([sys.executable, str(script), "--smoke"], cwd=ROOT, env=env, capture_output=True,
                              text=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired as err:
        tail = (err.stdout or b"")[-2000:]
        pytest.fail(f"benchmarks/{script.name} --smoke ran past {TIMEOUT_S} s (a smoke run should take <= ~30 s); "
                    f"stdout so far:\n{tail.decode() if isinstance(tail, bytes) else tail}")
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return done, wall, cpu


@pytest.mark.heavy
@pytest.mark.parametrize("script", BENCHMARKS, ids=lambda path: path.stem)
def test_benchmark_smoke(script: Path, record_property):
    """``python benchmarks/X.py --smoke`` exits 0 and prints a machine line and at least one figure."""
    package = OPTIONAL.get(script.name)
    if package and subprocess.run([sys.executable, "-c", f"import {package}"], capture_output=True).returncode:
        pytest.skip(f"benchmarks/{script.name} needs the optional package {package}, which does not import here")
    done, wall, cpu = run_smoke(script)
    record_property("smoke_wall_s", round(wall, 1))
    record_property("smoke_cpu_s", round(cpu, 1))
    print(f"benchmarks/{script.name} --smoke: {wall:.1f} s wall, {cpu:.1f} s CPU")
    if done.returncode != 0 and "unrecognized arguments: --smoke" in done.stderr:
        pytest.fail(f"benchmarks/{script.name} does not accept --smoke: every benchmark must (tiny sizes, the same "
                    f"measurement code, <= ~30 s on a quiet 2-core machine, exit 0 after printing its figures)")
    assert done.returncode == 0, (f"benchmarks/{script.name} --smoke exited {done.returncode}; stderr:\n"
                                  f"{done.stderr[-4000:]}")
    lines = done.stdout.splitlines()
    machine = [line for line in lines if MACHINE_LINE.search(line)]
    assert machine, (f"benchmarks/{script.name} --smoke printed no machine line (CPU and cores, e.g. '2 CPUs'); "
                     f"stdout:\n{done.stdout[-2000:]}")
    figures = [line for line in lines if line not in machine and NUMBER.search(line)]
    assert figures, f"benchmarks/{script.name} --smoke printed no figures after its machine line; stdout:\n{done.stdout}"
    assert not re.search(r"\bnan\b", done.stdout, re.IGNORECASE), (
        f"benchmarks/{script.name} --smoke printed NaN figures; stdout:\n{done.stdout[-2000:]}")
