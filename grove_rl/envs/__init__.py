"""Batched MuJoCo environments: embodiments, body-state tensors, the vector env and a factory."""

from grove_rl.envs.body_state import BodyState
from grove_rl.envs.batched import BatchedMujocoEnv, RewardFn
from grove_rl.envs.embodiment import Embodiment
from grove_rl.envs.embodiments import EMBODIMENTS, get_embodiment
from grove_rl.envs.single import SingleMujocoEnv
from grove_rl.envs.factory import make_env, make_vector_env

__all__ = [
    "BodyState", "BatchedMujocoEnv", "RewardFn", "Embodiment", "EMBODIMENTS", "get_embodiment",
    "SingleMujocoEnv", "make_env", "make_vector_env",
]
