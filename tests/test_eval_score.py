"""The similarity-matrix score: hand-worked values, invariances, bootstrap intervals, paired comparison."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pose2clip.eval.score import (
    bootstrap_score,
    compare_all,
    compare_methods,
    matrix_score,
    normalize_columns,
    per_text_scores,
    score_method,
)

# A 3-pose x 2-text example worked out by hand.
# M's columns (1, 3, 2) and (4, 2, 0) normalise to (0, 1, .5) and (1, .5, 0);
# G's columns (0, 1, .5) and (1, 1, 0) stay (0, 1, .5) and (1, 1, 0).
M_RAW = np.array([[1.0, 4.0], [3.0, 2.0], [2.0, 0.0]])
G_RAW = np.array([[0.0, 1.0], [1.0, 1.0], [0.5, 0.0]])
# sum (M - G)^2 = 0 (column 0) + 0.5^2 (column 1, pose 1) = 0.25
# sum M^2 = (0 + 1 + .25) + (1 + .25 + 0) = 2.5;  sum G^2 = (0 + 1 + .25) + (1 + 1 + 0) = 3.25
HAND_SCORE = 1 - math.sqrt(0.25) / math.sqrt(2.5 + 3.25)  # 0.791486
# per text: column 0 identical -> 1; column 1: 1 - sqrt(.25) / sqrt(1.25 + 2)
HAND_PER_TEXT = [1.0, 1 - math.sqrt(0.25) / math.sqrt(1.25 + 2.0)]  # 0.72265


def _pair(seed: int = 0, poses: int = 25, texts: int = 6, noise: float = 0.3):
    rng = np.random.default_rng(seed)
    g = rng.random((poses, texts))
    return g + rng.normal(0, noise, g.shape), g


def test_normalize_columns_by_hand():
    np.testing.assert_allclose(normalize_columns(M_RAW), [[0, 1], [1, 0.5], [0.5, 0]])


def test_score_against_hand_worked_values():
    assert matrix_score(M_RAW, G_RAW) == pytest.approx(HAND_SCORE, abs=1e-12)
    assert HAND_SCORE == pytest.approx(0.791486, abs=1e-6)
    np.testing.assert_allclose(per_text_scores(M_RAW, G_RAW), HAND_PER_TEXT, atol=1e-12)


def test_identical_matrices_score_one():
    m, _ = _pair()
    assert matrix_score(m, m) == 1.0
    np.testing.assert_array_equal(per_text_scores(m, m), np.ones(m.shape[1]))


def test_score_unchanged_under_per_column_affine_change_of_either_matrix():
    m, g = _pair(seed=1)
    rng = np.random.default_rng(2)
    scale, shift = rng.uniform(0.01, 50, m.shape[1]), rng.uniform(-100, 100, m.shape[1])
    base = matrix_score(m, g)
    assert matrix_score(m * scale + shift, g) == pytest.approx(base, abs=1e-12)
    assert matrix_score(m, g * scale + shift) == pytest.approx(base, abs=1e-12)
    np.testing.assert_allclose(per_text_scores(m * scale + shift, g), per_text_scores(m, g), atol=1e-12)
    # a negative scale is not such a change: it flips the column and the score drops
    assert matrix_score(-m, g) < base - 0.1


def test_a_worse_method_scores_lower():
    m_good, g = _pair(seed=3, noise=0.1)
    m_bad = m_good + np.random.default_rng(4).normal(0, 1.0, g.shape)
    assert matrix_score(m_good, g) > matrix_score(m_bad, g)


def test_constant_column_names_the_text_and_the_matrix():
    m, g = _pair(texts=3)
    m[:, 1] = 0.25
    with pytest.raises(ValueError, match=r"sim_render: text 'jump_rope' \(column 1\).*every pose at 0.25"):
        matrix_score(m, g, name="sim_render", text_ids=["t0", "jump_rope", "t2"])
    m_ok = g.copy()
    g[:, 2] = 0.5
    with pytest.raises(ValueError, match=r"ground truth: text 't2' \(column 2\)"):
        matrix_score(m_ok, g, name="pose2clip", text_ids=["t0", "jump_rope", "t2"])


def test_bad_matrices_are_refused():
    m, g = _pair(texts=3)
    m[4, 2] = np.nan
    with pytest.raises(ValueError, match=r"pose2clip: pose row 4, column 2: expected a finite number"):
        matrix_score(m, g, name="pose2clip")
    with pytest.raises(ValueError, match=r"vlm_rm: expected the ground truth's shape \(25, 3\)"):
        matrix_score(g[:-1], g, name="vlm_rm")
    with pytest.raises(ValueError, match="expected 4 columns"):
        matrix_score(g, g, text_ids=["a", "b", "c", "d"])


def test_bootstrap_interval_contains_the_point_score_and_is_seeded():
    for seed in range(4):
        m, g = _pair(seed=seed)
        ci = bootstrap_score(m, g, n_resamples=2000, seed=seed)
        assert ci.value == pytest.approx(matrix_score(m, g), abs=1e-12)
        assert ci.low < ci.value < ci.high
        assert ci.n_resamples == 2000 and ci.confidence_level == 0.95
    assert bootstrap_score(m, g, n_resamples=500, seed=7) == bootstrap_score(m, g, n_resamples=500, seed=7)
    assert bootstrap_score(m, g, n_resamples=500, seed=7) != bootstrap_score(m, g, n_resamples=500, seed=8)
    narrow = bootstrap_score(m, g, n_resamples=2000, confidence_level=0.5)
    wide = bootstrap_score(m, g, n_resamples=2000, confidence_level=0.99)
    assert wide.low < narrow.low < narrow.high < wide.high


def test_bootstrap_of_identical_matrices_is_the_point():
    m, _ = _pair()
    ci = bootstrap_score(m, m, n_resamples=200)
    assert (ci.value, ci.low, ci.high) == (1.0, 1.0, 1.0)


def test_bootstrap_options_are_checked():
    m, g = _pair()
    with pytest.raises(ValueError, match="n_resamples"):
        bootstrap_score(m, g, n_resamples=0)
    with pytest.raises(ValueError, match="confidence_level"):
        bootstrap_score(m, g, confidence_level=1.0)


def test_paired_comparison_of_a_method_with_itself_is_zero():
    m, g = _pair()
    c = compare_methods(m, m, g, ("x", "x"), n_resamples=500)
    assert (c.difference.value, c.difference.low, c.difference.high) == (0.0, 0.0, 0.0)
    assert c.p_value == 1.0 and c.sign_flip_share == 0.0
    scaled = compare_methods(m, m * 3 + 1, g, ("x", "x scaled"), n_resamples=500)  # equal up to rounding
    assert max(abs(scaled.difference.low), abs(scaled.difference.high)) < 1e-12


def test_paired_comparison_finds_a_real_difference():
    m_good, g = _pair(seed=5, noise=0.1)
    m_bad = m_good + np.random.default_rng(6).normal(0, 1.0, g.shape)
    c = compare_methods(m_good, m_bad, g, ("good", "bad"), n_resamples=2000, seed=1)
    assert c.difference.value == pytest.approx(matrix_score(m_good, g) - matrix_score(m_bad, g), abs=1e-12)
    assert 0 < c.difference.low < c.difference.value < c.difference.high
    assert c.p_value < 0.01 and c.sign_flip_share < 0.01
    flipped = compare_methods(m_bad, m_good, g, ("bad", "good"), n_resamples=2000, seed=1)
    assert flipped.difference.value == pytest.approx(-c.difference.value, abs=1e-12)
    assert flipped.p_value == pytest.approx(c.p_value)


def test_paired_comparison_of_two_close_methods_is_not_significant():
    m, g = _pair(seed=8, poses=20)
    rng = np.random.default_rng(9)
    a, b = m + rng.normal(0, 0.02, m.shape), m + rng.normal(0, 0.02, m.shape)
    c = compare_methods(a, b, g, n_resamples=2000)
    assert c.difference.low < 0 < c.difference.high
    assert c.p_value > 0.05 and c.sign_flip_share > 0.025


def test_compare_all_pairs_and_reference():
    m, g = _pair()
    mats = {"a": m, "b": m + 0.5 * np.random.default_rng(1).random(m.shape), "c": g}
    assert [(c.a, c.b) for c in compare_all(mats, g, n_resamples=100)] == [("a", "b"), ("a", "c"), ("b", "c")]
    assert [(c.a, c.b) for c in compare_all(mats, g, reference="c", n_resamples=100)] == [("c", "a"), ("c", "b")]
    with pytest.raises(KeyError, match="reference"):
        compare_all(mats, g, reference="nope")


def test_score_method_bundles_everything():
    r = score_method("pose2clip", M_RAW, G_RAW, ["t0", "t1"], n_resamples=200)
    assert r.name == "pose2clip" and r.score.value == pytest.approx(HAND_SCORE)
    np.testing.assert_allclose(r.normalized, normalize_columns(M_RAW))
    np.testing.assert_allclose(r.per_text, HAND_PER_TEXT)
    np.testing.assert_array_equal(r.matrix, M_RAW)


def test_per_text_intervals_match_the_pose_bootstrap_of_each_column():
    from pose2clip.eval.score import per_text_intervals

    m, g = _pair(seed=5, poses=30, texts=3)
    bounds = per_text_intervals(m, g, n_resamples=4000, seed=1)
    assert bounds.shape == (3, 2)
    for t in range(3):
        column = bootstrap_score(m[:, [t]], g[:, [t]], n_resamples=4000, seed=2, method="percentile")
        np.testing.assert_allclose(bounds[t], (column.low, column.high), atol=0.03)
        assert bounds[t, 0] <= per_text_scores(m, g)[t] <= bounds[t, 1]
    np.testing.assert_array_equal(per_text_intervals(g, g, n_resamples=100), np.ones((3, 2)))
