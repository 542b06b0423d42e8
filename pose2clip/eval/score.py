"""The similarity-matrix score of a method against human ratings, its bootstrap interval, the
per-text breakdown and the paired comparison of two methods.

A method gives, for P poses and T texts, a (P, T) similarity matrix ``M``; the ratings give the
ground truth ``G`` of the same shape. Each column (one text) of both is min-max normalised to
[0, 1] over the poses, and

    score = 1 - sqrt(sum((M - G)^2)) / sqrt(sum(M^2 + G^2))

(1 when the normalised matrices are identical). The formula depends on each column only up to
a positive scale and a shift, so a method's raw units (cosines, logits) do not matter.

Bootstrap intervals resample poses (rows) with replacement, the columns staying normalised
over the full pose set: a resample's score is the same ratio over the drawn rows, so a
resample never has to renormalise a column that happens to come out constant. Intervals use
:func:`scipy.stats.bootstrap` (BCa by default); a paired comparison scores both methods on the
same resamples.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy.stats import DegenerateDataWarning, bootstrap

DEFAULT_RESAMPLES = 9999
"""Bootstrap resamples (scipy's default)."""


@dataclass(frozen=True)
class Interval:
    """A point value with its two-sided bootstrap confidence interval (``method``: scipy's, e.g. BCa)."""

    value: float
    low: float
    high: float
    confidence_level: float
    n_resamples: int
    method: str


@dataclass(frozen=True)
class MethodScore:
    """One method's result: its matrix, its score with interval, and the score per text.

    Attributes:
        name: the method's name (``pose2clip``, ``sim_render``, ...).
        matrix: the method's raw (P, T) similarity matrix.
        normalized: ``matrix`` with each column min-max normalised to [0, 1].
        score: the matrix score against the ground truth, with its interval over poses.
        per_text: (T,) the same score computed on each column alone.
    """

    name: str
    matrix: np.ndarray
    normalized: np.ndarray
    score: Interval
    per_text: np.ndarray


@dataclass(frozen=True)
class Comparison:
    """A paired bootstrap comparison of two methods scored against the same ground truth.

    Attributes:
        a, b: the two methods' names.
        difference: score(a) - score(b), with its interval over the shared resamples.
        p_value: two-sided bootstrap p-value of "no difference": twice the smaller share of
            resampled differences on either side of 0, counted as (k + 1) / (n + 1) so that it
            is never 0 from a finite number of resamples (at most 1).
        sign_flip_share: share of resamples whose difference has the opposite sign of the
            observed one (or is 0 when the observed one is not).
    """

    a: str
    b: str
    difference: Interval
    p_value: float
    sign_flip_share: float


def _column_label(j: int, text_ids: Sequence[str] | None) -> str:
    return f"text {text_ids[j]!r} (column {j})" if text_ids is not None else f"column {j}"


def _check_matrix(matrix: np.ndarray, name: str, text_ids: Sequence[str] | None) -> np.ndarray:
    m = np.asarray(matrix, dtype=np.float64)
    if m.ndim != 2 or m.shape[0] < 2 or m.shape[1] < 1:
        raise ValueError(f"{name}: expected a (poses, texts) matrix with at least 2 poses, found shape {m.shape}")
    if text_ids is not None and len(text_ids) != m.shape[1]:
        raise ValueError(f"{name}: expected {len(text_ids)} columns (one per text), found {m.shape[1]}")
    bad = np.argwhere(~np.isfinite(m))
    if len(bad):
        p, t = bad[0]
        raise ValueError(f"{name}: pose row {p}, {_column_label(t, text_ids)}: expected a finite number, "
                         f"found {m[p, t]}")
    return m


def normalize_columns(matrix: np.ndarray, name: str = "matrix", text_ids: Sequence[str] | None = None) -> np.ndarray:
    """Min-max normalise each column of a (P, T) matrix to [0, 1] (a new float64 array).

    ``name`` (whose matrix: a method's name, ``ground truth``) and ``text_ids`` only word the
    errors: a constant column (max == min) cannot be normalised and raises a ``ValueError``
    naming the text and the matrix; so do NaN/Inf entries and a shape with fewer than 2 poses.
    """
    m = _check_matrix(matrix, name, text_ids)
    low, high = m.min(axis=0), m.max(axis=0)
    constant = np.flatnonzero(high == low)
    if len(constant):
        j = constant[0]
        raise ValueError(f"{name}: {_column_label(j, text_ids)}: expected scores that differ between poses "
                         f"(min-max normalisation), found every pose at {low[j]:g}")
    return (m - low) / (high - low)


def _normalized_pair(matrix: np.ndarray, ground_truth: np.ndarray, name: str,
                     text_ids: Sequence[str] | None) -> tuple[np.ndarray, np.ndarray]:
    m = normalize_columns(matrix, name, text_ids)
    g = normalize_columns(ground_truth, "ground truth", text_ids)
    if m.shape != g.shape:
        raise ValueError(f"{name}: expected the ground truth's shape {g.shape} (poses, texts), found {m.shape}")
    return m, g


def _ratio_score(sq_diff: np.ndarray, sq_sum: np.ndarray, axis: int = -1) -> np.ndarray:
    """1 - sqrt(sum sq_diff) / sqrt(sum sq_sum) along ``axis``; 1 where both sums are 0."""
    num, den = sq_diff.sum(axis=axis), sq_sum.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, 1.0 - np.sqrt(num) / np.sqrt(den), 1.0)


def _pose_terms(m: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pose sums over texts of (M - G)^2 and M^2 + G^2 (normalised matrices)."""
    return ((m - g) ** 2).sum(axis=1), (m**2 + g**2).sum(axis=1)


def matrix_score(matrix: np.ndarray, ground_truth: np.ndarray, name: str = "method",
                 text_ids: Sequence[str] | None = None) -> float:
    """The matrix score of a method's (P, T) similarities against the (P, T) ground truth.

    Both are column-normalised (:func:`normalize_columns`) first; 1 means identical.
    """
    m, g = _normalized_pair(matrix, ground_truth, name, text_ids)
    return float(_ratio_score((m - g) ** 2, m**2 + g**2, axis=None))


def per_text_scores(matrix: np.ndarray, ground_truth: np.ndarray, name: str = "method",
                    text_ids: Sequence[str] | None = None) -> np.ndarray:
    """(T,) the matrix score of each column alone (the same formula over one text's poses)."""
    m, g = _normalized_pair(matrix, ground_truth, name, text_ids)
    return _ratio_score((m - g) ** 2, m**2 + g**2, axis=0)


def per_text_intervals(matrix: np.ndarray, ground_truth: np.ndarray, name: str = "method",
                       text_ids: Sequence[str] | None = None, n_resamples: int = DEFAULT_RESAMPLES,
                       seed: int | None = 0, confidence_level: float = 0.95) -> np.ndarray:
    """(T, 2) each text's score's percentile interval over pose resamples (the columns normalised over
    all poses, each resample's score the ratio over its drawn poses, as for the whole matrix)."""
    m, g = _normalized_pair(matrix, ground_truth, name, text_ids)
    rng = np.random.default_rng(seed)
    n_poses = m.shape[0]
    weights = rng.multinomial(n_poses, np.full(n_poses, 1.0 / n_poses), size=n_resamples).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        num, den = weights @ ((m - g) ** 2), weights @ (m**2 + g**2)  # (B, T)
        resampled = np.where(den > 0, 1.0 - np.sqrt(num / den), 1.0)
    tail = (1.0 - confidence_level) / 2.0
    return np.quantile(resampled, [tail, 1.0 - tail], axis=0).T


def _bootstrap(data: tuple[np.ndarray, ...], statistic, value: float, n_resamples: int, seed: int | None,
               confidence_level: float, method: str) -> tuple[Interval, np.ndarray]:
    """scipy's bootstrap over poses (paired arrays); a degenerate distribution gives (value, value)."""
    if n_resamples < 1:
        raise ValueError(f"bootstrap: field 'n_resamples': expected a positive integer, found {n_resamples}")
    if not 0 < confidence_level < 1:
        raise ValueError(f"bootstrap: field 'confidence_level': expected a number in (0, 1), found {confidence_level}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DegenerateDataWarning)
        with np.errstate(invalid="ignore", divide="ignore"):
            res = bootstrap(data, statistic, n_resamples=n_resamples, paired=True, vectorized=True,
                            confidence_level=confidence_level, method=method, rng=np.random.default_rng(seed))
    dist = np.asarray(res.bootstrap_distribution)
    if np.ptp(dist) == 0:  # every resample gives the same value (identical matrices, a method against itself)
        low = high = float(dist[0])
    else:
        low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return Interval(value, low, high, confidence_level, n_resamples, method), dist


def bootstrap_score(matrix: np.ndarray, ground_truth: np.ndarray, name: str = "method",
                    text_ids: Sequence[str] | None = None, n_resamples: int = DEFAULT_RESAMPLES,
                    seed: int | None = 0, confidence_level: float = 0.95, method: str = "BCa") -> Interval:
    """The matrix score with its bootstrap interval over poses (rows resampled with replacement).

    ``seed`` fixes the resamples: the same seed and pose count draw the same resamples for every
    method. ``method`` is scipy's (``BCa``, ``percentile``, ``basic``).
    """
    m, g = _normalized_pair(matrix, ground_truth, name, text_ids)
    sq_diff, sq_sum = _pose_terms(m, g)
    value = float(_ratio_score(sq_diff, sq_sum))
    interval, _ = _bootstrap((sq_diff, sq_sum), _ratio_score, value, n_resamples, seed, confidence_level, method)
    return interval


def score_method(name: str, matrix: np.ndarray, ground_truth: np.ndarray, text_ids: Sequence[str] | None = None,
                 n_resamples: int = DEFAULT_RESAMPLES, seed: int | None = 0,
                 confidence_level: float = 0.95) -> MethodScore:
    """Everything the report shows for one method: normalised matrix, score with interval, per-text scores."""
    return MethodScore(
        name=name,
        matrix=np.asarray(matrix, dtype=np.float64),
        normalized=normalize_columns(matrix, name, text_ids),
        score=bootstrap_score(matrix, ground_truth, name, text_ids, n_resamples, seed, confidence_level),
        per_text=per_text_scores(matrix, ground_truth, name, text_ids),
    )


def compare_methods(matrix_a: np.ndarray, matrix_b: np.ndarray, ground_truth: np.ndarray,
                    names: tuple[str, str] = ("a", "b"), text_ids: Sequence[str] | None = None,
                    n_resamples: int = DEFAULT_RESAMPLES, seed: int | None = 0,
                    confidence_level: float = 0.95, method: str = "BCa") -> Comparison:
    """Paired bootstrap of score(a) - score(b): both methods are scored on the same pose resamples."""
    ma, g = _normalized_pair(matrix_a, ground_truth, names[0], text_ids)
    mb, _ = _normalized_pair(matrix_b, ground_truth, names[1], text_ids)
    terms = (*_pose_terms(ma, g), *_pose_terms(mb, g))

    def difference(da, sa, db, sb, axis=-1):
        return _ratio_score(da, sa, axis) - _ratio_score(db, sb, axis)

    value = float(difference(*terms))
    interval, dist = _bootstrap(terms, difference, value, n_resamples, seed, confidence_level, method)
    n = len(dist)
    p_value = min(1.0, 2.0 * (min(np.sum(dist <= 0), np.sum(dist >= 0)) + 1) / (n + 1))
    flipped = np.sign(dist) != np.sign(value) if value != 0 else dist != 0
    return Comparison(names[0], names[1], interval, float(p_value), float(np.mean(flipped)))


def compare_all(matrices: Mapping[str, np.ndarray], ground_truth: np.ndarray,
                text_ids: Sequence[str] | None = None, reference: str | None = None,
                n_resamples: int = DEFAULT_RESAMPLES, seed: int | None = 0,
                confidence_level: float = 0.95) -> list[Comparison]:
    """Paired comparisons of every pair of methods, or of ``reference`` against each other one."""
    names = list(matrices)
    if reference is not None and reference not in matrices:
        raise KeyError(f"compare: field 'reference': expected one of {names}, found {reference!r}")
    pairs = [(reference, n) for n in names if n != reference] if reference is not None else combinations(names, 2)
    return [compare_methods(matrices[a], matrices[b], ground_truth, (a, b), text_ids, n_resamples, seed,
                            confidence_level) for a, b in pairs]
