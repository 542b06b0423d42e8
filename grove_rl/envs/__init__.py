"""Batched MuJoCo environments: embodiments, body-state tensors and the vector env.

Building an env with its expert reward by name is :mod:`grove_rl.factory` (it joins envs and rewards).
"""

from grove_rl.envs.batched import BatchedMujocoEnv, RewardFn
from grove_rl.envs.body_state import BodyState
from grove_rl.envs.embodiment import Embodiment
from grove_rl.envs.embodiments import EMBODIMENTS, get_embodiment
from grove_rl.envs.single import SingleMujocoEnv

__all__ = [
    "BodyState", "BatchedMujocoEnv", "RewardFn", "Embodiment", "EMBODIMENTS", "get_embodiment",
    "SingleMujocoEnv",
]
