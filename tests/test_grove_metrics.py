"""Reward distance and the training-curve PNG."""

from __future__ import annotations

import math

import pytest

from grove_rl.ppo.metrics import normalise_returns, plot_training_curve, reward_distance


def test_reward_distance_is_zero_for_expert_from_the_start_and_one_for_never():
    steps = [100, 200, 300, 400]
    assert reward_distance(steps, [300, 300, 300, 300], 400, low=0, high=300) == pytest.approx(0.0)
    assert reward_distance(steps, [0, -5, 0, 0], 400, low=0, high=300) == pytest.approx(1.0)


def test_reward_distance_of_a_linear_ramp_is_one_half():
    steps = [0, 250, 500, 750, 1000]
    returns = [0.0, 25.0, 50.0, 75.0, 100.0]
    assert reward_distance(steps, returns, 1000, low=0, high=100) == pytest.approx(0.5)


def test_faster_learning_has_a_smaller_reward_distance():
    steps = list(range(100, 1001, 100))
    fast = [min(100.0, 40.0 * i) for i in range(1, 11)]
    slow = [min(100.0, 12.0 * i) for i in range(1, 11)]
    assert reward_distance(steps, fast, 1000, 0, 100) < reward_distance(steps, slow, 1000, 0, 100)


def test_reward_distance_edge_cases():
    assert math.isnan(reward_distance([], [], 100, 0, 1))
    with pytest.raises(ValueError, match="differ in length"):
        reward_distance([1, 2], [1.0], 100, 0, 1)
    with pytest.raises(ValueError, match="high return reference"):
        normalise_returns([1.0], 5.0, 5.0)


def test_training_curve_is_a_png(tmp_path):
    path = tmp_path / "curve.png"
    plot_training_curve(path, [1, 2, 3], [0.0, 5.0, 9.0], 0.0, 10.0, title="test")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
