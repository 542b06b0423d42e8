"""Gaussian actor and value critic: separate ELU MLPs over normalised observations."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from grove_rl.ppo.normalizer import RunningNormalizer


def elu_mlp(in_dim: int, widths: Sequence[int], out_dim: int, out_gain: float) -> nn.Sequential:
    """MLP with ELU between layers, orthogonal initialisation and a final layer scaled by ``out_gain``."""
    layers: list[nn.Module] = []
    dims = [in_dim, *widths]
    for a, b in zip(dims[:-1], dims[1:]):
        linear = nn.Linear(a, b)
        nn.init.orthogonal_(linear.weight, gain=2**0.5)
        nn.init.zeros_(linear.bias)
        layers += [linear, nn.ELU()]
    head = nn.Linear(dims[-1], out_dim)
    nn.init.orthogonal_(head.weight, gain=out_gain)
    nn.init.zeros_(head.bias)
    layers.append(head)
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """Policy ``N(mu(obs), exp(log_std))`` with a state-independent standard deviation, and V(obs)."""

    def __init__(self, obs_dim: int, act_dim: int, widths: Sequence[int], init_log_std: float = 0.0) -> None:
        super().__init__()
        self.obs_norm = RunningNormalizer(obs_dim)
        self.actor = elu_mlp(obs_dim, widths, act_dim, out_gain=0.01)
        self.critic = elu_mlp(obs_dim, widths, 1, out_gain=1.0)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(init_log_std)))

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """V(obs), shape (M,)."""
        return self.critic(self.obs_norm(obs)).squeeze(-1)

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        """The action distribution at ``obs``."""
        mean = self.actor(self.obs_norm(obs))
        # No argument validation: its checks read the tensors on the host (a sync per step on CUDA);
        # the standard deviation is exp(.) > 0 by construction.
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean), validate_args=False)

    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """An action for each row of ``obs``: a sample, or the mean when ``deterministic``."""
        dist = self.distribution(obs)
        return dist.mean if deterministic else dist.sample()
