"""Chance, ceiling and the normalised score against independent numpy computations written from
their definitions: the permutation null's exact mean by enumerating every permutation, the
leave-one-rater-out and split-half ceilings by plain loops, on a ratings file written here."""

from __future__ import annotations

import csv
from itertools import combinations, permutations, product

import numpy as np
import pytest

from pose2clip.eval.bounds import (
    chance_level,
    human_ceiling,
    masked_pose_terms,
    normalized_score,
    permutation_null,
)
from pose2clip.eval.ratings import read_ratings
from pose2clip.eval.score import matrix_score


def paper_score(m: np.ndarray, g: np.ndarray) -> float:
    """The score from its definition, written again: min-max each column, 1 - |M - G| / sqrt(|M|^2 + |G|^2)."""
    def norm(x):
        x = np.asarray(x, float)
        return (x - x.min(axis=0)) / (x.max(axis=0) - x.min(axis=0))
    mn, gn = norm(m), norm(g)
    return 1.0 - np.sqrt(((mn - gn) ** 2).sum()) / np.sqrt((mn**2).sum() + (gn**2).sum())


def exact_null(m: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Every score of ``m`` with its poses permuted within each text: all P!^T combinations."""
    n_poses, n_texts = m.shape
    perms = list(permutations(range(n_poses)))
    out = []
    for choice in product(perms, repeat=n_texts):
        shuffled = np.stack([m[list(p), t] for t, p in enumerate(choice)], axis=1)
        out.append(paper_score(shuffled, g))
    return np.array(out)


def write_ratings(path, per_rater: np.ndarray, pose_ids, text_ids) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["rater", "pose_id", "text_id", "score"])
        for r, matrix in enumerate(per_rater):
            for p, pose in enumerate(pose_ids):
                for t, text in enumerate(text_ids):
                    if not np.isnan(matrix[p, t]):
                        writer.writerow([f"rater{r}", pose, text, f"{matrix[p, t]:.6f}"])


POSE_IDS = ["p0", "p1", "p2", "p3", "p4"]
TEXT_IDS = ["t0", "t1"]
# Four raters who roughly agree on a clear order of the five poses for each text.
RATERS = np.array([
    [[0.9, 0.1], [0.7, 0.3], [0.5, 0.5], [0.2, 0.8], [0.0, 1.0]],
    [[1.0, 0.0], [0.6, 0.2], [0.5, 0.6], [0.3, 0.7], [0.1, 0.9]],
    [[0.8, 0.2], [0.8, 0.4], [0.3, 0.4], [0.2, 0.9], [0.1, 0.8]],
    [[0.7, 0.0], [0.5, 0.5], [0.6, 0.3], [0.1, 0.6], [0.0, 1.0]],
])


@pytest.fixture()
def ratings(tmp_path):
    path = tmp_path / "ratings.csv"
    write_ratings(path, RATERS, POSE_IDS, TEXT_IDS)
    return read_ratings(path, POSE_IDS, TEXT_IDS)


def test_the_permutation_null_matches_the_exact_one():
    g = RATERS.mean(axis=0)
    m = np.array([[3.0, 0.5], [1.0, 2.0], [2.5, 1.0], [0.0, 4.0], [1.5, 3.0]])
    exact = exact_null(m, g)  # 120^2 = 14,400 combinations
    null = permutation_null(m, g, n_permutations=20000, seed=1)
    assert abs(null.mean() - exact.mean()) < 4 * exact.std() / np.sqrt(len(null))
    np.testing.assert_allclose(np.quantile(null, [0.025, 0.975]), np.quantile(exact, [0.025, 0.975]), atol=0.02)
    chance = chance_level(m, g, matrix_score(m, g), n_permutations=20000, seed=1)
    assert chance.mean == pytest.approx(null.mean()) and chance.n_permutations == 20000
    assert chance.p_value == pytest.approx((1 + np.sum(null >= matrix_score(m, g))) / 20001)
    # the same seed, the same null; the null is the method's own values: a rescaled method has the same one
    np.testing.assert_array_equal(permutation_null(m * 7 + 3, g, n_permutations=500, seed=1),
                                  permutation_null(m, g, n_permutations=500, seed=1))


def test_the_ground_truth_itself_is_far_above_chance():
    rng = np.random.default_rng(0)
    g = rng.random((12, 3))
    chance = chance_level(g, g, 1.0, n_permutations=999, seed=0)
    assert chance.p_value == pytest.approx(1 / 1000) and chance.high < 0.9


def test_masked_terms_are_the_score_on_complete_matrices_and_skip_missing_items():
    rng = np.random.default_rng(3)
    x, y = rng.random((6, 3)), rng.random((6, 3))
    d, s, used = masked_pose_terms(x, y)
    assert used == 3 and 1 - np.sqrt(d.sum() / s.sum()) == pytest.approx(paper_score(x, y), abs=1e-12)
    x[0, 1] = np.nan  # text 1 is compared on the other five poses, renormalised over them
    d, s, used = masked_pose_terms(x, y)
    keep = [1, 2, 3, 4, 5]
    num = ((_n(x[keep, 1]) - _n(y[keep, 1])) ** 2).sum() + sum(((_n(x[:, t]) - _n(y[:, t])) ** 2).sum() for t in (0, 2))
    den = (_n(x[keep, 1]) ** 2 + _n(y[keep, 1]) ** 2).sum() + sum((_n(x[:, t]) ** 2 + _n(y[:, t]) ** 2).sum()
                                                                  for t in (0, 2))
    assert 1 - np.sqrt(d.sum() / s.sum()) == pytest.approx(1 - np.sqrt(num / den), abs=1e-12)


def _n(v):
    return (v - v.min()) / (v.max() - v.min())


def test_ceiling_leave_one_rater_out_and_split_half_by_hand(ratings):
    loo = [paper_score(RATERS[r], RATERS[[o for o in range(4) if o != r]].mean(axis=0)) for r in range(4)]
    splits = [paper_score(RATERS[list(a)].mean(axis=0), RATERS[[r for r in range(4) if r not in a]].mean(axis=0))
              for a in combinations(range(4), 2)]
    ceiling = human_ceiling(ratings, n_resamples=2000, seed=0)
    assert ceiling.method == "leave-one-rater-out"  # four raters
    assert ceiling.leave_one_out == pytest.approx(np.mean(loo), abs=1e-9)
    assert ceiling.value == ceiling.leave_one_out
    assert list(ceiling.per_rater.values()) == pytest.approx(loo, abs=1e-9)
    assert ceiling.split_half == pytest.approx(np.mean(splits), abs=1e-9)
    assert ceiling.n_splits == 3  # 01|23, 02|13, 03|12
    assert ceiling.low <= ceiling.value <= ceiling.high < 1


def test_two_identical_raters_have_a_ceiling_of_one_and_few_raters_use_split_half(tmp_path):
    path = tmp_path / "two.csv"
    write_ratings(path, RATERS[[0, 0]], POSE_IDS, TEXT_IDS)
    ceiling = human_ceiling(read_ratings(path, POSE_IDS, TEXT_IDS), n_resamples=200)
    assert ceiling.method == "split-half" and ceiling.value == pytest.approx(1.0)
    path = tmp_path / "one.csv"
    write_ratings(path, RATERS[:1], POSE_IDS, TEXT_IDS)
    assert human_ceiling(read_ratings(path, POSE_IDS, TEXT_IDS)) is None


def test_normalised_score_known_answer(ratings):
    """Chance 0, ceiling 1: the ground truth scores (1 - chance) / (ceiling - chance), a method at chance about 0."""
    g = ratings.ground_truth
    loo = np.mean([paper_score(RATERS[r], RATERS[[o for o in range(4) if o != r]].mean(axis=0)) for r in range(4)])
    method = g + np.array([[0.05, -0.05], [0.0, 0.1], [-0.1, 0.0], [0.05, 0.0], [0.0, -0.05]])
    exact_chance = exact_null(method, g).mean()
    chance = chance_level(method, g, matrix_score(method, g), n_permutations=20000, seed=2)
    assert chance.mean == pytest.approx(exact_chance, abs=0.003)
    z = normalized_score(method, g, chance, ratings, n_resamples=4000, seed=0)
    expected = (paper_score(method, g) - chance.mean) / (loo - chance.mean)
    assert z.value == pytest.approx(expected, abs=1e-9)
    assert z.value > 1  # closer to the mean rating than any one rater is to the others
    assert z.low <= z.value <= z.high and z.method == "percentile"
    # a method whose score equals its chance level normalises to 0
    fake = type(chance)(paper_score(method, g), 0, 0, 1, 1, 0.95)
    assert normalized_score(method, g, fake, ratings, n_resamples=200).value == pytest.approx(0.0, abs=1e-12)
