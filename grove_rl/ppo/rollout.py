"""What a rollout collector is and gives the PPO update: the buffer, the reward terms' means, the logged figures.

A collector runs ``num_steps`` steps of every env with the current policy and keeps the buffer
(:class:`Rollout`) on the env's device; :func:`grove_rl.ppo.train.collector_for` picks it by the env:
:class:`grove_rl.ppo.rollout_host.HostCollector` for a :class:`grove_rl.envs.batched.BatchedMujocoEnv`
(numpy arrays, CPU tensors) and :class:`grove_rl.ppo.rollout_device.DeviceCollector` for a
:class:`grove_rl.envs.device_env.DeviceBatchedEnv` (the device loop: torch tensors, no host copy per step).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import torch

from grove_rl.envs.batched import RewardFn
from grove_rl.ppo.agent import ActorCritic
from grove_rl.ppo.callbacks import TrainCallback


@dataclass
class Rollout:
    """A ``(T, N)`` rollout: observations, actions, rewards (truncations bootstrapped), the flags that ``obs[t]``
    starts an episode, and the observation and flag after the last step."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    dones: torch.Tensor
    next_obs: torch.Tensor
    next_done: torch.Tensor


@dataclass
class TermMeans:
    """The mean of each reward term (the hook's ``last_terms``) over a rollout's steps; a term absent or NaN at some
    steps is averaged over the steps that have it, one never seen is NaN."""

    reward_fn: RewardFn
    sums: dict[str, list[float]] = field(default_factory=dict)

    def add(self) -> None:
        """Take the terms of the step just evaluated."""
        for name, value in getattr(self.reward_fn, "last_terms", {}).items():
            if not math.isnan(value):
                self.sums.setdefault(name, []).append(value)

    def means(self) -> dict[str, float]:
        """The reward's fixed ``term_names`` (NaN where unseen) and every term seen, averaged."""
        terms = {name: math.nan for name in getattr(self.reward_fn, "term_names", ())}
        terms.update({name: float(np.mean(values)) for name, values in self.sums.items()})
        return terms


class Collector(Protocol):
    """Collects rollouts of one env for PPO (the module docstring)."""

    device: torch.device

    def reset(self, seed: int) -> torch.Tensor:
        """Reset the env under ``seed``; its first observations as a tensor on :attr:`device`."""

    def collect(self, agent: ActorCritic, next_obs: torch.Tensor, next_done: torch.Tensor, global_step: int = 0,
                callbacks: Sequence[TrainCallback] = ()) -> tuple[Rollout, dict[str, float]]:
        """``num_steps`` steps of every env from ``next_obs``; the rollout and its reward terms' means."""

    def figures(self) -> dict[str, float]:
        """The last rollout's logged figures: reward and expert reward per step, ended episodes and their mean return,
        expert return and length (NaN when none ended). Read after the update (on a device: the one host read)."""

