"""Rollouts of the MuJoCo Warp device loop (:class:`grove_rl.envs.device_env.DeviceBatchedEnv`): every tensor stays
on the env's device, no host copy per step; the logged figures are summed on the device and read once, after the
update."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch

from grove_rl.ppo.agent import ActorCritic
from grove_rl.ppo.callbacks import TrainCallback
from grove_rl.ppo.config import PPOConfig
from grove_rl.ppo.rollout import Rollout, TermMeans

if TYPE_CHECKING:
    from grove_rl.envs.device_env import DeviceBatchedEnv

#: The figures a device rollout sums, in the order of its figure tensor.
DEVICE_FIGURES = ("reward_sum", "expert_sum", "episodes", "return_sum", "expert_return_sum", "length_sum")


class DeviceCollector:
    """Collects ``config.num_steps``-step rollouts of a :class:`DeviceBatchedEnv` on its device (a ``Collector``).

    Callbacks, where given, get ``done`` as a host array (one copy per step).
    """

    def __init__(self, env: DeviceBatchedEnv, config: PPOConfig) -> None:
        self.env, self.num_steps, self.gamma = env, config.num_steps, config.gamma
        self.device = env.device
        self.sums: torch.Tensor | None = None
        """the last rollout's :data:`DEVICE_FIGURES`, float64 on the device (reward and expert reward: sums over steps
        of the batch mean; the ended episodes' count and sums of return, expert return and length)"""

    def reset(self, seed: int) -> torch.Tensor:
        """Reset the env under ``seed``; its observations, on the device."""
        obs, _ = self.env.reset(seed=seed)
        return obs

    def collect(self, agent: ActorCritic, next_obs: torch.Tensor, next_done: torch.Tensor, global_step: int = 0,
                callbacks: Sequence[TrainCallback] = ()) -> tuple[Rollout, dict[str, float]]:
        """Run ``num_steps`` steps of every env with the current policy; the rollout and its reward terms' means."""
        env, T, N, device = self.env, self.num_steps, self.env.num_envs, self.device
        obs = torch.zeros((T, N) + next_obs.shape[1:], device=device)
        actions = torch.zeros((T, N, env.single_action_space.shape[0]), device=device)
        rewards, dones = torch.zeros((T, N), device=device), torch.zeros((T, N), device=device)
        sums = torch.zeros(len(DEVICE_FIGURES), dtype=torch.float64, device=device)
        terms = TermMeans(env.reward_fn)
        for t in range(T):
            obs[t], dones[t] = next_obs, next_done
            with torch.no_grad():
                actions[t] = agent.act(next_obs)
                o, r, terminated, truncated, info = env.step(actions[t])
                terms.add()
                done = terminated | truncated
                if callbacks:
                    done_host = done.cpu().numpy()
                    for callback in callbacks:
                        callback.on_step(global_step + (t + 1) * N, env, done_host)
                # truncated episodes bootstrap from their final observation (valued in every row: no sync)
                rewards[t] = torch.where(truncated, r + self.gamma * agent.value(info["final_obs"]), r)
                ended, episode = info["_episode"], info["episode"]
                sums += torch.stack([r.double().mean(), info["expert_reward"].double().mean(), ended.double().sum(),
                                     episode["r"].sum(), episode["expert"].sum(), episode["l"].double().sum()])
            next_obs, next_done = o, done.float()
        self.sums = sums
        return Rollout(obs, actions, rewards, dones, next_obs, next_done), terms.means()

    def figures(self) -> dict[str, float]:
        """The last rollout's logged figures (``Collector.figures``): the one host read of the sums, after the env's
        MuJoCo Warp overflow flags are checked (they raise as on the host path)."""
        self.env.check_overflow()
        values = dict(zip(DEVICE_FIGURES, self.sums.tolist()))
        count = values["episodes"]
        mean = (lambda key: values[key] / count) if count else (lambda key: math.nan)
        steps = self.num_steps
        return {"reward_per_step": values["reward_sum"] / steps, "expert_reward_per_step": values["expert_sum"] / steps,
                "episodes": int(count), "episode_return": mean("return_sum"),
                "episode_expert_return": mean("expert_return_sum"), "episode_length": mean("length_sum")}
