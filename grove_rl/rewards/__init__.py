"""Reward functions computed batched from the body-state tensors."""

from grove_rl.rewards.expert import EXPERT_TASKS, ExpertTask, get_task

__all__ = ["EXPERT_TASKS", "ExpertTask", "get_task"]
