"""PPO: normaliser, GAE and losses, checkpoints, the env handed to train(), and learning cart-pole with the expert
reward."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from grove_rl.envs.batched import BatchedMujocoEnv
from grove_rl.envs.embodiments import get_embodiment
from grove_rl.factory import make_train_env, make_vector_env
from grove_rl.ppo import ActorCritic, PPOConfig, train
from grove_rl.ppo.checkpoint import load_policy, save_policy
from grove_rl.ppo.losses import (
    clip_fraction,
    clipped_policy_loss,
    gae,
    gaussian_kl,
    mean_entropy,
    normalize_advantages,
    value_loss,
)
from grove_rl.ppo.metrics import reward_distance
from grove_rl.ppo.normalizer import RunningNormalizer
from grove_rl.runs.train import train_from_config

torch.set_num_threads(1)


def test_running_normalizer_matches_the_statistics_of_all_batches():
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, size=(n, 4)) for n in (5, 50, 7)]
    norm = RunningNormalizer(4)
    for batch in batches:
        norm.update(torch.from_numpy(batch))
    everything = np.concatenate(batches)
    np.testing.assert_allclose(norm.mean.numpy(), everything.mean(0), rtol=1e-6)
    np.testing.assert_allclose(norm.var.numpy(), everything.var(0), rtol=1e-6)
    out = norm(torch.from_numpy(everything).float())
    np.testing.assert_allclose(out.mean(0).numpy(), 0.0, atol=1e-5)


def test_gae_matches_a_hand_computation():
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.5], [1.0], [1.5]])
    dones = torch.tensor([[0.0], [0.0], [1.0]])  # obs[2] starts a new episode
    next_value, next_done = torch.tensor([2.0]), torch.tensor([0.0])
    gamma, lam = 0.9, 0.8
    adv = gae(rewards, values, dones, next_value, next_done, gamma, lam)
    d2 = 3.0 + gamma * 2.0 - 1.5
    d1 = 2.0 - 1.0  # obs[2] is a new episode: no bootstrap across the boundary
    d0 = 1.0 + gamma * 1.0 - 0.5
    expected = [d0 + gamma * lam * d1, d1, d2]
    np.testing.assert_allclose(adv.squeeze(1).numpy(), expected, rtol=1e-6)


def test_the_losses_match_hand_computations():
    adv, ratio = torch.tensor([1.0, -2.0, 0.5]), torch.tensor([1.5, 0.5, 1.0])
    # clip 0.2: A=1 r=1.5 -> max(-1.5, -1.2) = -1.2; A=-2 r=0.5 -> max(1.0, 1.6) = 1.6; A=0.5 r=1 -> -0.5
    assert float(clipped_policy_loss(adv, ratio, 0.2)) == pytest.approx((-1.2 + 1.6 - 0.5) / 3)
    assert float(clip_fraction(ratio, 0.2)) == pytest.approx(2 / 3)
    assert float(value_loss(torch.tensor([1.0, 3.0]), torch.tensor([2.0, 1.0]))) == pytest.approx(0.5 * (1 + 4) / 2)
    normed = normalize_advantages(torch.tensor([1.0, 2.0, 6.0]))
    assert float(normed.mean()) == pytest.approx(0.0, abs=1e-6) and float(normed.std()) == pytest.approx(1.0, rel=1e-6)
    mu, std = torch.tensor([[0.0, 1.0], [2.0, -1.0]]), torch.tensor([[1.0, 0.5], [2.0, 1.0]])
    per_dim = 0.5 * torch.log(2 * math.pi * math.e * std**2)  # a Gaussian's entropy
    Normal = torch.distributions.Normal
    assert float(mean_entropy(Normal(mu, std))) == pytest.approx(float(per_dim.sum(-1).mean()))
    mu2, std2 = mu + 0.3, std * 1.7
    expected_kl = torch.distributions.kl_divergence(Normal(mu, std), Normal(mu2, std2))
    assert float(gaussian_kl(mu, std, mu2, std2)) == pytest.approx(float(expected_kl.sum(-1).mean()), rel=1e-6)
    assert float(gaussian_kl(mu, std, mu, std)) == pytest.approx(0.0, abs=1e-7)


def test_train_runs_on_the_env_it_is_handed_and_leaves_it_open(tmp_path):
    """The env handed in is trained on (the same log as the env the config names) and stays the caller's."""
    config = PPOConfig(env="cartpole", total_steps=128, num_envs=4, num_steps=16, seed=3, progress_bar=False)
    env = make_train_env(config)
    handed = train(env, config, tmp_path / "handed").history
    env.step(np.zeros((4, 1)))  # not closed by train()
    env.close()
    named = train_from_config(config, tmp_path / "named").history
    volatile = ("wall_s", "steps_per_s")
    assert [{k: v for k, v in row.items() if k not in volatile} for row in handed] == \
        [{k: v for k, v in row.items() if k not in volatile} for row in named]
    assert len(handed) == 2


def test_train_refuses_an_env_its_config_does_not_describe(tmp_path):
    env = make_vector_env("cartpole", 4, nthread=0)
    base = PPOConfig(env="cartpole", total_steps=128, num_envs=4, num_steps=32, progress_bar=False)
    for change, message in [({"num_envs": 8}, r"num_envs=4 \(the config says 8\)"),
                            ({"env": "ant"}, r"env='cartpole' \(the config says 'ant'\)"),
                            ({"physics": "warp"}, r"physics='mujoco' \(the config says 'warp'\)")]:
        config = replace(base, **change)
        with pytest.raises(ValueError, match=message):
            train(env, config, tmp_path / "run")
    env.close()
    # built without the task's expert reward, the env would log another signal than the config's task
    alive = BatchedMujocoEnv(get_embodiment("cartpole"), 4, reward_fn=lambda state, action: torch.ones(4), nthread=0)
    with pytest.raises(ValueError, match="expert reward is not task 'keep_upright'"):
        train(alive, base, tmp_path / "run")
    alive.close()
    assert not (tmp_path / "run").exists()  # refused before anything was written


def test_checkpoint_round_trip_and_errors(tmp_path):
    torch.manual_seed(0)
    agent = ActorCritic(5, 2, (16, 8))
    agent.obs_norm.update(torch.randn(100, 5) * 3 + 1)
    save_policy(tmp_path / "policy", agent, PPOConfig(env="cartpole"), 5, 2, (16, 8), "keep_upright", 123)
    loaded, meta = load_policy(tmp_path / "policy")
    obs = torch.randn(7, 5)
    torch.testing.assert_close(loaded.act(obs, deterministic=True), agent.act(obs, deterministic=True))
    assert meta["global_step"] == 123 and meta["env"] == "cartpole"
    config = json.loads((tmp_path / "policy" / "config.json").read_text())
    del config["obs_dim"]
    (tmp_path / "policy" / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match=r"config.json: missing fields \['obs_dim'\]"):
        load_policy(tmp_path / "policy")
    with pytest.raises(FileNotFoundError, match="checkpoint file missing"):
        load_policy(tmp_path)


def test_policy_checkpoints_refuse_absurd_widths_pickles_and_integer_weights(tmp_path):
    from pose2clip.formats.safetensors_io import save_tensors

    agent = ActorCritic(5, 2, (16, 8))
    policy = tmp_path / "policy"
    save_policy(policy, agent, PPOConfig(env="cartpole"), 5, 2, (16, 8), "keep_upright", 1)
    good = json.loads((policy / "config.json").read_text())
    (policy / "config.json").write_text(json.dumps(good | {"policy_widths": [10**9, 10**9]}))
    with pytest.raises(ValueError, match=r"tensor .*expected shape \(1000000000, 5\)"):
        load_policy(policy)  # refused from the header: nothing of 10^18 weights is allocated
    (policy / "config.json").write_text(json.dumps(good | {"policy_widths": [True]}))
    with pytest.raises(ValueError, match="policy_widths.*positive integers"):
        load_policy(policy)
    (policy / "config.json").write_text(json.dumps(good))
    save_tensors(policy / "model.safetensors", {k: v.to(torch.int64) for k, v in agent.state_dict().items()})
    with pytest.raises(ValueError, match="floating-point dtype"):
        load_policy(policy)
    torch.save(agent.state_dict(), policy / "model.safetensors")  # a pickle under the safetensors name
    with pytest.raises(ValueError, match="refusing to load a pickle"):
        load_policy(policy)


def test_config_rejects_bad_sizes():
    with pytest.raises(ValueError, match="num_envs"):
        PPOConfig(num_envs=0)
    with pytest.raises(ValueError, match="num_minibatches"):
        PPOConfig(num_envs=3, num_steps=5, num_minibatches=4)


@pytest.mark.heavy
def test_ppo_learns_to_keep_the_cartpole_upright(tmp_path):
    """A learning test: the expert return of 300 steps upright is reached on a small budget."""
    config = PPOConfig(env="cartpole", total_steps=40_960, num_envs=16, num_steps=64, seed=1, progress_bar=False)
    env = make_train_env(config)
    result = train(env, config, tmp_path)
    env.close()
    returns = [row["episode_expert_return"] for row in result.history if row["episodes"]]
    assert np.mean(returns[:2]) < 100  # the untrained policy drops the pole quickly
    assert result.final_expert_return > 250  # out of 300
    assert result.reward_distance < 0.6
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["reward_distance"] == pytest.approx(result.reward_distance)
    assert (tmp_path / "curve.png").read_bytes()[:4] == b"\x89PNG"
    header = (tmp_path / "progress.csv").read_text().splitlines()[0]
    assert "episode_expert_return" in header and "approx_kl" in header
    assert any((tmp_path / "tb").iterdir())
    loaded, meta = load_policy(tmp_path / "policy")
    assert meta["global_step"] == result.global_step


def test_a_custom_reward_hook_is_optimised_while_the_expert_is_logged(tmp_path):
    calls = []

    def alive_bonus(state, action):
        calls.append(state.pos.shape)
        return torch.ones(state.pos.shape[0])

    config = PPOConfig(env="cartpole", total_steps=1024, num_envs=8, num_steps=64, progress_bar=False, reward="alive")
    result = train_from_config(config, tmp_path, reward_fn=alive_bonus)
    assert calls and calls[0] == (8, 2, 3)
    row = result.history[-1]
    assert row["reward_per_step"] == pytest.approx(1.0)
    assert row["expert_reward_per_step"] < 1.0 and not math.isnan(row["expert_reward_per_step"])


@pytest.mark.heavy
def test_ppo_makes_the_ant_run_forward(tmp_path):
    config = PPOConfig(env="ant", total_steps=100_000, seed=0, progress_bar=False)
    result = train_from_config(config, tmp_path)
    returns = [row["episode_expert_return"] for row in result.history if row["episodes"]]
    assert result.final_expert_return > np.mean(returns[:3]) + 15.0


def test_a_training_run_is_repeatable_under_its_seed(tmp_path):
    def run(name: str, seed: int) -> list[tuple[float, float]]:
        config = PPOConfig(env="cartpole", total_steps=1024, num_envs=8, num_steps=64, seed=seed, progress_bar=False)
        history = train_from_config(config, tmp_path / name).history
        return [(row["policy_loss"], row["expert_reward_per_step"]) for row in history]

    first = run("a", 5)
    assert run("b", 5) == first
    assert run("c", 6) != first


def test_the_episode_length_in_use_sets_the_reward_distance_references(tmp_path):
    """150-step episodes: the expert returns are normalised by 150 steps' worth, not 300."""
    config = PPOConfig(env="cartpole", total_steps=1024, num_envs=8, num_steps=64, seed=2, progress_bar=False,
                       max_episode_steps=150)
    result = train_from_config(config, tmp_path / "short")
    summary = json.loads((tmp_path / "short" / "summary.json").read_text())
    assert (summary["max_episode_steps"], summary["return_low"], summary["return_high"]) == (150, 0.0, 150.0)
    curve = [(row["global_step"], row["episode_expert_return"]) for row in result.history if row["episodes"]]
    steps, returns = zip(*curve)
    assert result.reward_distance == pytest.approx(reward_distance(steps, returns, 1024, 0.0, 150.0))
    assert result.reward_distance != pytest.approx(reward_distance(steps, returns, 1024, 0.0, 300.0))
    _, meta = load_policy(tmp_path / "short" / "policy")
    assert meta["ppo"]["max_episode_steps"] == 150  # what ``grove play`` replays by default
    # Left unset, the episode length is the embodiment's, and the run records it.
    default = PPOConfig(env="cartpole", total_steps=512, num_envs=8, num_steps=64, progress_bar=False)
    assert default.max_episode_steps is None
    train_from_config(default, tmp_path / "default")
    summary = json.loads((tmp_path / "default" / "summary.json").read_text())
    assert (summary["max_episode_steps"], summary["return_high"]) == (300, 300.0)
    assert json.loads((tmp_path / "default" / "config.json").read_text())["max_episode_steps"] == 300
