"""The device loop (grove_rl.envs.device_env, PPO's device path) against the numpy env, on Warp's CPU device.

``DeviceBatchedEnv`` and ``BatchedMujocoEnv`` over ``WarpPhysics`` run the same kernels from the same
states, so their steps agree to float32 rounding; what the device env must add is the same episode
rules in torch and no host round trip per step, checked here by counting every host read a step could
make. Kernels come from Warp's disk cache (``tests/test_grove_warp.py`` says what a cold cache costs).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from grove_rl.envs.embodiments import get_embodiment
from grove_rl.envs.warp_physics import warp_available
from grove_rl.factory import make_device_env, make_physics, make_vector_env
from grove_rl.ppo.config import PPOConfig

pytestmark = pytest.mark.skipif(not warp_available(), reason="mujoco_warp is not installed (pip install '.[warp]')")
EMBODIMENTS = ["cartpole", *(pytest.param(name, marks=pytest.mark.heavy)
                             for name in ("ant", "humanoid15", "humanoid15_held", "anymal_c"))]


def _twins(name: str, num_envs: int, max_episode_steps: int | None = None, seed: int = 0):
    """A device env and a numpy env over Warp, both reset, then put in the same states (the device env's)."""
    device_env = make_device_env(name, num_envs, max_episode_steps=max_episode_steps, device="cpu")
    numpy_env = make_vector_env(name, num_envs, max_episode_steps=max_episode_steps, physics="warp",
                                physics_device="cpu")
    device_env.reset(seed=seed)
    numpy_env.reset(seed=seed)
    qpos, qvel = device_env.qpos.double().numpy().copy(), device_env.qvel.double().numpy().copy()
    rows = np.arange(num_envs)
    for env in (device_env, numpy_env):  # the same host path into both: identical device states
        env.physics.set_rows(rows, qpos, qvel)
    return device_env, numpy_env


def _close(*envs) -> None:
    for env in envs:
        env.close()


@pytest.mark.parametrize("name", EMBODIMENTS)
def test_steps_from_the_same_states_match_the_numpy_env(name):
    """Body state, reward, expert reward, observation and flags of three steps, for every embodiment."""
    num_envs = 8
    device_env, numpy_env = _twins(name, num_envs)
    np.testing.assert_allclose(device_env.observe().numpy(), numpy_env.observe(), atol=1e-6)
    rng = np.random.default_rng(1)
    for _ in range(3):
        actions = rng.uniform(-1.2, 1.2, (num_envs, device_env.model.nu)).astype(np.float32)  # some clipped
        obs_d, reward_d, term_d, trunc_d, info_d = device_env.step(torch.from_numpy(actions))
        obs_n, reward_n, term_n, trunc_n, info_n = numpy_env.step(actions.astype(np.float64))
        np.testing.assert_allclose(reward_d.numpy(), reward_n, atol=1e-5, rtol=1e-5)
        np.testing.assert_allclose(info_d["expert_reward"].numpy(), info_n["expert_reward"], atol=1e-5, rtol=1e-5)
        np.testing.assert_array_equal(term_d.numpy(), term_n)
        np.testing.assert_array_equal(trunc_d.numpy(), trunc_n)
        kept = ~term_n  # the rows not reset (a reset row starts from its own env's random state)
        state_d, state_n = device_env.body_state(), numpy_env.body_state()
        for field in ("pos", "quat", "lin_vel", "ang_vel", "qpos", "qvel"):
            torch.testing.assert_close(getattr(state_d, field)[kept], getattr(state_n, field)[kept], atol=1e-5,
                                       rtol=1e-5, msg=lambda m, f=field: f"{name} {f}: {m}")
        np.testing.assert_allclose(obs_d.numpy()[kept], obs_n[kept], atol=1e-5, rtol=1e-5)
        if term_n.any():
            break
    assert obs_d.dtype == torch.float32 and obs_d.device == device_env.device
    _close(device_env, numpy_env)


def test_autoresets_end_the_same_episodes_with_the_same_final_obs_and_episode_info():
    """Falls and truncations (10 steps) from the same states: the same rows end at the same step with the
    same final observation, return, expert return and length; a row is compared until its first reset."""
    num_envs, limit = 16, 10
    device_env, numpy_env = _twins("cartpole", num_envs, max_episode_steps=limit)
    rng = np.random.default_rng(2)
    gain = np.where(np.arange(num_envs) < num_envs // 2, 0.0, 1.0)[:, None]  # half the rows stay up: truncated
    compared = np.ones(num_envs, dtype=bool)
    ended = {"terminated": 0, "truncated": 0}
    for step in range(limit + 2):
        actions = (gain * rng.uniform(-1, 1, (num_envs, 1))).astype(np.float32)
        obs_d, reward_d, term_d, trunc_d, info_d = device_env.step(torch.from_numpy(actions))
        obs_n, reward_n, term_n, trunc_n, info_n = numpy_env.step(actions.astype(np.float64))
        rows = compared
        np.testing.assert_array_equal(term_d.numpy()[rows], term_n[rows])
        np.testing.assert_array_equal(trunc_d.numpy()[rows], trunc_n[rows])
        np.testing.assert_allclose(reward_d.numpy()[rows], reward_n[rows], atol=1e-5)
        done = (term_n | trunc_n) & rows
        np.testing.assert_array_equal(info_d["_final_obs"].numpy()[rows], (term_n | trunc_n)[rows])
        np.testing.assert_allclose(obs_d.numpy()[rows & ~done], obs_n[rows & ~done], atol=1e-5)
        if done.any():
            np.testing.assert_allclose(info_d["final_obs"].numpy()[done], info_n["final_obs"][done], atol=1e-5)
            for key in ("r", "expert", "l"):
                np.testing.assert_allclose(info_d["episode"][key].numpy()[done], info_n["episode"][key][done],
                                           rtol=1e-5, err_msg=key)
            assert info_d["_episode"].numpy()[done].all()
            assert (info_d["final_obs"].numpy()[~info_d["_final_obs"].numpy()] == 0).all()
            # the new episode's first observation is a fresh reset state (cart-pole: qpos noise 0.01)
            assert np.abs(obs_d.numpy()[done][:, :2]).max() <= 0.01 + 1e-7
            ended["terminated"] += int((term_n & done).sum())
            ended["truncated"] += int((trunc_n & done).sum())
            assert (info_n["episode"]["l"][trunc_n & done] == limit).all()
        compared &= ~done
    assert ended["terminated"] >= 4 and ended["truncated"] >= 4, ended
    # the reset rows' counters restarted: the step counter of a row reset at step k is steps - k
    assert device_env._steps.max() < limit
    _close(device_env, numpy_env)


def test_reset_distribution_matches_the_numpy_env_and_a_seed_repeats_it():
    num_envs = 2048
    device_env = make_device_env("cartpole", num_envs, device="cpu")
    numpy_env = make_vector_env("cartpole", num_envs, nthread=0)
    obs_d, _ = device_env.reset(seed=7)
    obs_n, _ = numpy_env.reset(seed=7)
    noise = get_embodiment("cartpole").reset_qpos_noise
    for obs in (obs_d.numpy(), obs_n):
        qpos, qvel = obs[:, :2], obs[:, 2:]
        assert np.abs(qpos).max() <= noise * (1 + 1e-6)
        assert np.abs(qpos.std(0) / (noise / math.sqrt(3)) - 1).max() < 0.08  # uniform(-noise, noise)
        assert np.abs(qvel.std(0) / noise - 1).max() < 0.08  # normal(0, noise)
        assert np.abs(qpos.mean(0)).max() < 4 * noise / math.sqrt(3 * num_envs)
    again, _ = device_env.reset(seed=7)
    other, _ = device_env.reset(seed=8)
    torch.testing.assert_close(again, obs_d, rtol=0, atol=0)
    assert not torch.equal(other, obs_d)
    _close(device_env, numpy_env)


def test_masked_resets_equal_host_resets_and_normalise_quaternions():
    """set_rows_masked on device tensors puts the same states as set_rows (ant: a free root whose
    quaternion is given unnormalised), leaves the other rows alone, and forward_pending evaluates them;
    three resets of other rows between steps: plain launches, then the captured graph, then its replay."""
    body = get_embodiment("ant")
    host, device = (make_physics(body, 6, "warp", "cpu") for _ in range(2))
    model, rng = host.model, np.random.default_rng(3)
    qpos = np.tile(model.qpos0, (6, 1)) + rng.uniform(-0.1, 0.1, (6, model.nq))
    qpos[:, 3:7] *= 2.5  # not unit quaternions
    qvel = rng.normal(0, 0.1, (6, model.nv))
    for physics in (host, device):
        physics.set_rows(np.arange(6), qpos, qvel)
    for rows in ([1, 4], [0], [2, 3, 5]):
        ctrl = rng.uniform(-1, 1, (6, model.nu))
        host.step(ctrl)
        device.step(ctrl)
        mask = torch.zeros(6, dtype=torch.bool)
        mask[rows] = True
        new_qpos = np.tile(model.qpos0, (6, 1)) + rng.uniform(-0.1, 0.1, (6, model.nq))
        new_qpos[:, 3:7] *= 0.4
        new_qvel = rng.normal(0, 0.1, (6, model.nv))
        before = device.physics_state.copy(), device.sensordata.copy()
        host.set_rows(np.array(rows), new_qpos[rows], new_qvel[rows])
        device.set_rows_masked(mask, torch.from_numpy(new_qpos).float(), torch.from_numpy(new_qvel).float())
        device.forward_pending()
        np.testing.assert_allclose(device.physics_state, host.physics_state, atol=1e-5)
        np.testing.assert_allclose(device.sensordata, host.sensordata, atol=1e-5)
        others = ~mask.numpy()
        np.testing.assert_array_equal(device.physics_state[others], before[0][others])
        np.testing.assert_array_equal(device.sensordata[others], before[1][others])
        np.testing.assert_allclose(np.linalg.norm(device.qpos[rows, 3:7], axis=1), 1.0, atol=1e-6)
    with pytest.raises(ValueError, match=r"set_rows_masked: qpos must be a torch.float32 tensor of shape \(6, 15\)"):
        device.set_rows_masked(mask, torch.zeros(6, 15, dtype=torch.float64), torch.zeros(6, 14))
    _close(host, device)


class _HostReads:
    """Counts every way a step could read device data on the host: WarpPhysics' host views and host
    step/reset, tensor to number/numpy/host conversions and truth tests (each a device sync on CUDA)."""

    TENSOR_METHODS = ("item", "tolist", "numpy", "cpu", "__bool__", "__float__", "__int__", "__array__")

    def __init__(self, monkeypatch) -> None:
        import warp as wp

        from grove_rl.envs import warp_physics

        self.counts: dict[str, int] = {}
        self.active = False
        targets = [(torch.Tensor, name) for name in self.TENSOR_METHODS]
        targets += [(torch, "from_numpy"), (warp_physics._HostView, "get"), (warp_physics.WarpPhysics, "step"),
                    (warp_physics.WarpPhysics, "set_rows"), (wp.array, "numpy"), (wp.array, "assign"),
                    (warp_physics.WarpPhysics, "step_device")]
        for owner, name in targets:
            monkeypatch.setattr(owner, name, self._counting(f"{getattr(owner, '__name__', owner)}.{name}",
                                                            getattr(owner, name)))

    def _counting(self, label: str, function):
        def counted(*args, **kwargs):
            if self.active:
                self.counts[label] = self.counts.get(label, 0) + 1
            return function(*args, **kwargs)

        return counted

    def reads(self) -> dict[str, int]:
        return {label: n for label, n in self.counts.items() if not label.endswith("step_device")}


def test_the_device_rollout_makes_no_host_read(monkeypatch):
    """PPO's device collection, with resets as on CUDA (no check whether a row ended), over steps with
    falls and truncations: the physics is stepped every step and nothing is read on the host.
    The same counters see the numpy env's host reads (the instrument can fail)."""
    from grove_rl.ppo.agent import ActorCritic
    from grove_rl.ppo.rollout_device import DeviceCollector

    config = PPOConfig(env="cartpole", num_envs=8, num_steps=24, max_episode_steps=10, physics="warp",
                       physics_device="cpu", progress_bar=False)
    env = make_device_env("cartpole", 8, max_episode_steps=10, device="cpu")
    env.skip_idle_resets = False  # the CUDA configuration
    agent = ActorCritic(env.single_observation_space.shape[0], 1, (16,))
    obs, _ = env.reset(seed=0)
    counter = _HostReads(monkeypatch)
    counter.active = True
    collector = DeviceCollector(env, config)
    rollout, _ = collector.collect(agent, obs, torch.zeros(8))
    counter.active = False
    assert counter.counts.get("WarpPhysics.step_device") == 24
    assert counter.reads() == {}, counter.reads()
    episodes = collector.figures()["episodes"]
    assert episodes >= 8  # falls and 10-step truncations happened inside the counted steps
    assert rollout.obs.shape == (24, 8, 4) and rollout.dones.sum() >= 8
    env.skip_idle_resets = True  # the CPU device's check whether a row ended: a truth test, seen
    counter.active = True
    env.step(torch.zeros(8, 1))
    counter.active = False
    assert counter.reads() == {"Tensor.__bool__": 1}
    env.close()

    numpy_env = make_vector_env("cartpole", 8, physics="warp", physics_device="cpu")
    numpy_env.reset(seed=0)
    counter.active = True
    numpy_env.step(np.zeros((8, 1)))
    counter.active = False
    assert counter.reads().get("_HostView.get", 0) >= 1 and counter.reads().get("WarpPhysics.step") == 1
    numpy_env.close()


def test_device_env_errors():
    env = make_device_env("cartpole", 4, device="cpu")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must be a tensor of shape \(4, 1\), got ndarray"):
        env.step(np.zeros((4, 1)))
    with pytest.raises(ValueError, match=r"actions must be a tensor of shape \(4, 1\), got \(3, 1\)"):
        env.step(torch.zeros(3, 1))
    env._tensors.overflow[2] = 1  # as MuJoCo Warp flags a world that ran out of constraint rows
    env.step(torch.zeros(4, 1))
    overflowed = r"cartpole: MuJoCo Warp ran out of room .* in 1 of 4 worlds \(first \[2\]\)"
    with pytest.raises(RuntimeError, match=overflowed):
        env.check_overflow()
    env.close()
    from grove_rl.envs.device_env import DeviceBatchedEnv

    with pytest.raises(ValueError, match="frame_skip"):
        DeviceBatchedEnv(get_embodiment("cartpole"), 3, env.reward_fn, physics=make_physics(
            get_embodiment("cartpole"), 4, "warp", "cpu"))


def test_device_ppo_is_seeded(tmp_path):
    """Two device-loop runs with one seed log the same figures."""
    from grove_rl.runs.train import train_from_config

    config = PPOConfig(env="cartpole", total_steps=512, num_envs=8, num_steps=32, seed=4, progress_bar=False,
                       physics="warp", physics_device="cpu")
    runs = [train_from_config(config, tmp_path / str(i)).history for i in range(2)]
    volatile = ("wall_s", "steps_per_s")
    strip = [[{k: v for k, v in row.items() if k not in volatile} for row in run] for run in runs]
    assert strip[0] == strip[1] and len(strip[0]) == 2
    assert strip[0][0]["episodes"] > 0 and strip[0][0]["episode_length"] > 1


@pytest.mark.heavy
def test_ppo_learns_to_keep_the_cartpole_upright_on_the_device_loop(tmp_path):
    """tests/test_grove_ppo.py's cart-pole learning test, on the device loop (Warp's CPU device): 13 s here
    with torch on one thread at load 2, 114 s with its two threads at load 5."""
    from grove_rl.runs.train import train_from_config

    config = PPOConfig(env="cartpole", total_steps=40_960, num_envs=16, num_steps=64, seed=1, progress_bar=False,
                       physics="warp", physics_device="cpu")
    result = train_from_config(config, tmp_path)
    returns = [row["episode_expert_return"] for row in result.history if row["episodes"]]
    assert np.mean(returns[:2]) < 100  # the untrained policy drops the pole quickly
    assert result.final_expert_return > 250  # out of 300
    assert result.reward_distance < 0.6
