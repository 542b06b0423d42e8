"""What follows a PPO run from outside: :class:`TrainCallback`, told about every environment step and update."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from grove_rl.envs.batched import BatchedMujocoEnv
    from grove_rl.envs.device_env import DeviceBatchedEnv


class TrainCallback(Protocol):
    """Something that follows a run: told about every environment step and every update."""

    def on_step(self, global_step: int, env: BatchedMujocoEnv | DeviceBatchedEnv, done: np.ndarray) -> None:
        """After an environment step (``global_step`` counts it; ``done``, a host array, flags the rows that were
        reset; a ``DeviceBatchedEnv``'s state is torch tensors on its device)."""

    def on_update(self, update: int, global_step: int) -> None:
        """After a PPO update."""

    def close(self) -> None:
        """At the end of the run, also when it failed."""
