"""One test procedure for every comparison of methods: a paired bootstrap over poses, and over
raters too when there are several (two-level), its percentile intervals and p-values read off
the same resampled distribution, every pair of methods, Holm's correction, and the ranking.

Each resample draws the poses with replacement and, with two or more raters, the raters with
replacement as well: the resample's ground truth is the mean of the drawn raters' ratings
(a rater drawn twice counts twice; an item none of the drawn raters rated keeps the full
ground truth's value), each text min-max normalised over all poses (a text whose resampled
mean is constant keeps the full ground truth's column). Every method is scored on the same
resample, over the drawn poses, against that ground truth.

Interval and p-value agree by construction: the interval is the percentile interval of the
resampled differences (numpy's linear quantiles) and the p-value is the smallest alpha at
which the 1 - alpha percentile interval of the same distribution leaves 0 out, so
``p < 1 - confidence_level`` exactly when the interval excludes 0. Holm's step-down correction
over all pairs gives each pair its adjusted p; a difference *holds* when the adjusted p is
below ``1 - confidence_level``. Beside it, each pair's interval at its Holm level (``1 - alpha /
(m - i + 1)`` for the pair with the i-th smallest p of m) excludes 0 whenever it holds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from pose2clip.eval.ratings import Ratings
from pose2clip.eval.score import Interval, normalize_columns

_CHUNK = 256  # resamples computed at once


@dataclass(frozen=True)
class PairTest:
    """score(a) - score(b) under the shared resamples.

    Attributes:
        difference: the observed difference with its percentile interval.
        p_value: the smallest alpha whose 1 - alpha percentile interval excludes 0.
        p_holm: Holm's adjusted p over all pairs.
        holds: ``p_holm < 1 - confidence_level``.
        holm_interval: the percentile interval at the pair's Holm level ``holm_level``.
    """

    a: str
    b: str
    difference: Interval
    p_value: float
    p_holm: float
    holds: bool
    holm_interval: tuple[float, float]
    holm_level: float


@dataclass(frozen=True)
class Ranking:
    """Every method's score with its interval under one resampling, all pairs tested, best first.

    Attributes:
        order: the methods by score, best first.
        scores: method -> its score with the percentile interval of the same resamples.
        pairs: every pair (a ranked above b), Holm-corrected.
        resampling: ``poses and raters`` (two-level) or ``poses``.
    """

    order: list[str]
    scores: dict[str, Interval]
    pairs: list[PairTest]
    resampling: str
    n_resamples: int
    confidence_level: float

    def better_than(self, name: str) -> list[str]:
        """The methods ``name`` beats with a difference that holds."""
        return [p.b for p in self.pairs if p.a == name and p.holds and p.difference.value > 0] + \
               [p.a for p in self.pairs if p.b == name and p.holds and p.difference.value < 0]


def percentile_interval(dist: np.ndarray, confidence_level: float) -> tuple[float, float]:
    """The central ``confidence_level`` percentile interval of ``dist`` (numpy's linear quantiles)."""
    tail = (1.0 - confidence_level) / 2.0
    low, high = np.quantile(dist, [tail, 1.0 - tail])
    return float(low), float(high)


def percentile_p_value(dist: np.ndarray) -> float:
    """The smallest alpha at which the 1 - alpha percentile interval of ``dist`` leaves 0 out.

    With Q numpy's linear quantile function of the sorted values, 0 lies outside [Q(alpha/2),
    Q(1 - alpha/2)] exactly when alpha/2 exceeds q_b = max{q: Q(q) <= 0} or 1 - q_a, q_a =
    min{q: Q(q) >= 0}: p = 2 min(q_b, 1 - q_a), capped at 1 (0 when every value is on one side).
    """
    d = np.sort(np.asarray(dist, dtype=np.float64))
    n = len(d)
    if n < 2 or d[0] > 0 or d[-1] < 0:
        return 0.0 if n and (d[0] > 0 or d[-1] < 0) else 1.0
    k = int(np.searchsorted(d, 0.0, side="left"))  # first value >= 0
    h_a = 0.0 if k == 0 else (k - 1) + (-d[k - 1]) / (d[k] - d[k - 1])
    j = int(np.searchsorted(d, 0.0, side="right")) - 1  # last value <= 0
    h_b = float(n - 1) if j == n - 1 else j + (-d[j]) / (d[j + 1] - d[j])
    q_a, q_b = h_a / (n - 1), h_b / (n - 1)
    return float(min(1.0, 2.0 * min(q_b, 1.0 - q_a)))


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values (in the given order)."""
    p = np.asarray(p_values, dtype=np.float64)
    m = len(p)
    order = np.argsort(p, kind="stable")
    adjusted = np.empty(m)
    running = 0.0
    for i, k in enumerate(order):
        running = max(running, min(1.0, (m - i) * p[k]))
        adjusted[k] = running
    return adjusted


def _resampled_truth(per_rater: np.ndarray, drawn: np.ndarray, full: np.ndarray) -> np.ndarray:
    """(n, P, T) the normalised mean ratings of n rater draws (``drawn`` (n, R): how often each rater is drawn).

    An item none of the drawn raters rated keeps ``full``'s value; a text whose mean comes out
    constant keeps ``full``'s column. Columns are min-max normalised over all poses.
    """
    n_raters, n_poses, n_texts = per_rater.shape
    present = (~np.isnan(per_rater)).reshape(n_raters, -1).astype(np.float64)
    values = np.nan_to_num(per_rater).reshape(n_raters, -1) * present
    total = drawn @ present  # (n, P*T)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(total > 0, (drawn @ values) / total, full.reshape(1, -1))
    mean = mean.reshape(-1, n_poses, n_texts)
    low, high = mean.min(axis=1, keepdims=True), mean.max(axis=1, keepdims=True)
    flat = high == low
    mean = np.where(flat, full[None], mean)
    low = np.where(flat, full.min(axis=0)[None, None], low)
    high = np.where(flat, full.max(axis=0)[None, None], high)
    return (mean - low) / (high - low)


def resampled_scores(matrices: Mapping[str, np.ndarray], ratings: Ratings, text_ids: Sequence[str] | None = None,
                     n_resamples: int = 9999, seed: int | None = 0,
                     resample_texts: bool = False) -> tuple[np.ndarray, np.ndarray, str]:
    """(K,) the methods' scores and (B, K) their scores on B shared resamples (poses, and raters when R > 1;
    and the texts too with ``resample_texts``: a resample's score weighs each text by how often it was drawn).

    Returns (scores, resampled, resampling label).
    """
    names = list(matrices)
    g_full = ratings.ground_truth
    gn_full = normalize_columns(g_full, "ground truth", text_ids)
    ms = np.stack([normalize_columns(matrices[n], n, text_ids) for n in names])  # (K, P, T)
    observed = 1.0 - np.sqrt(((ms - gn_full) ** 2).sum(axis=(1, 2)) / (ms**2 + gn_full**2).sum(axis=(1, 2)))
    n_raters, (n_poses, n_texts) = len(ratings.raters), g_full.shape
    two_level = n_raters > 1
    rng = np.random.default_rng(seed)
    out = np.empty((n_resamples, len(names)))
    for start in range(0, n_resamples, _CHUNK):
        n = min(_CHUNK, n_resamples - start)
        weights = rng.multinomial(n_poses, np.full(n_poses, 1.0 / n_poses), size=n).astype(np.float64)  # (n, P)
        if two_level:
            drawn = rng.multinomial(n_raters, np.full(n_raters, 1.0 / n_raters), size=n).astype(np.float64)
            truth = _resampled_truth(ratings.per_rater, drawn, g_full)  # (n, P, T)
        else:
            truth = np.broadcast_to(gn_full, (n, *gn_full.shape))
        text_weights = rng.multinomial(n_texts, np.full(n_texts, 1.0 / n_texts), size=n).astype(np.float64) \
            if resample_texts else None
        for k in range(len(names)):
            sq_diff, sq_sum = (ms[k][None] - truth) ** 2, ms[k][None] ** 2 + truth**2  # (n, P, T)
            if text_weights is None:
                num, den = (weights * sq_diff.sum(axis=2)).sum(axis=1), (weights * sq_sum.sum(axis=2)).sum(axis=1)
            else:
                num = np.einsum("np,npt,nt->n", weights, sq_diff, text_weights)
                den = np.einsum("np,npt,nt->n", weights, sq_sum, text_weights)
            out[start:start + n, k] = 1.0 - np.sqrt(num / den)
    label = "poses and raters" if two_level else "poses"
    return observed, out, label.replace(" and ", ", ") + " and texts" if resample_texts else label


def rank_methods(matrices: Mapping[str, np.ndarray], ratings: Ratings, text_ids: Sequence[str] | None = None,
                 n_resamples: int = 9999, seed: int | None = 0, confidence_level: float = 0.95,
                 resample_texts: bool = False) -> Ranking:
    """Score every method on shared resamples, test every pair (Holm) and rank them, best first.

    ``resample_texts``: draw the texts too (the conclusions then reach to other texts like these).
    """
    names = list(matrices)
    observed, dist, resampling = resampled_scores(matrices, ratings, text_ids, n_resamples, seed, resample_texts)
    scores = {n: Interval(float(observed[k]), *percentile_interval(dist[:, k], confidence_level), confidence_level,
                          n_resamples, "percentile") for k, n in enumerate(names)}
    order = [names[k] for k in np.argsort(-observed, kind="stable")]
    rank = {n: i for i, n in enumerate(order)}
    pairs = [(a, b) if rank[a] < rank[b] else (b, a) for a, b in combinations(names, 2)]
    pairs.sort(key=lambda ab: (rank[ab[0]], rank[ab[1]]))
    diffs = [dist[:, names.index(a)] - dist[:, names.index(b)] for a, b in pairs]
    p_values = [percentile_p_value(d) for d in diffs]
    adjusted = holm(p_values)
    alpha = 1.0 - confidence_level
    steps = {k: i for i, k in enumerate(np.argsort(p_values, kind="stable"))}
    tests = []
    for k, ((a, b), d) in enumerate(zip(pairs, diffs)):
        value = float(observed[names.index(a)] - observed[names.index(b)])
        level = 1.0 - alpha / (len(pairs) - steps[k])
        tests.append(PairTest(a, b, Interval(value, *percentile_interval(d, confidence_level), confidence_level,
                                             n_resamples, "percentile"),
                              p_values[k], float(adjusted[k]), bool(adjusted[k] < alpha),
                              percentile_interval(d, level), level))
    return Ranking(order, scores, tests, resampling, n_resamples, confidence_level)
