"""Rank agreement of a method with the ground truth, beside the matrix score.

Per text, over the poses: Spearman's rho and Kendall's tau-b between the method's values and
the mean ratings, averaged over the texts (a text where either side is constant is left out);
and the pairwise preference accuracy: of all pose pairs the raters order (the mean ratings of
the two differ), over every text, the share the method orders the same way (a tie in the
method counts one half). Intervals: percentile intervals over pose resamples (the poses drawn
with replacement; a pose drawn twice makes a tied pair, which tau-b and rho treat as ties and
the preference accuracy leaves out).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import rankdata

from pose2clip.eval.score import Interval

DEFAULT_RESAMPLES = 999
_CHUNK = 32


@dataclass(frozen=True)
class RankAgreement:
    """A method's rank agreement with the ground truth (each an :class:`Interval`), and per text."""

    spearman: Interval
    kendall: Interval
    preference_accuracy: Interval
    spearman_per_text: np.ndarray
    kendall_per_text: np.ndarray


def _per_text(m: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For (n, P, T) stacks: per-text Spearman (n, T), Kendall tau-b (n, T), pairs agreed and ordered (n,)."""
    rm, rg = rankdata(m, axis=1), rankdata(g, axis=1)
    rm, rg = rm - rm.mean(axis=1, keepdims=True), rg - rg.mean(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = (rm * rg).sum(axis=1) / np.sqrt((rm**2).sum(axis=1) * (rg**2).sum(axis=1))
    upper = np.triu_indices(m.shape[1], 1)
    sm = np.sign(m[:, :, None, :] - m[:, None, :, :])[:, upper[0], upper[1], :]  # (n, pairs, T)
    sg = np.sign(g[:, :, None, :] - g[:, None, :, :])[:, upper[0], upper[1], :]
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = (sm * sg).sum(axis=1) / np.sqrt((sm**2).sum(axis=1) * (sg**2).sum(axis=1))
    ordered = sg != 0
    agreed = ((sm == sg) & ordered).sum(axis=(1, 2)) + 0.5 * ((sm == 0) & ordered).sum(axis=(1, 2))
    return rho, tau, agreed.astype(np.float64), ordered.sum(axis=(1, 2)).astype(np.float64)


def _mean_over_texts(values: np.ndarray) -> np.ndarray:
    """(n,) the mean over the texts (last axis) where ``values`` is defined; NaN where it is nowhere."""
    defined = np.isfinite(values)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(defined, values, 0.0).sum(axis=-1) / defined.sum(axis=-1)


def _interval(value: float, resampled: np.ndarray, confidence_level: float, n: int) -> Interval:
    finite = resampled[np.isfinite(resampled)]
    tail = (1.0 - confidence_level) / 2.0
    low, high = np.quantile(finite, [tail, 1.0 - tail]) if len(finite) else (np.nan, np.nan)
    return Interval(float(value), float(low), float(high), confidence_level, n, "percentile")


def rank_agreement(matrix: np.ndarray, ground_truth: np.ndarray, n_resamples: int = DEFAULT_RESAMPLES,
                   seed: int | None = 0, confidence_level: float = 0.95) -> RankAgreement:
    """Spearman, Kendall tau-b (mean over texts) and pairwise preference accuracy of a (P, T) matrix against
    the (P, T) ground truth, each with its percentile interval over ``n_resamples`` pose resamples."""
    m, g = np.asarray(matrix, np.float64), np.asarray(ground_truth, np.float64)
    rho, tau, agreed, ordered = _per_text(m[None], g[None])
    rng = np.random.default_rng(seed)
    n_poses = m.shape[0]
    res = np.empty((n_resamples, 3))
    for start in range(0, n_resamples, _CHUNK):
        n = min(_CHUNK, n_resamples - start)
        rows = rng.integers(0, n_poses, size=(n, n_poses))
        r_rho, r_tau, r_agreed, r_ordered = _per_text(m[rows], g[rows])
        with np.errstate(invalid="ignore", divide="ignore"):
            res[start:start + n] = np.stack([_mean_over_texts(r_rho), _mean_over_texts(r_tau), r_agreed / r_ordered],
                                            axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        values = (_mean_over_texts(rho)[0], _mean_over_texts(tau)[0], (agreed / ordered)[0])
    return RankAgreement(*(_interval(v, res[:, k], confidence_level, n_resamples) for k, v in enumerate(values)),
                         spearman_per_text=rho[0], kendall_per_text=tau[0])
