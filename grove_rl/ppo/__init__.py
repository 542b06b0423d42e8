"""PPO for the batched MuJoCo envs: config, actor-critic, observation normaliser, rollouts per env kind, losses and
GAE, the update, and the training loop (handed its env)."""

from grove_rl.ppo.agent import ActorCritic
from grove_rl.ppo.config import PPOConfig
from grove_rl.ppo.train import TrainResult, train

__all__ = ["ActorCritic", "PPOConfig", "TrainResult", "train"]
