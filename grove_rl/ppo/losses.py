"""PPO's pieces as small functions of tensors: GAE, the clipped objective, the value loss, the entropy and the KL.

Each is what one minibatch step of :func:`grove_rl.ppo.update.ppo_update` computes, in the same
operations (the seeded logs depend on their order).
"""

from __future__ import annotations

import torch
from torch.distributions import Normal


def gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, next_value: torch.Tensor,
        next_done: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
    """Generalised advantage estimates of a ``(T, N)`` rollout; ``dones[t]`` flags that ``obs[t]`` starts a new
    episode, ``next_value``/``next_done`` are those of the observation after the last step."""
    steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    last = torch.zeros_like(next_value)
    for t in reversed(range(steps)):
        not_done = 1.0 - (next_done if t == steps - 1 else dones[t + 1])
        following = next_value if t == steps - 1 else values[t + 1]
        delta = rewards[t] + gamma * following * not_done - values[t]
        last = delta + gamma * lam * not_done * last
        advantages[t] = last
    return advantages


def normalize_advantages(advantages: torch.Tensor) -> torch.Tensor:
    """Advantages scaled to zero mean and unit standard deviation (per minibatch)."""
    return (advantages - advantages.mean()) / (advantages.std() + 1e-8)


def clipped_policy_loss(advantages: torch.Tensor, ratio: torch.Tensor, clip_coef: float) -> torch.Tensor:
    """PPO's clipped surrogate objective, as a loss: the mean of max(-A r, -A clip(r, 1 - c, 1 + c))."""
    return torch.max(-advantages * ratio, -advantages * ratio.clamp(1 - clip_coef, 1 + clip_coef)).mean()


def value_loss(values: torch.Tensor, returns: torch.Tensor) -> torch.Tensor:
    """Half the mean squared error of the critic's values against the returns (unclipped)."""
    return 0.5 * ((values - returns) ** 2).mean()


def mean_entropy(dist: Normal) -> torch.Tensor:
    """The mean over the batch of a diagonal Gaussian policy's entropy (summed over action dimensions)."""
    return dist.entropy().sum(-1).mean()


def clip_fraction(ratio: torch.Tensor, clip_coef: float) -> torch.Tensor:
    """The fraction of samples whose probability ratio lies outside [1 - c, 1 + c]."""
    return ((ratio - 1.0).abs() > clip_coef).float().mean()


def gaussian_kl(mu_old: torch.Tensor, std_old: torch.Tensor, mu: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of KL(old || new) between diagonal Gaussians (summed over action dimensions)."""
    kl = torch.log(std / std_old) + (std_old**2 + (mu_old - mu) ** 2) / (2.0 * std**2) - 0.5
    return kl.sum(-1).mean()
