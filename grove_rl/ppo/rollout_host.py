"""Rollouts of the C-MuJoCo batched env (:class:`grove_rl.envs.batched.BatchedMujocoEnv`): numpy arrays from the env,
CPU tensors in the buffer, the logged figures summed as Python floats on the way."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from grove_rl.envs.batched import BatchedMujocoEnv
from grove_rl.ppo.agent import ActorCritic
from grove_rl.ppo.callbacks import TrainCallback
from grove_rl.ppo.config import PPOConfig
from grove_rl.ppo.rollout import Rollout, TermMeans


class HostCollector:
    """Collects ``config.num_steps``-step rollouts of a :class:`BatchedMujocoEnv` on the CPU (a ``Collector``)."""

    def __init__(self, env: BatchedMujocoEnv, config: PPOConfig) -> None:
        self.env, self.num_steps, self.gamma = env, config.num_steps, config.gamma
        self.device = torch.device("cpu")
        self._figures: dict[str, float] = {}

    def reset(self, seed: int) -> torch.Tensor:
        """Reset the env under ``seed``; its observations as a CPU tensor."""
        obs, _ = self.env.reset(seed=seed)
        return torch.from_numpy(obs)

    def collect(self, agent: ActorCritic, next_obs: torch.Tensor, next_done: torch.Tensor, global_step: int = 0,
                callbacks: Sequence[TrainCallback] = ()) -> tuple[Rollout, dict[str, float]]:
        """Run ``num_steps`` steps of every env with the current policy; the rollout and its reward terms' means."""
        env, T, N = self.env, self.num_steps, self.env.num_envs
        obs = torch.zeros((T, N) + next_obs.shape[1:])
        actions = torch.zeros((T, N, env.single_action_space.shape[0]))
        rewards, dones = torch.zeros((T, N)), torch.zeros((T, N))
        reward_sum = expert_sum = 0.0
        episodes: dict[str, list[float]] = {"return": [], "expert": [], "length": []}
        terms = TermMeans(env.reward_fn)
        for t in range(T):
            obs[t], dones[t] = next_obs, next_done
            with torch.no_grad():
                actions[t] = agent.act(next_obs)
            o, r, terminated, truncated, info = env.step(actions[t].numpy())
            terms.add()
            for callback in callbacks:
                callback.on_step(global_step + (t + 1) * N, env, terminated | truncated)
            reward = torch.from_numpy(r).float()
            reward_sum += float(reward.mean())
            if truncated.any():  # bootstrap truncated episodes from their final observation
                with torch.no_grad():
                    final_value = agent.value(torch.from_numpy(info["final_obs"]))
                reward = reward + self.gamma * final_value * torch.from_numpy(truncated).float()
            rewards[t] = reward
            expert_sum += float(np.mean(info["expert_reward"]))
            if "episode" in info:
                ended = info["_episode"]
                episodes["return"] += info["episode"]["r"][ended].tolist()
                episodes["expert"] += info["episode"]["expert"][ended].tolist()
                episodes["length"] += info["episode"]["l"][ended].tolist()
            next_obs = torch.from_numpy(o)
            next_done = torch.from_numpy(terminated | truncated).float()
        self._figures = {
            "reward_per_step": reward_sum / T, "expert_reward_per_step": expert_sum / T,
            "episodes": len(episodes["expert"]), "episode_return": _mean(episodes["return"]),
            "episode_expert_return": _mean(episodes["expert"]), "episode_length": _mean(episodes["length"]),
        }
        return Rollout(obs, actions, rewards, dones, next_obs, next_done), terms.means()

    def figures(self) -> dict[str, float]:
        """The last rollout's logged figures (``Collector.figures``)."""
        return self._figures


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else math.nan
