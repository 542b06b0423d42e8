"""Training metrics: reward distance and the PNG training curve.

Reward distance, the area above the normalised expert-reward curve over training:

1. the curve is the mean per-episode expert return of the episodes that ended in each PPO
   update, against the fraction of training done, tau = global_step / total_steps in [0, 1];
2. each return R is normalised by the task's fixed references for the episode length in use,
   ``(low, high) = ExpertTask.return_bounds(max_episode_steps)`` (the per-step references
   ``reward_low`` and ``reward_high`` times the episode length): e = clip((R - low) / (high - low), 0, 1);
3. reward distance = integral over tau in [0, 1] of (1 - e(tau)), trapezoid rule, holding the
   first value back to tau = 0 and the last value on to tau = 1.

0 means expert-level from the very start; 1 means never above ``low``. Lower is better
and it rewards learning *fast*, not only well. It is NaN when no episode ended.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def normalise_returns(returns: Sequence[float], low: float, high: float) -> np.ndarray:
    """Expert returns mapped to [0, 1] by the references ``low`` and ``high``."""
    if not high > low:
        raise ValueError(f"the high return reference ({high}) must be greater than the low one ({low})")
    return np.clip((np.asarray(returns, dtype=np.float64) - low) / (high - low), 0.0, 1.0)


def reward_distance(steps: Sequence[float], returns: Sequence[float], total_steps: float, low: float, high: float) -> float:
    """Area above the normalised expert-return curve over training progress (module docstring)."""
    if len(steps) != len(returns):
        raise ValueError(f"steps ({len(steps)}) and returns ({len(returns)}) differ in length")
    if len(steps) == 0:
        return math.nan
    tau = np.clip(np.asarray(steps, dtype=np.float64) / float(total_steps), 0.0, 1.0)
    order = np.argsort(tau, kind="stable")
    tau, gap = tau[order], 1.0 - normalise_returns(returns, low, high)[order]
    tau = np.concatenate([[0.0], tau, [1.0]])
    gap = np.concatenate([[gap[0]], gap, [gap[-1]]])
    return float(np.sum((tau[1:] - tau[:-1]) * (gap[1:] + gap[:-1]) / 2.0))


def plot_training_curve(path: Path, steps: Sequence[float], returns: Sequence[float], low: float, high: float,
                        title: str) -> None:
    """Save a PNG of the expert return over training with the normalisation references."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    ax.plot(steps, returns, color="tab:blue", label="expert return per episode")
    ax.axhline(low, color="grey", linestyle=":", label="normalisation low / high")
    ax.axhline(high, color="grey", linestyle=":")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("expert return")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
