"""A PPO run on the env its config names: the factory builds it, :func:`grove_rl.ppo.train.train` trains on it, and it
is closed at the end (also when the run fails)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from grove_rl.envs.batched import RewardFn
from grove_rl.factory import make_train_env
from grove_rl.ppo.callbacks import TrainCallback
from grove_rl.ppo.config import PPOConfig
from grove_rl.ppo.run_log import check_run_dir
from grove_rl.ppo.train import TrainResult, train


def train_from_config(config: PPOConfig, run_dir: Path, reward_fn: RewardFn | None = None, overwrite: bool = False,
                      callbacks: Sequence[TrainCallback] = ()) -> TrainResult:
    """Train with PPO on ``config``'s env (:func:`grove_rl.factory.make_train_env`) optimising ``reward_fn`` (``None``:
    the task's expert reward); arguments and outputs as :func:`grove_rl.ppo.train.train`. An earlier run in
    ``run_dir`` is refused before the env is built."""
    check_run_dir(run_dir, overwrite)
    env = make_train_env(config, reward_fn)
    try:
        return train(env, config, run_dir, overwrite=overwrite, callbacks=callbacks)
    finally:
        env.close()
