"""Chance and ceiling of the matrix score: what a method scores with its own values shuffled,
what a person scores against the other people, and the score put between the two.

- **Chance** (a permutation null per method): the method's own column-normalised values with
  the poses permuted within each text (one permutation per text, ``n_permutations`` times),
  scored against the ground truth. Its mean is the method's chance level, its central
  ``confidence_level`` range the band a method without any knowledge of the poses falls in;
  it depends on the ground truth and on the method's value distribution, so each method has
  its own. The p-value of the observed score against it is ``(1 + #(null >= score)) / (1 + n)``.
- **Ceiling** (the human ceiling): each rater's own ratings scored against the mean of the
  other raters (leave-one-rater-out), averaged over the raters; and the split-half ceiling, the
  mean of one half of the raters against the mean of the other half, averaged over the splits
  (every split while there are at most ``MAX_SPLITS``, else that many drawn ones). With few
  raters (fewer than ``LEAVE_ONE_OUT_FROM``) the normalisation uses the split-half ceiling,
  with more the leave-one-rater-out one (with 2 or 3 raters the two coincide). On incomplete
  ratings each pair of matrices is compared on the items both hold, each text normalised over
  the poses both rated (a text with fewer than 2 such poses, or constant in either, left out).
- **Normalised score** ``(score - chance) / (ceiling - chance)``: 0 at chance, 1 at the human
  ceiling. Its interval is the percentile interval over pose resamples, the score and the
  ceiling recomputed on the same drawn poses (the chance level held at its mean).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import combinations
from math import comb

import numpy as np

from pose2clip.eval.ratings import Ratings
from pose2clip.eval.score import Interval, _normalized_pair, _pose_terms

DEFAULT_PERMUTATIONS = 9999
MAX_SPLITS = 200
LEAVE_ONE_OUT_FROM = 4
"""From this many raters on the normalisation uses the leave-one-rater-out ceiling, below it the split-half one."""
_CHUNK = 512  # permutations scored at once


@dataclass(frozen=True)
class Chance:
    """A method's permutation null: its mean (the chance level), its central range and the observed score's p-value."""

    mean: float
    low: float
    high: float
    p_value: float
    n_permutations: int
    confidence_level: float


@dataclass(frozen=True)
class Ceiling:
    """The human ceiling of the matrix score.

    Attributes:
        value: the ceiling the normalisation uses (``method``'s), with ``low``, ``high`` its
            percentile interval over pose resamples.
        method: ``leave-one-rater-out`` or ``split-half``.
        leave_one_out: the mean over raters of each rater against the mean of the others.
        per_rater: rater -> that rater's leave-one-out score (raters with no comparable item left out).
        split_half: the mean over splits of half the raters against the other half.
        n_splits: how many splits ``split_half`` averages.
    """

    value: float
    low: float
    high: float
    method: str
    leave_one_out: float
    per_rater: dict[str, float] = field(default_factory=dict)
    split_half: float = float("nan")
    n_splits: int = 0
    confidence_level: float = 0.95
    n_resamples: int = 0


def permutation_null(matrix: np.ndarray, ground_truth: np.ndarray, name: str = "method",
                     text_ids: Sequence[str] | None = None, n_permutations: int = DEFAULT_PERMUTATIONS,
                     seed: int | None = 0) -> np.ndarray:
    """(n_permutations,) scores of ``matrix`` with its poses permuted independently within each text.

    A column's min and max do not change under a permutation, so each null matrix is the
    permuted normalised matrix: the score is the usual ratio with the permuted cross term.
    """
    m, g = _normalized_pair(matrix, ground_truth, name, text_ids)
    if n_permutations < 1:
        raise ValueError(f"chance: field 'n_permutations': expected a positive integer, found {n_permutations}")
    rng = np.random.default_rng(seed)
    n_poses, n_texts = m.shape
    fixed = float((m**2).sum() + (g**2).sum())  # sum M^2 + G^2: the same for every permutation
    out = np.empty(n_permutations)
    for start in range(0, n_permutations, _CHUNK):
        n = min(_CHUNK, n_permutations - start)
        order = np.argsort(rng.random((n, n_poses, n_texts)), axis=1)
        cross = (np.take_along_axis(np.broadcast_to(m, (n, n_poses, n_texts)), order, axis=1) * g).sum(axis=(1, 2))
        out[start:start + n] = 1.0 - np.sqrt(np.maximum(fixed - 2.0 * cross, 0.0)) / np.sqrt(fixed)
    return out


def chance_level(matrix: np.ndarray, ground_truth: np.ndarray, score: float, name: str = "method",
                 text_ids: Sequence[str] | None = None, n_permutations: int = DEFAULT_PERMUTATIONS,
                 seed: int | None = 0, confidence_level: float = 0.95) -> Chance:
    """The permutation null's mean and central ``confidence_level`` range, and ``score``'s p-value against it."""
    null = permutation_null(matrix, ground_truth, name, text_ids, n_permutations, seed)
    tail = (1.0 - confidence_level) / 2.0
    low, high = np.quantile(null, [tail, 1.0 - tail])
    p_value = (1.0 + np.sum(null >= score)) / (1.0 + len(null))
    return Chance(float(null.mean()), float(low), float(high), float(p_value), n_permutations, confidence_level)


def masked_pose_terms(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Per-pose sums of (X - Y)^2 and X^2 + Y^2 of two (P, T) matrices with NaN for missing items.

    Each text is normalised over the poses both hold; a text with fewer than 2 of them, or
    constant in either matrix there, is left out. Returns the two (P,) sums and the texts used.
    On complete matrices the ratio of their totals is :func:`pose2clip.eval.score.matrix_score`.
    """
    both = ~np.isnan(x) & ~np.isnan(y)
    sq_diff, sq_sum = np.zeros(x.shape[0]), np.zeros(x.shape[0])
    used = 0
    for t in range(x.shape[1]):
        rows = both[:, t]
        if rows.sum() < 2:
            continue
        xt, yt = x[rows, t], y[rows, t]
        if np.ptp(xt) == 0 or np.ptp(yt) == 0:
            continue
        xn, yn = (xt - xt.min()) / np.ptp(xt), (yt - yt.min()) / np.ptp(yt)
        sq_diff[rows] += (xn - yn) ** 2
        sq_sum[rows] += xn**2 + yn**2
        used += 1
    return sq_diff, sq_sum, used


def _mean_of(per_rater: np.ndarray, raters: Sequence[int]) -> np.ndarray:
    """The (P, T) mean of the given raters' ratings where any of them rated (NaN elsewhere)."""
    chosen = per_rater[list(raters)]
    counts = (~np.isnan(chosen)).sum(axis=0)
    with np.errstate(invalid="ignore"):
        return np.where(counts > 0, np.nansum(chosen, axis=0) / np.maximum(counts, 1), np.nan)


def _splits(n_raters: int, seed: int | None) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
    """Splits of the raters into two halves (the first of size n // 2): all distinct ones, or ``MAX_SPLITS`` drawn."""
    everyone = tuple(range(n_raters))
    half = n_raters // 2
    if comb(n_raters, half) <= MAX_SPLITS:  # with an even count, A | B and B | A are one split: keep A holding rater 0
        firsts = [a for a in combinations(everyone, half) if n_raters % 2 or 0 in a]
    else:
        rng = np.random.default_rng(seed)
        firsts = [tuple(sorted(rng.choice(n_raters, half, replace=False))) for _ in range(MAX_SPLITS)]
    return [(a, tuple(r for r in everyone if r not in a)) for a in firsts]


def _ratio(sq_diff: np.ndarray, sq_sum: np.ndarray) -> np.ndarray:
    """1 - sqrt(sum sq_diff / sum sq_sum) along the last axis (NaN where nothing was compared)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return 1.0 - np.sqrt(sq_diff.sum(axis=-1) / sq_sum.sum(axis=-1))


def pose_resample_weights(n_poses: int, n_resamples: int, seed: int | None) -> np.ndarray:
    """(n_resamples, n_poses) how often each pose is drawn in each resample of the poses with replacement."""
    rng = np.random.default_rng(seed)
    return rng.multinomial(n_poses, np.full(n_poses, 1.0 / n_poses), size=n_resamples).astype(np.float64)


def _percentile(values: np.ndarray, confidence_level: float) -> tuple[float, float]:
    finite = values[np.isfinite(values)]
    if not len(finite):
        return float("nan"), float("nan")
    tail = (1.0 - confidence_level) / 2.0
    low, high = np.quantile(finite, [tail, 1.0 - tail])
    return float(low), float(high)


@dataclass(frozen=True)
class CeilingTerms:
    """What the ceiling is made of: each compared pair's per-pose terms (:func:`masked_pose_terms`)."""

    method: str
    terms: list[tuple[np.ndarray, np.ndarray]]
    per_rater: dict[str, float]
    leave_one_out: float
    split_half: float
    n_splits: int

    @property
    def value(self) -> float:
        """The ceiling the normalisation uses (``method``'s)."""
        return self.leave_one_out if self.method == "leave-one-rater-out" else self.split_half


def ceiling_terms(ratings: Ratings, seed: int | None = 0) -> CeilingTerms:
    """The leave-one-rater-out and split-half comparisons of ``ratings`` (``seed``: the drawn splits, if drawn)."""
    per_rater = ratings.per_rater
    n_raters = per_rater.shape[0]
    loo_terms, per_rater_scores = [], {}
    for r, rater in enumerate(ratings.raters):
        d, s, used = masked_pose_terms(per_rater[r], _mean_of(per_rater, [o for o in range(n_raters) if o != r]))
        if used:
            loo_terms.append((d, s))
            per_rater_scores[rater] = float(_ratio(d, s))
    split_terms = []
    for a, b in _splits(n_raters, seed):
        d, s, used = masked_pose_terms(_mean_of(per_rater, a), _mean_of(per_rater, b))
        if used:
            split_terms.append((d, s))
    loo = float(np.mean(list(per_rater_scores.values()))) if per_rater_scores else float("nan")
    split = float(np.mean([_ratio(d, s) for d, s in split_terms])) if split_terms else float("nan")
    method = "leave-one-rater-out" if n_raters >= LEAVE_ONE_OUT_FROM else "split-half"
    return CeilingTerms(method, loo_terms if method == "leave-one-rater-out" else split_terms, per_rater_scores,
                        loo, split, len(split_terms))


def _resampled_ceiling(terms: list[tuple[np.ndarray, np.ndarray]], weights: np.ndarray) -> np.ndarray:
    """(B,) the ceiling (the mean of the pairs' ratios) over each pose resample's drawn poses."""
    return np.mean([_ratio_weighted(d, s, weights) for d, s in terms], axis=0)


def _ratio_weighted(sq_diff: np.ndarray, sq_sum: np.ndarray, weights: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return 1.0 - np.sqrt((weights @ sq_diff) / (weights @ sq_sum))


def human_ceiling(ratings: Ratings, n_resamples: int = DEFAULT_PERMUTATIONS, seed: int | None = 0,
                  confidence_level: float = 0.95) -> Ceiling | None:
    """The human ceiling of ``ratings`` (None with a single rater, or when no two raters share comparable items)."""
    parts = ceiling_terms(ratings, seed) if len(ratings.raters) >= 2 else None
    if parts is None or not parts.terms:
        return None
    weights = pose_resample_weights(len(ratings.pose_ids), n_resamples, seed)
    low, high = _percentile(_resampled_ceiling(parts.terms, weights), confidence_level)
    return Ceiling(parts.value, low, high, parts.method, parts.leave_one_out, parts.per_rater, parts.split_half,
                   parts.n_splits, confidence_level, n_resamples)


def normalized_score(matrix: np.ndarray, ground_truth: np.ndarray, chance: Chance, ratings: Ratings,
                     name: str = "method", text_ids: Sequence[str] | None = None,
                     n_resamples: int = DEFAULT_PERMUTATIONS, seed: int | None = 0,
                     confidence_level: float = 0.95) -> Interval | None:
    """``(score - chance) / (ceiling - chance)`` with its percentile interval over pose resamples (None
    without a ceiling). Score and ceiling are recomputed on the same drawn poses; chance stays its mean."""
    parts = ceiling_terms(ratings, seed) if len(ratings.raters) >= 2 else None
    if parts is None or not parts.terms:
        return None
    m, g = _normalized_pair(matrix, ground_truth, name, text_ids)
    sq_diff, sq_sum = _pose_terms(m, g)
    weights = pose_resample_weights(m.shape[0], n_resamples, seed)
    with np.errstate(invalid="ignore", divide="ignore"):
        value = (float(_ratio(sq_diff, sq_sum)) - chance.mean) / (parts.value - chance.mean)
        resampled = ((_ratio_weighted(sq_diff, sq_sum, weights) - chance.mean)
                     / (_resampled_ceiling(parts.terms, weights) - chance.mean))
    low, high = _percentile(resampled, confidence_level)
    return Interval(float(value), low, high, confidence_level, n_resamples, "percentile")
