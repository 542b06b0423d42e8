"""humanoid15 at random joint angles within their ranges: states the body shows exactly (shared by tests)."""

from __future__ import annotations

import numpy as np

from pose2clip.humanoid.body_map import hinges


def random_hinge_qpos(qpos0: np.ndarray, n: int, seed: int) -> np.ndarray:
    """``n`` rows of ``qpos0`` with every hinge drawn uniformly within its range (seeded)."""
    rng = np.random.default_rng(seed)
    qpos = np.tile(qpos0, (n, 1))
    for hinge in hinges():
        qpos[:, hinge.qpos] = rng.uniform(hinge.low, hinge.high, n)
    return qpos


def show(env, qpos: np.ndarray) -> None:
    """Put each row of ``qpos`` into the env's row of the same index."""
    for row, values in enumerate(qpos):
        env.set_state(row, values)
