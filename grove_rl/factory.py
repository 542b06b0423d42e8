"""Building environments by name: ``make_vector_env("ant", num_envs=64)``, on either physics backend,
``make_device_env`` (MuJoCo Warp, every tensor on the device), and ``make_train_env`` (the one a ``PPOConfig``
names, for :func:`grove_rl.ppo.train.train`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from grove_rl.envs.batched import BatchedMujocoEnv, RewardFn
from grove_rl.envs.embodiment import Embodiment
from grove_rl.envs.embodiments import get_embodiment
from grove_rl.envs.physics import PhysicsBackend
from grove_rl.envs.single import SingleMujocoEnv
from grove_rl.rewards.expert import get_task

if TYPE_CHECKING:
    from grove_rl.envs.device_env import DeviceBatchedEnv
    from grove_rl.ppo.config import PPOConfig


def make_vector_env(
    embodiment: str,
    num_envs: int,
    task: str | None = None,
    reward_fn: RewardFn | None = None,
    max_episode_steps: int | None = None,
    nthread: int | None = None,
    physics: str = "mujoco",
    physics_device: str | None = None,
) -> BatchedMujocoEnv:
    """A batched env of ``embodiment`` whose expert signal is ``task`` (default: the embodiment's).

    ``reward_fn`` is the optimised reward; ``None`` optimises the expert reward itself.
    ``max_episode_steps`` ``None`` keeps the embodiment's ``episode_steps``. ``physics`` is the
    backend (:data:`PHYSICS_BACKENDS`); ``physics_device`` the Warp device of ``"warp"``.
    """
    body = get_embodiment(embodiment)
    expert = get_task(task or body.default_task, embodiment).reward
    backend = make_physics(body, num_envs, physics, physics_device, nthread)
    return BatchedMujocoEnv(
        body, num_envs, reward_fn=reward_fn or expert, expert_fn=expert,
        max_episode_steps=max_episode_steps, nthread=nthread, physics=backend,
    )


def make_device_env(
    embodiment: str,
    num_envs: int,
    task: str | None = None,
    reward_fn: RewardFn | None = None,
    max_episode_steps: int | None = None,
    device: str | None = None,
) -> DeviceBatchedEnv:
    """A device-resident env of ``embodiment`` on MuJoCo Warp (torch tensors on ``device``; the PPO device loop).

    Arguments as :func:`make_vector_env`; ``device`` is the Warp device ("cpu", "cuda", "cuda:N";
    ``None``: CUDA when Warp sees one, else its CPU).
    """
    from grove_rl.envs.device_env import DeviceBatchedEnv

    body = get_embodiment(embodiment)
    expert = get_task(task or body.default_task, embodiment).reward
    physics = make_physics(body, num_envs, "warp", device)
    return DeviceBatchedEnv(body, num_envs, reward_fn=reward_fn or expert, expert_fn=expert,
                            max_episode_steps=max_episode_steps, physics=physics)


def make_train_env(config: PPOConfig, reward_fn: RewardFn | None = None) -> BatchedMujocoEnv | DeviceBatchedEnv:
    """The env ``config`` names for PPO, optimising ``reward_fn`` (``None``: the task's expert reward): with
    ``physics="warp"`` the device loop's :func:`make_device_env` on ``physics_device``, else :func:`make_vector_env`
    on C MuJoCo with ``nthread`` threads. The caller closes it."""
    if config.physics == "warp":
        return make_device_env(config.env, config.num_envs, config.task, reward_fn, config.max_episode_steps,
                               config.physics_device)
    return make_vector_env(config.env, config.num_envs, config.task, reward_fn, config.max_episode_steps,
                           config.nthread)


#: The physics backends: C MuJoCo (``mujoco.rollout`` on CPU threads) and MuJoCo Warp.
PHYSICS_BACKENDS = ("mujoco", "warp")


def make_physics(body: Embodiment, num_envs: int, physics: str = "mujoco", device: str | None = None,
                 nthread: int | None = None) -> PhysicsBackend | None:
    """The physics backend named ``physics`` for ``body`` (``None`` for "mujoco": the env's default).

    ``device`` is the Warp device of "warp" (``None``: CUDA when Warp sees one, else its CPU);
    ``nthread`` applies to "mujoco" only.
    """
    if physics not in PHYSICS_BACKENDS:
        raise ValueError(f"unknown physics backend {physics!r}; choose one of {list(PHYSICS_BACKENDS)}")
    if physics == "mujoco":
        if device is not None:
            raise ValueError(f"physics device {device!r} given for the 'mujoco' backend, which runs on CPU threads; "
                             "a device applies to physics 'warp'")
        return None
    if nthread is not None:
        raise ValueError("nthread applies to the 'mujoco' physics backend, not to 'warp'")
    from grove_rl.envs.warp_physics import WarpPhysics, default_device

    return WarpPhysics(body.build_model()[0], num_envs, body.frame_skip, device=device or default_device(),
                       name=body.name)


def make_env(embodiment: str, task: str | None = None, max_episode_steps: int | None = None) -> SingleMujocoEnv:
    """One environment of ``embodiment`` with the plain ``gymnasium.Env`` API (no autoreset)."""
    return SingleMujocoEnv(make_vector_env(embodiment, 1, task, max_episode_steps=max_episode_steps, nthread=0))
