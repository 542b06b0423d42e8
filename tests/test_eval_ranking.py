"""The one test procedure: interval and p-value agree by construction, Holm by hand, the two-level
bootstrap, a ranking with a known answer, and the rank agreement against scipy."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from scipy.stats import kendalltau, spearmanr

from pose2clip.eval.rank_agreement import rank_agreement
from pose2clip.eval.ranking import holm, percentile_interval, percentile_p_value, rank_methods, resampled_scores
from pose2clip.eval.ratings import read_ratings
from pose2clip.eval.score import bootstrap_score, matrix_score

P, T, R = 16, 4, 4
POSE_IDS = [f"p{i}" for i in range(P)]
TEXT_IDS = [f"t{j}" for j in range(T)]


def _ratings(tmp_path, raters: np.ndarray):
    path = tmp_path / "ratings.csv"
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["rater", "pose_id", "text_id", "score"])
        for r, matrix in enumerate(raters):
            for p, pose in enumerate(POSE_IDS):
                for t, text in enumerate(TEXT_IDS):
                    writer.writerow([f"r{r}", pose, text, f"{matrix[p, t]:.6f}"])
    return read_ratings(path, POSE_IDS, TEXT_IDS)


@pytest.fixture(scope="module")
def known(tmp_path_factory):
    """Four raters around one truth; the ground truth itself, a near copy, a copy of that, and a shuffle."""
    rng = np.random.default_rng(7)
    truth = rng.random((P, T))
    ratings = _ratings(tmp_path_factory.mktemp("ranking"), np.clip(truth + rng.normal(0, 0.1, (R, P, T)), 0, 1))
    g = ratings.ground_truth
    near = g + rng.normal(0, 0.15, g.shape)
    shuffled = np.stack([g[rng.permutation(P), t] for t in range(T)], axis=1)
    return ratings, {"shuffled": shuffled, "near": near, "truth": g.copy(), "near_copy": near.copy()}


@pytest.mark.parametrize("seed", range(40))
def test_interval_and_p_value_agree_by_construction(seed):
    rng = np.random.default_rng(seed)
    dist = rng.normal(rng.normal(0, 1.5), 1, rng.integers(3, 400))
    if seed % 5 == 0:
        dist = np.round(dist, 1)  # ties, zeros among them
    p = percentile_p_value(dist)
    for alpha in (0.001, 0.01, 0.05, 0.1, 0.3, 0.6):
        low, high = percentile_interval(dist, 1 - alpha)
        assert (p < alpha) == (low > 0 or high < 0), (p, alpha, low, high)


def test_p_value_edges():
    assert percentile_p_value(np.array([0.1, 0.2, 0.3])) == 0.0
    assert percentile_p_value(np.zeros(5)) == 1.0
    assert percentile_p_value(np.array([-1.0, 1.0])) == 1.0  # 0 is the median


def test_holm_by_hand():
    # sorted 0.01, 0.03, 0.04 times 3, 2, 1: 0.03, 0.06, 0.04 -> running maximum 0.03, 0.06, 0.06
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])
    np.testing.assert_allclose(holm([0.5, 0.9]), [1.0, 1.0])


def test_known_ranking_and_its_marks(known):
    ratings, matrices = known
    ranking = rank_methods(matrices, ratings, TEXT_IDS, n_resamples=2000, seed=0)
    assert ranking.resampling == "poses and raters"
    assert ranking.order[0] == "truth" and ranking.order[-1] == "shuffled"
    assert set(ranking.order[1:3]) == {"near", "near_copy"}
    for name, interval in ranking.scores.items():
        assert interval.value == pytest.approx(matrix_score(matrices[name], ratings.ground_truth), abs=1e-12)
        assert interval.low <= interval.high
    assert ranking.scores["truth"].value == 1.0
    pairs = {(p.a, p.b): p for p in ranking.pairs}
    assert len(pairs) == 6
    copies = pairs.get(("near", "near_copy")) or pairs[("near_copy", "near")]
    assert copies.difference.value == 0 and copies.p_value == 1.0 and not copies.holds
    for pair in ranking.pairs:
        excludes = pair.difference.low > 0 or pair.difference.high < 0
        assert (pair.p_value < 0.05) == excludes  # the same distribution
        if pair.holds:
            assert pair.holm_interval[0] > 0 or pair.holm_interval[1] < 0
        assert pair.p_holm >= pair.p_value
    held = {(p.a, p.b) for p in ranking.pairs if p.holds}
    assert held == {(a, b) for a, b in pairs if {a, b} != {"near", "near_copy"}}
    assert ranking.better_than("truth") == [n for n in ranking.order[1:]]
    assert ranking.better_than("shuffled") == []


def test_one_rater_resamples_poses_only_like_the_pose_bootstrap(tmp_path):
    rng = np.random.default_rng(1)
    ratings = _ratings(tmp_path, rng.random((1, P, T)))
    m = ratings.ground_truth + rng.normal(0, 0.3, (P, T))
    observed, dist, how = resampled_scores({"m": m}, ratings, TEXT_IDS, n_resamples=4000, seed=3)
    assert how == "poses" and observed[0] == pytest.approx(matrix_score(m, ratings.ground_truth), abs=1e-12)
    scipy_interval = bootstrap_score(m, ratings.ground_truth, n_resamples=4000, seed=3, method="percentile")
    np.testing.assert_allclose(percentile_interval(dist[:, 0], 0.95), (scipy_interval.low, scipy_interval.high),
                               atol=0.02)


def test_raters_widen_the_interval(known):
    """The two-level bootstrap adds the raters' spread to the poses'."""
    ratings, matrices = known
    _, two_level, _ = resampled_scores({"near": matrices["near"]}, ratings, TEXT_IDS, n_resamples=2000, seed=0)
    one = type(ratings)(**{**ratings.__dict__, "raters": ratings.raters[:1], "per_rater": ratings.per_rater[:1],
                           "repeats": ratings.repeats[:1], "rows": ratings.rows[:1]})
    one = type(ratings)(**{**one.__dict__, "ground_truth": ratings.ground_truth})
    _, poses_only, _ = resampled_scores({"near": matrices["near"]}, one, TEXT_IDS, n_resamples=2000, seed=0)
    assert two_level[:, 0].std() > poses_only[:, 0].std()


def test_rank_agreement_matches_scipy(known):
    ratings, matrices = known
    g, m = ratings.ground_truth, matrices["near"]
    ra = rank_agreement(m, g, n_resamples=300, seed=0)
    rho = np.mean([spearmanr(m[:, t], g[:, t]).statistic for t in range(T)])
    tau = np.mean([kendalltau(m[:, t], g[:, t]).statistic for t in range(T)])
    pairs = [(i, j, t) for t in range(T) for i in range(P) for j in range(i + 1, P) if g[i, t] != g[j, t]]
    same = sum(np.sign(m[i, t] - m[j, t]) == np.sign(g[i, t] - g[j, t]) for i, j, t in pairs)
    assert ra.spearman.value == pytest.approx(rho, abs=1e-12) and ra.kendall.value == pytest.approx(tau, abs=1e-12)
    assert ra.preference_accuracy.value == pytest.approx(same / len(pairs), abs=1e-12)
    for interval in (ra.spearman, ra.kendall, ra.preference_accuracy):
        assert interval.low <= interval.value <= interval.high
    perfect = rank_agreement(g, g, n_resamples=100)
    assert perfect.spearman.value == perfect.kendall.value == perfect.preference_accuracy.value == 1.0


def test_drawing_the_texts_too_widens_the_intervals(known):
    ratings, matrices = known
    pair = {"near": matrices["near"], "shuffled": matrices["shuffled"]}
    without = rank_methods(pair, ratings, TEXT_IDS, n_resamples=2000, seed=0)
    with_texts = rank_methods(pair, ratings, TEXT_IDS, n_resamples=2000, seed=0, resample_texts=True)
    assert with_texts.resampling == "poses, raters and texts" and without.resampling == "poses and raters"
    assert with_texts.scores["near"].value == without.scores["near"].value  # the point is the same
    width = {k: r.pairs[0].difference.high - r.pairs[0].difference.low for k, r in (("w", with_texts), ("o", without))}
    assert width["w"] > width["o"]
    one = type(ratings)(**{**ratings.__dict__, "raters": ratings.raters[:1], "per_rater": ratings.per_rater[:1],
                           "repeats": ratings.repeats[:1], "rows": ratings.rows[:1]})
    assert resampled_scores(pair, one, TEXT_IDS, 50, resample_texts=True)[2] == "poses and texts"
