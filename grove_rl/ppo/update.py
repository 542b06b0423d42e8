"""One PPO update of a collected rollout: observation statistics, behaviour policy, GAE, the epochs of minibatch
steps and rl_games' adaptive learning rate."""

from __future__ import annotations

import torch

from grove_rl.ppo.agent import ActorCritic
from grove_rl.ppo.config import PPOConfig
from grove_rl.ppo.losses import (
    clip_fraction,
    clipped_policy_loss,
    gae,
    gaussian_kl,
    mean_entropy,
    normalize_advantages,
    value_loss,
)
from grove_rl.ppo.rollout import Rollout

#: The figures of an update, each the mean over its minibatch steps.
UPDATE_FIGURES = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction")


def ppo_update(agent: ActorCritic, optimizer: torch.optim.Optimizer, rollout: Rollout, config: PPOConfig,
               generator: torch.Generator) -> dict[str, float]:
    """Merge the rollout's observation statistics, recompute the behaviour policy and values with them, run
    ``update_epochs`` epochs of ``num_minibatches`` steps; returns the :data:`UPDATE_FIGURES`."""
    T, N = rollout.rewards.shape
    agent.obs_norm.update(rollout.obs)
    flat_obs = rollout.obs.reshape(T * N, -1)
    flat_actions = rollout.actions.reshape(T * N, -1)
    with torch.no_grad():
        dist = agent.distribution(flat_obs)
        old_mu, old_std = dist.mean, dist.stddev
        old_logprob = dist.log_prob(flat_actions).sum(-1)
        values = agent.value(flat_obs).reshape(T, N)
        next_value = agent.value(rollout.next_obs)
    advantages = gae(rollout.rewards, values, rollout.dones, next_value, rollout.next_done,
                     config.gamma, config.gae_lambda).reshape(-1)
    returns = advantages + values.reshape(-1)

    batch = T * N
    minibatch = batch // config.num_minibatches
    # Figures summed in float64 on the policy's device (the same sums as Python floats; read once at the end).
    sums = torch.zeros(len(UPDATE_FIGURES), dtype=torch.float64, device=flat_obs.device)
    count = 0
    for _ in range(config.update_epochs):
        order = torch.randperm(batch, generator=generator, device=generator.device)
        epoch_kl = torch.zeros((), dtype=torch.float64, device=flat_obs.device)
        for start in range(0, batch, minibatch):
            idx = order[start : start + minibatch]
            dist = agent.distribution(flat_obs[idx])
            ratio = (dist.log_prob(flat_actions[idx]).sum(-1) - old_logprob[idx]).exp()
            policy_loss = clipped_policy_loss(normalize_advantages(advantages[idx]), ratio, config.clip_coef)
            critic_loss = value_loss(agent.value(flat_obs[idx]), returns[idx])
            entropy = mean_entropy(dist)
            loss = policy_loss + config.value_coef * critic_loss - config.entropy_coef * entropy
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_([*agent.actor.parameters(), agent.log_std], config.max_grad_norm)
            torch.nn.utils.clip_grad_norm_(agent.critic.parameters(), config.max_grad_norm)
            optimizer.step()

            with torch.no_grad():
                kl = gaussian_kl(old_mu[idx], old_std[idx], dist.mean, dist.stddev).double()
                epoch_kl += kl / config.num_minibatches
                sums += torch.stack([policy_loss.double(), critic_loss.double(), entropy.double(), kl,
                                     clip_fraction(ratio, config.clip_coef).double()])
            count += 1
        adapt_learning_rate(optimizer, float(epoch_kl), config)  # the one host read per epoch
    return {key: value / count for key, value in zip(UPDATE_FIGURES, sums.tolist())}


def adapt_learning_rate(optimizer: torch.optim.Optimizer, kl: float, config: PPOConfig) -> None:
    """rl_games' rule, once per epoch on its mean KL: /1.5 above 2 x threshold, x1.5 below threshold / 2, kept in
    [``min_learning_rate``, ``max_learning_rate``]."""
    for group in optimizer.param_groups:
        if kl > 2.0 * config.kl_threshold:
            group["lr"] = max(group["lr"] / 1.5, config.min_learning_rate)
        elif kl < config.kl_threshold / 2.0:
            group["lr"] = min(group["lr"] * 1.5, config.max_learning_rate)
