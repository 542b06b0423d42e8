"""Expert rewards of the paper's benchmark tasks, computed batched from ``BodyState``.

Each task is an evaluation signal logged during any training, whatever reward is optimised,
and can itself be optimised (``--reward expert``). ``reward_low`` / ``reward_high`` are the
per-step expert rewards whose sums over a whole episode, ``ExpertTask.return_bounds(steps)``
for the episode length in use, map to 0 and 1 in the normalised curve of the reward distance
(see ``grove_rl.ppo.metrics``); they are fixed references, not fitted to any run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from grove_rl.envs.batched import RewardFn
from grove_rl.envs.body_state import BodyState, quat_rotate
from grove_rl.envs.embodiments import ANYMAL_STAND_HEIGHT
from pose2clip.humanoid.body import HEAD_SPHERE_CENTRE, HEAD_SPHERE_RADIUS


@dataclass(frozen=True)
class ExpertTask:
    """A benchmark task: its reward and the per-step references that normalise its episode return.

    Attributes:
        name, embodiment, description: registry key, the embodiment it is for, what it asks.
        reward: the expert reward per step, batched.
        reward_low, reward_high: expert rewards per step that, held for a whole episode, give
            the returns mapped to 0 and 1 (see ``return_bounds``).
    """

    name: str
    embodiment: str
    description: str
    reward: RewardFn
    reward_low: float
    reward_high: float

    def return_bounds(self, episode_steps: int) -> tuple[float, float]:
        """Episode returns ``(low, high)`` mapped to 0 and 1, for episodes of ``episode_steps`` steps."""
        if episode_steps < 1:
            raise ValueError(f"episode_steps must be >= 1, got {episode_steps}")
        return episode_steps * self.reward_low, episode_steps * self.reward_high


def run_forward(state: BodyState, action: torch.Tensor) -> torch.Tensor:
    """Ant "running forward", humanoid_v5 "walking forward": world x velocity of the torso, m/s."""
    return state.lin_vel[:, state.index("torso"), 0]


def keep_upright(state: BodyState, action: torch.Tensor) -> torch.Tensor:
    """Cart-pole "keep upright": cosine of the pole's tilt from vertical (1 = upright)."""
    return state.axis("pole", 2)[:, 2]


def walk_sideways(state: BodyState, action: torch.Tensor) -> torch.Tensor:
    """ANYmal "walk sideways": world y velocity of the base (towards the robot's left at yaw 0), m/s."""
    return state.lin_vel[:, state.index("base"), 1]


def jump_up(state: BodyState, action: torch.Tensor) -> torch.Tensor:
    """ANYmal "jump up": height of the base above the ground, m."""
    return state.pos[:, state.index("base"), 2]


#: Feet higher than this above their height at rest (m) count as lifted in the bow reward.
FOOT_LIFT_SCALE = 0.05
FOOT_REST_HEIGHT = 0.085
BOW_TOLERANCE = math.pi / 8


def torso_pitch(state: BodyState) -> torch.Tensor:
    """Forward pitch (rad) of the humanoid's torso: 0 upright, pi/2 horizontal facing down.

    Measured as the angle of the torso's up axis from vertical, signed positive towards the
    pelvis's horizontal forward direction.
    """
    up = state.axis("torso", 2)
    forward = state.axis("pelvis", 0)[:, :2]
    forward = forward / forward.norm(dim=1, keepdim=True).clamp_min(1e-6)
    lean = (up[:, :2] * forward).sum(dim=1)
    return torch.atan2(lean, up[:, 2])


def bow(state: BodyState, action: torch.Tensor) -> torch.Tensor:
    """Humanoid "bow at a right angle": torso pitch near 90 degrees with both feet planted.

    ``exp(-((pitch - pi/2) / (pi/8))^2)`` times, per foot, ``exp(-(lift / 0.05)^2)`` where lift
    is the foot frame's height above its rest height (0.085 m), clamped at zero; in [0, 1].
    """
    pitch_term = torch.exp(-(((torso_pitch(state) - math.pi / 2) / BOW_TOLERANCE) ** 2))
    lift = (state.pos[:, [state.index("right_foot"), state.index("left_foot")], 2] - FOOT_REST_HEIGHT).clamp_min(0.0)
    feet_term = torch.exp(-((lift / FOOT_LIFT_SCALE) ** 2)).prod(dim=1)
    return pitch_term * feet_term


def crown_height(state: BodyState) -> torch.Tensor:
    """Height (N,) of the top of the humanoid's head: the head sphere's centre height plus its radius
    (:data:`pose2clip.humanoid.body.HEAD_SPHERE_CENTRE`, ``HEAD_SPHERE_RADIUS``)."""
    head = state.index("head")
    centre = state.pos[:, head, 2] + quat_rotate(state.quat[:, head], HEAD_SPHERE_CENTRE)[:, 2]
    return centre + HEAD_SPHERE_RADIUS


def arms_raised(state: BodyState, action: torch.Tensor) -> torch.Tensor:
    """Humanoid "raise both arms above the head": the share of the two wrists above the crown.

    Per step 0, 0.5 or 1: how many of the hand frames' origins (the wrists) are higher than the
    top of the head (:func:`crown_height`), out of two.
    """
    hands = [state.index("right_hand"), state.index("left_hand")]
    return (state.pos[:, hands, 2] > crown_height(state)[:, None]).float().mean(dim=1)


EXPERT_TASKS: dict[str, ExpertTask] = {
    task.name: task
    for task in (
        ExpertTask("run_forward", "ant", "running forward", run_forward, reward_low=0.0, reward_high=2.0),
        ExpertTask("keep_upright", "cartpole", "keep the pole upright", keep_upright, reward_low=0.0, reward_high=1.0),
        ExpertTask("walk_sideways", "anymal_c", "walk sideways", walk_sideways, reward_low=0.0, reward_high=1.0),
        ExpertTask("jump_up", "anymal_c", "jump up", jump_up,
                   reward_low=ANYMAL_STAND_HEIGHT, reward_high=ANYMAL_STAND_HEIGHT + 0.3),
        ExpertTask("walk_forward", "humanoid_v5", "walk forward", run_forward, reward_low=0.0, reward_high=1.0),
        ExpertTask("bow", "humanoid15", "bow at a right angle", bow, reward_low=0.0, reward_high=1.0),
        ExpertTask("arms_raised", "humanoid15_held", "raise both arms above the head", arms_raised,
                   reward_low=0.0, reward_high=1.0),
    )
}


def get_task(name: str, embodiment: str | None = None) -> ExpertTask:
    """The expert task ``name``; checks it belongs to ``embodiment`` when one is given."""
    if name not in EXPERT_TASKS:
        raise KeyError(f"unknown expert task {name!r}; choose one of {sorted(EXPERT_TASKS)}")
    task = EXPERT_TASKS[name]
    if embodiment is not None and task.embodiment != embodiment:
        valid = sorted(t.name for t in EXPERT_TASKS.values() if t.embodiment == embodiment)
        raise ValueError(f"task {name!r} is for {task.embodiment!r}, not {embodiment!r}; tasks for it: {valid}")
    return task
