"""A single environment with the plain ``gymnasium.Env`` API, over a batched env of size one.

Used where gymnasium expects one environment: its env checker, its ``SyncVectorEnv`` (the
naive baseline of ``benchmarks/bench_envs.py``) and rendering a rollout.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from grove_rl.envs.batched import BatchedMujocoEnv


class SingleMujocoEnv(gymnasium.Env):
    """One environment; ``step`` does not reset, as gymnasium's single-env API requires."""

    metadata = {"render_modes": []}

    def __init__(self, batched: BatchedMujocoEnv) -> None:
        if batched.num_envs != 1:
            raise ValueError(f"SingleMujocoEnv wraps a batched env of one, got num_envs={batched.num_envs}")
        self.batched = batched
        self.observation_space = batched.single_observation_space
        self.action_space = batched.single_action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Reset; ``seed`` makes the following episodes repeatable."""
        super().reset(seed=seed)
        obs, info = self.batched.reset(seed=seed)
        return obs[0], info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """One control step; ``info["expert_reward"]`` holds the task's expert reward."""
        reward, expert, terminated, truncated = self.batched.advance(np.asarray(action)[None])
        obs = self.batched.observe()[0]
        return obs, float(reward[0]), bool(terminated[0]), bool(truncated[0]), {"expert_reward": float(expert[0])}

    def close(self) -> None:
        """Release the batched env."""
        self.batched.close()
