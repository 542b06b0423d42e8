"""The batched env's cheap paths read the same as the plain ones: deferred body state, float32 actions,
the truncation bound, the non-finite-state guard and the in-place sensor view of ``MujocoPhysics``."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest
import torch

from grove_rl.envs import EMBODIMENTS
from grove_rl.envs.batched import BatchedMujocoEnv
from grove_rl.envs.body_state import BodyState
from grove_rl.envs.physics import MujocoPhysics
from grove_rl.factory import make_vector_env
from grove_rl.rewards.expert import keep_upright

torch.set_num_threads(1)
TENSOR_FIELDS = ("pos", "quat", "lin_vel", "ang_vel", "qpos", "qvel")


def _eager_fields(env: BatchedMujocoEnv) -> dict[str, np.ndarray]:
    """Every field as BodyState's eager construction held it: float32 copies of the physics' arrays now."""
    arrays = env._body_arrays()
    sources = {"pos": arrays.pos, "quat": arrays.quat, "lin_vel": arrays.lin_vel, "ang_vel": arrays.ang_vel,
               "qpos": env.qpos, "qvel": env.qvel}
    return {name: np.array(source, dtype=np.float32) for name, source in sources.items()}


def test_deferred_body_state_is_the_step_it_was_taken_at_whenever_it_is_read():
    env = make_vector_env("ant", 3)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    env.step(rng.uniform(-1, 1, (3, 8)).astype(np.float32))
    expected = _eager_fields(env)
    state = env.body_state()
    early = state.quat  # one field read now, the others after later steps overwrote the physics' buffers
    for _ in range(3):
        env.step(rng.uniform(-1, 1, (3, 8)).astype(np.float32))
    env.physics.set_rows(np.arange(3), np.tile(env._init_qpos, (3, 1)), np.zeros((3, env.model.nv)))
    assert not np.array_equal(_eager_fields(env)["pos"], expected["pos"])  # the env did move on
    for name in TENSOR_FIELDS:
        value = getattr(state, name)
        assert value.dtype == torch.float32 and value.is_contiguous(), name
        np.testing.assert_array_equal(value.numpy(), expected[name], err_msg=name)
        assert getattr(state, name) is value  # made once, then kept
    assert early is state.quat
    env.close()


def test_deferred_body_state_is_a_dataclass_like_the_eager_one():
    env = make_vector_env("cartpole", 2)
    env.reset(seed=1)
    state = env.body_state()
    assert dataclasses.is_dataclass(state) and [f.name for f in dataclasses.fields(state)] == \
        ["body_names", *TENSOR_FIELDS]
    eager = BodyState(state.body_names, *(getattr(state, name).clone() for name in TENSOR_FIELDS))
    rotated = dataclasses.replace(env.body_state(), quat=torch.zeros(2, 2, 4))
    assert type(rotated) is BodyState and torch.equal(rotated.quat, torch.zeros(2, 2, 4))
    assert torch.equal(rotated.pos, eager.pos) and torch.equal(rotated.qvel, eager.qvel)
    assert torch.equal(state.axis("pole", 2), eager.axis("pole", 2)) and state.index("pole") == 1
    with pytest.raises(AttributeError, match="no attribute 'velocity'"):
        state.velocity
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.pos = torch.zeros(1)
    unpickled = pickle.loads(pickle.dumps(env.body_state()))
    assert all(torch.equal(getattr(unpickled, name), getattr(eager, name)) for name in TENSOR_FIELDS)
    env.close()


def test_float32_and_float64_actions_step_alike_and_are_clipped():
    envs = [make_vector_env("cartpole", 4) for _ in range(3)]
    for env in envs:
        env.reset(seed=2)
    rng = np.random.default_rng(2)
    seen: list[torch.Tensor] = []
    for env in envs:
        env.reward_fn = env.expert_fn = lambda state, action: (seen.append(action), keep_upright(state, action))[1]
    for _ in range(30):
        actions = rng.uniform(-3, 3, (4, 1)).astype(np.float32)
        out = [envs[0].step(actions), envs[1].step(actions.astype(np.float64)),
               envs[2].step(np.clip(actions, -1, 1).tolist())]
        for other in out[1:]:
            for a, b in zip(out[0][:4], other[:4]):
                np.testing.assert_array_equal(a, b)
        assert all(torch.equal(seen[-3], action) and action.dtype == torch.float32 for action in seen[-2:])
        assert torch.equal(seen[-3], torch.from_numpy(np.clip(actions, -1, 1)))
    for env in envs:
        env.close()


def test_truncation_counts_each_episode_from_its_own_reset():
    env = make_vector_env("cartpole", 3, max_episode_steps=6)
    env.reset(seed=0)
    truncations, terminations, lengths = [], [], []
    for step in range(1, 13):
        if step == 2:
            env.set_state(0, np.array([0.0, 0.5]))  # tipped: row 0 falls on step 2 and starts again
        _, _, terminated, truncated, info = env.step(np.zeros((3, 1), np.float32))
        truncations.append(truncated)
        terminations.append(terminated)
        lengths.append(info["episode"]["l"] if "episode" in info else np.zeros(3, int))
    terminations, truncations, lengths = np.array(terminations), np.array(truncations), np.array(lengths)
    assert np.flatnonzero(terminations[:, 0]).tolist() == [1] and not terminations[:, 1:].any()  # step 2
    assert np.flatnonzero(truncations[:, 0]).tolist() == [7]  # step 8 = 2 + 6
    assert np.flatnonzero(truncations[:, 1]).tolist() == [5, 11] == np.flatnonzero(truncations[:, 2]).tolist()
    assert lengths[1].tolist() == [2, 0, 0] and lengths[5].tolist() == [0, 6, 6] and lengths[7].tolist() == [6, 0, 0]
    env.close()


class _PoisonedPhysics(MujocoPhysics):
    """MujocoPhysics whose row 1 turns non-finite after its second step (MuJoCo itself resets such rows)."""

    steps = 0

    def step(self, ctrl: np.ndarray) -> None:
        super().step(ctrl)
        self.steps += 1
        if self.steps == 2:
            self._state[1, -1] = np.nan


def test_a_non_finite_state_terminates_its_row_with_reward_zero():
    body = EMBODIMENTS["cartpole"]
    env = BatchedMujocoEnv(body, 3, keep_upright, physics=_PoisonedPhysics(body.build_model()[0], 3, body.frame_skip))
    env.reset(seed=0)
    env.step(np.zeros((3, 1)))
    _, reward, terminated, _, info = env.step(np.zeros((3, 1)))
    assert terminated.tolist() == [False, True, False] and reward[1] == 0.0 and reward[0] > 0.9
    assert info["expert_reward"][1] == 0.0 and info["episode"]["l"][1] == 2
    assert np.isfinite(env.physics_state).all()  # the row was reset
    env.close()


def test_mujoco_physics_sensors_are_the_last_substep_and_reset_rows_are_evaluated():
    body = EMBODIMENTS["humanoid15"]
    model = body.build_model()[0]
    physics = MujocoPhysics(model, 2, body.frame_skip, nthread=0)
    physics.set_rows(np.arange(2), np.tile(model.qpos0, (2, 1)), np.zeros((2, model.nv)))
    at_rest = physics.sensordata.copy()  # forward-evaluated on this read
    physics.step(np.zeros((2, model.nu)))
    stepped = physics.sensordata.copy()
    assert not np.array_equal(stepped, at_rest)
    np.testing.assert_array_equal(stepped, physics._traj_sensor[:, -1])
    physics.set_rows(np.array([0]), model.qpos0[None], np.zeros((1, model.nv)))
    np.testing.assert_array_equal(physics.sensordata[0], at_rest[0])  # the reset row, evaluated when read
    np.testing.assert_array_equal(physics.sensordata[1], stepped[1])  # the other row untouched
    physics.close()
