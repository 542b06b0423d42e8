"""Expert rewards and quaternion helpers, on hand-made and simulated states."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from grove_rl.envs.body_state import BodyState, quat_axis, quat_to_matrix, rotate_to_local
from grove_rl.factory import make_vector_env
from grove_rl.rewards import EXPERT_TASKS, get_task
from grove_rl.rewards.expert import bow, jump_up, keep_upright, run_forward, torso_pitch, walk_sideways

torch.set_num_threads(1)


def _state(names: tuple[str, ...], n: int = 1) -> BodyState:
    b = len(names)
    quat = torch.zeros(n, b, 4)
    quat[..., 0] = 1.0
    return BodyState(names, torch.zeros(n, b, 3), quat, torch.zeros(n, b, 3), torch.zeros(n, b, 3),
                     torch.zeros(n, 7), torch.zeros(n, 6))


def _quat_about_y(angle: float) -> torch.Tensor:
    return torch.tensor([math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0])


def test_quat_to_matrix_matches_mujoco():
    rng = np.random.default_rng(0)
    quats = rng.normal(size=(20, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    ours = quat_to_matrix(torch.from_numpy(quats)).numpy()
    for q, mat in zip(quats, ours):
        expected = np.zeros(9)
        mujoco.mju_quat2Mat(expected, q)
        np.testing.assert_allclose(mat, expected.reshape(3, 3), atol=1e-12)
    for which in range(3):
        np.testing.assert_allclose(quat_axis(torch.from_numpy(quats), which).numpy(), ours[..., which], atol=1e-12)
    vec = torch.from_numpy(rng.normal(size=(20, 3)))
    local = rotate_to_local(torch.from_numpy(quats), vec)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", ours, local.numpy()), vec.numpy(), atol=1e-12)


def test_keep_upright_is_the_cosine_of_the_pole_tilt():
    state = _state(("cart", "pole"), n=3)
    for row, angle in enumerate((0.0, 0.3, math.pi / 2)):
        state.quat[row, 1] = _quat_about_y(angle)
    np.testing.assert_allclose(keep_upright(state, torch.zeros(3, 1)).numpy(), [1.0, math.cos(0.3), 0.0], atol=1e-6)


def test_velocity_and_height_rewards_read_the_right_axes():
    ant = _state(("torso", "aux_1"))
    ant.lin_vel[0, 0] = torch.tensor([1.5, -2.0, 0.3])
    assert float(run_forward(ant, torch.zeros(1, 8))) == pytest.approx(1.5)
    anymal = _state(("base", "LF_HIP"))
    anymal.lin_vel[0, 0] = torch.tensor([0.2, 0.7, 0.0])
    anymal.pos[0, 0, 2] = 0.62
    assert float(walk_sideways(anymal, torch.zeros(1, 12))) == pytest.approx(0.7)
    assert float(jump_up(anymal, torch.zeros(1, 12))) == pytest.approx(0.62)


def _humanoid_bow_states(abdomen_pitch_deg: list[float], lift: float = 0.0) -> BodyState:
    env = make_vector_env("humanoid15", len(abdomen_pitch_deg))
    adr = env.model.joint("abdomen_y").qposadr[0]
    for row, angle in enumerate(abdomen_pitch_deg):
        qpos = env.model.qpos0.copy()
        qpos[adr] = math.radians(angle)
        qpos[2] += lift
        env.set_state(row, qpos)
    return env.body_state()


def test_bow_rewards_a_right_angle_forward_bend_with_feet_planted():
    state = _humanoid_bow_states([90.0, 0.0, -30.0, 60.0])
    pitch = torso_pitch(state).numpy()
    np.testing.assert_allclose(pitch, np.radians([90.0, 0.0, -30.0, 60.0]), atol=1e-4)
    reward = bow(state, torch.zeros(4, 26)).numpy()
    assert reward[0] > 0.99
    assert reward[1] < 0.01 and reward[2] < 0.01  # upright, or leaning back
    assert reward[1] < reward[3] < reward[0]
    lifted = bow(_humanoid_bow_states([90.0], lift=0.1), torch.zeros(1, 26))
    assert float(lifted) < 0.05  # feet off the ground


def test_every_task_names_a_registered_embodiment_with_valid_references():
    from grove_rl.envs import EMBODIMENTS

    for task in EXPERT_TASKS.values():
        assert task.embodiment in EMBODIMENTS
        assert task.reward_high > task.reward_low
    for body in EMBODIMENTS.values():
        assert get_task(body.default_task, body.name).embodiment == body.name
    with pytest.raises(KeyError, match="unknown expert task"):
        get_task("fly")


def test_walk_forward_is_the_humanoid_v5_torso_forward_velocity():
    task = get_task("walk_forward", "humanoid_v5")
    env = make_vector_env("humanoid_v5", 2)
    for row, vx in enumerate((0.7, -0.3)):
        qvel = np.zeros(env.model.nv)
        qvel[0] = vx  # the free root's world x velocity: the torso is the root
        env.set_state(row, env.model.qpos0, qvel)
    np.testing.assert_allclose(task.reward(env.body_state(), torch.zeros(2, 17)).numpy(), [0.7, -0.3], atol=1e-6)


def test_return_references_follow_the_episode_length():
    from grove_rl.envs.embodiments import ANYMAL_STAND_HEIGHT

    assert get_task("run_forward").return_bounds(300) == (0.0, 600.0)
    assert get_task("run_forward").return_bounds(150) == (0.0, 300.0)
    assert get_task("jump_up").return_bounds(150) == pytest.approx((150 * ANYMAL_STAND_HEIGHT, 150 * (ANYMAL_STAND_HEIGHT + 0.3)))
    for task in EXPERT_TASKS.values():
        low, high = task.return_bounds(150)
        assert (2 * low, 2 * high) == pytest.approx(task.return_bounds(300))
    with pytest.raises(ValueError, match="episode_steps must be >= 1"):
        get_task("bow").return_bounds(0)
