"""PPO arguments, CleanRL style: one dataclass, one docstring line per field."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

from tyro.conf import arg


@dataclass
class PPOConfig:
    """Arguments of one PPO run; ``None`` fields take the embodiment's default."""

    env: str = "ant"
    """embodiment name (``grove envs`` lists them; ``grove_rl.envs.EMBODIMENTS``)"""
    task: str | None = None
    """expert task logged as the evaluation signal (None: the embodiment's default task)"""
    reward: str = "expert"
    """the optimised reward: 'expert' (the task's expert reward), 'grove' (w_V R_V + w_L R_L), 'semantic' (R_V alone) or
    'llm' (R_L alone); the last three are built from the reward flags (``grove_rl.rewards.options``)"""
    total_steps: int = 1_000_000
    """environment steps to collect over the whole run (summed over environments)"""
    num_envs: int = 64
    """parallel environments"""
    num_steps: int = 32
    """steps per environment per rollout; a rollout batch is ``num_envs * num_steps``"""
    seed: int = 0
    """seed of the environments, the policy's initialisation and its sampling"""
    learning_rate: Annotated[float | None, arg(aliases=("--lr",))] = None
    """initial Adam learning rate (None: 3e-4 for Ant/ANYmal/cart-pole, 5e-4 for the humanoid)"""
    policy_widths: tuple[int, ...] | None = None
    """hidden widths of the ELU MLPs (None: [256, 128, 64] for Ant/ANYmal, [400, 200, 100] for the humanoid)"""
    gamma: float = 0.99
    """discount factor"""
    gae_lambda: float = 0.95
    """lambda of generalised advantage estimation"""
    clip_coef: float = 0.2
    """PPO's ratio clipping range"""
    update_epochs: int = 5
    """passes over each rollout batch"""
    num_minibatches: int = 4
    """minibatches per pass"""
    kl_threshold: float = 0.008
    """target KL of the adaptive learning rate, checked after every epoch on the epoch's mean KL(old || new):
    /1.5 above twice this, x1.5 below half of it"""
    min_learning_rate: float = 1e-6
    """lower bound of the adaptive learning rate"""
    max_learning_rate: float = 1e-2
    """upper bound of the adaptive learning rate"""
    value_coef: float = 1.0
    """weight of the value loss"""
    entropy_coef: float = 0.0
    """weight of the entropy bonus"""
    max_grad_norm: float = 1.0
    """gradient norm clip, applied to the actor and the critic separately"""
    init_log_std: float = 0.0
    """initial log standard deviation of the Gaussian policy"""
    max_episode_steps: int | None = None
    """episode length before truncation"""
    nthread: int | None = None
    """MuJoCo rollout threads of --physics mujoco (None: one per core)"""
    physics: Literal["mujoco", "warp"] = "mujoco"
    """physics backend: 'mujoco' (C MuJoCo, mujoco.rollout on CPU threads) or 'warp' (MuJoCo Warp on --physics-device,
    and the whole loop with it: env, policy and PPO update on that device; needs pip install '.[warp]';
    docs/grove_rl.md, "Physics backends")"""
    physics_device: str | None = None
    """Warp device of --physics warp, where the policy and update run too: 'cpu', 'cuda' or 'cuda:N' (None: cuda when
    Warp sees one, else cpu)"""
    checkpoint_every: int = 50
    """save the policy every this many updates (and at the end)"""
    progress_bar: Annotated[bool, arg(name="progress")] = True
    """show a tqdm progress bar"""

    def __post_init__(self) -> None:
        for name in ("total_steps", "num_envs", "num_steps", "update_epochs", "num_minibatches", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"PPOConfig.{name} must be >= 1, got {getattr(self, name)}")
        if (self.num_envs * self.num_steps) % self.num_minibatches:
            raise ValueError(
                f"num_envs * num_steps ({self.num_envs * self.num_steps}) must divide into "
                f"num_minibatches ({self.num_minibatches})"
            )
        if self.physics not in ("mujoco", "warp"):
            raise ValueError(f"PPOConfig.physics must be 'mujoco' or 'warp', got {self.physics!r}")
        if self.physics == "mujoco" and self.physics_device is not None:
            raise ValueError(f"PPOConfig.physics_device ({self.physics_device!r}) applies to physics 'warp' only")
        if self.physics == "warp" and self.nthread is not None:
            raise ValueError("PPOConfig.nthread applies to physics 'mujoco' only")
        if self.policy_widths is not None:
            self.policy_widths = tuple(int(w) for w in self.policy_widths)
