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
NUMBER = re.compile(r"\d")  # a figure: any digit outside the machine line


def test_benchmarks_are_found():
    """The glob sees the benchmarks (a broken path would silently leave the smoke test with nothing to run)."""
    names = {path.name for path in BENCHMARKS}
    assert {"bench_data.py", "bench_model.py", "bench_eval.py", "bench_render.py", "bench_envs.py"} <= names


def run_smoke(script: Path) -> tuple[subprocess.CompletedProcess | None, float, float]:
    """Run ``script --smoke``; returns the finished process (None past ``TIMEOUT_S``), its wall seconds and its
    CPU seconds (its children's too)."""
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "osmesa")
    env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    try:
        done = subprocess.run([sys.executable, str(script), "--smoke"], cwd=ROOT, env=env, capture_output=True,
                              text=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        done = None
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return done, wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def smoke_problem(script: Path, done: subprocess.CompletedProcess | None) -> str | None:
    """What is wrong with a smoke run of ``script`` (None: it exited 0 after a machine line and figures)."""
    name = f"{script.parent.name}/{script.name}"
    if done is None:
        return f"{name} --smoke ran past {TIMEOUT_S} s (a smoke run should take <= ~30 s on a quiet 2-core machine)"
    if done.returncode != 0 and "unrecognized arguments: --smoke" in done.stderr:
        return (f"{name} does not accept --smoke: every benchmark must (tiny sizes, the same measurement code, "
                f"<= ~30 s on a quiet 2-core machine, exit 0 after printing its figures)")
    if done.returncode != 0:
        return f"{name} --smoke exited {done.returncode}; stderr:\n{done.stderr[-4000:]}"
    lines = done.stdout.splitlines()
    machine = [line for line in lines if MACHINE_LINE.search(line)]
    if not machine:
        return f"{name} --smoke printed no machine line (CPU and cores, e.g. '2 CPUs'); stdout:\n{done.stdout[-2000:]}"
    if re.search(r"\bnan\b", done.stdout, re.IGNORECASE):
        return f"{name} --smoke printed NaN figures; stdout:\n{done.stdout[-2000:]}"
    if not any(NUMBER.search(line) for line in lines if line not in machine):
        return f"{name} --smoke printed no figures besides its machine line; stdout:\n{done.stdout[-2000:]}"
    return None


@pytest.mark.parametrize("body, problem", [
    ("import argparse\nargparse.ArgumentParser().parse_args()\nprint('2 CPUs')\nprint('1.5 s')",
     "does not accept --smoke"),
    ("import sys\nprint('2 CPUs')\nsys.exit(3)", "--smoke exited 3"),
    ("print('machine: x86_64')\nprint('1.5 s')", "no machine line"),
    ("print('machine: x86_64, 2 CPUs')\nprint('done')", "no figures"),
    ("print('machine: x86_64, 2 CPUs')\nprint('rate: nan poses/s')", "NaN"),
    ("print('machine: x86_64, 2 CPUs')\nprint('rate: 1,234.5 poses/s')", None),
], ids=["no-smoke-flag", "exit-3", "no-machine-line", "no-figures", "nan", "good"])
def test_smoke_check_names_the_problem(tmp_path: Path, body: str, problem: str | None):
    """The check refuses a script without --smoke, a failing one, and output without a machine line or figures."""
    script = tmp_path / "bench_example.py"
    script.write_text(body + "\n")
    found = smoke_problem(script, run_smoke(script)[0])
    if problem is None:
        assert found is None
    else:
        assert found is not None and problem in found, found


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
    problem = smoke_problem(script, done)
    assert problem is None, problem
