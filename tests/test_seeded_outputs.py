"""The seeded outputs of the whole path equal the recorded ones (``tools/seeded_outputs.py``).

A refactor that must not change behaviour is checked bit for bit with ``tools/seeded_outputs.py compare`` on the
machine that recorded the fixture; here each array's shape, dtype and statistics must agree within a tolerance, so
that another CPU's last-bit rounding does not fail the suite while any real change does.
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

spec = importlib.util.spec_from_file_location("seeded_outputs", ROOT / "tools" / "seeded_outputs.py")
seeded_outputs = importlib.util.module_from_spec(spec)
spec.loader.exec_module(seeded_outputs)

RECORDED = json.loads(seeded_outputs.FIXTURE.read_text())
#: Parts that take more than a few seconds (training, rendering, the eval's renders, Warp kernels).
HEAVY_PARTS = {"render", "ppo", "device_loop", "semantic", "evaluation"}
RTOL, ATOL = 1e-5, 1e-6


def close(a: float, b: float) -> bool:
    """Within the tolerance, or both nan (a log row before the first episode ends)."""
    return math.isclose(a, b, rel_tol=RTOL, abs_tol=ATOL) or (math.isnan(a) and math.isnan(b))


def mismatches(recorded: dict[str, dict], now: dict[str, dict]) -> list[str]:
    """The arrays whose shape, dtype or statistics differ beyond the tolerance."""
    lines = sorted(set(recorded) ^ set(now))
    for key in sorted(set(recorded) & set(now)):
        old, new = recorded[key], now[key]
        if (old["shape"], old["dtype"], old["nonfinite"]) != (new["shape"], new["dtype"], new["nonfinite"]):
            lines.append(f"{key}: {old['shape']} {old['dtype']} -> {new['shape']} {new['dtype']}")
        elif not (close(old["sum"], new["sum"]) and close(old["abs_sum"], new["abs_sum"])
                  and all(map(close, old["first"], new["first"]))):
            lines.append(f"{key}: sum {old['sum']} -> {new['sum']}, first {old['first']} -> {new['first']}")
    return lines


@pytest.mark.parametrize("part", [pytest.param(p, marks=pytest.mark.heavy) if p in HEAVY_PARTS else p
                                  for p in seeded_outputs.PARTS])
def test_seeded_outputs_equal_the_recording(part):
    now = seeded_outputs.run_parts([part])[part]
    assert not mismatches(RECORDED[part], now), "\n".join(mismatches(RECORDED[part], now))


def test_the_comparisons_see_a_change_of_one_value():
    recorded = {"a": seeded_outputs.summarize(np.arange(6, dtype=np.float32))}
    changed = np.arange(6, dtype=np.float32)
    changed[5] = np.nextafter(np.float32(5), np.float32(6))
    assert seeded_outputs.differences(recorded, {"a": seeded_outputs.summarize(changed)})  # bit for bit
    assert not mismatches(recorded, {"a": seeded_outputs.summarize(changed)})  # within the tolerance
    assert not mismatches({"n": seeded_outputs.summarize(np.array([np.nan, 1.0]))},
                          {"n": seeded_outputs.summarize(np.array([np.nan, 1.0]))})
    changed[5] = 5.01
    assert mismatches(recorded, {"a": seeded_outputs.summarize(changed)})
    assert mismatches(recorded, {"a": seeded_outputs.summarize(changed.astype(np.float64))})
    assert not seeded_outputs.differences(recorded, {"a": seeded_outputs.summarize(np.arange(6, dtype=np.float32))})
