"""How close a humanoid15 policy brings the body to a goal pose: joint-angle errors and raised wrists.

The goal is a canonical pose as the humanoid shows it (:func:`grove_rl.envs.humanoid15.canonical_to_qpos`:
hinge angles fitted and clipped to their ranges). Per environment step:

- ``hinge_error_deg``: the mean over the 26 hinges of |angle - goal angle|, degrees;
- ``body_error_deg``: the mean over the 14 jointed bodies (all but the pelvis) of the angle of
  the rotation between the body's rotation relative to its parent and the goal's, degrees
  (independent of how the hinges write it);
- ``segment_error_deg``: the mean over the 9 limb and trunk segments (:data:`SEGMENTS`: from a
  body's origin, its joint, to its child's) of the angle between the segment's direction in the
  pelvis's frame and the goal's: where the limbs point, as a picture shows them, whichever
  hinges put them there (an arm raised straight up to the front or to the side is the same
  segment direction, but a half-turn apart in twist, which the two errors above count);
- ``wrists_above_head``: the expert task ``arms_raised``, the share of the two wrists above the crown.

:func:`rollout_pose_errors` rolls a policy (its mean action) out from the embodiment's reset
states and averages them over all steps and over the last ``tail`` steps.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from grove_rl.envs.body_state import BodyState, rotate_to_local
from grove_rl.envs.humanoid15 import canonical_to_qpos, mujoco_local_rotations, shown_goal_state
from grove_rl.factory import make_vector_env
from grove_rl.ppo.agent import ActorCritic
from grove_rl.rewards.expert import arms_raised
from pose2clip.formats.canonical import PoseSequence
from pose2clip.humanoid.body_map import hinges
from pose2clip.rotations import rotation_angle

#: (body, child) pairs whose origins bound the segments of ``segment_error_deg``.
SEGMENTS: tuple[tuple[str, str], ...] = (
    ("torso", "head"),
    ("right_upper_arm", "right_lower_arm"), ("right_lower_arm", "right_hand"),
    ("left_upper_arm", "left_lower_arm"), ("left_lower_arm", "left_hand"),
    ("right_thigh", "right_shin"), ("right_shin", "right_foot"),
    ("left_thigh", "left_shin"), ("left_shin", "left_foot"),
)
ERROR_NAMES = ("hinge_error_deg", "body_error_deg", "segment_error_deg", "wrists_above_head")


@dataclass(frozen=True)
class PoseErrors:
    """Mean errors to the goal (see the module docstring), over every step and over the last steps."""

    hinge_error_deg: float
    body_error_deg: float
    segment_error_deg: float
    wrists_above_head: float
    tail_hinge_error_deg: float
    tail_body_error_deg: float
    tail_segment_error_deg: float
    tail_wrists_above_head: float

    def as_dict(self) -> dict[str, float]:
        """The figures by name."""
        return asdict(self)


class GoalPose:
    """A goal pose as humanoid15 shows it, and the per-step errors of states against it."""

    def __init__(self, pose: PoseSequence) -> None:
        if len(pose) != 1:
            raise ValueError(f"goal pose: expected one frame, found {len(pose)}")
        self.qpos = canonical_to_qpos(pose).qpos[0]
        self._hinge_qpos = np.array([h.qpos for h in hinges()])
        goal_state = shown_goal_state(pose)
        self.local = mujoco_local_rotations(goal_state)[0]
        self.segments = segment_directions(goal_state)[0]

    def errors(self, state: BodyState) -> dict[str, torch.Tensor]:
        """Per-environment errors (N,) of :data:`ERROR_NAMES`."""
        hinge = state.qpos[:, self._hinge_qpos].double() - torch.from_numpy(self.qpos[self._hinge_qpos])
        local = mujoco_local_rotations(state)[:, 1:]
        relative = self.local[1:].transpose(-1, -2) @ local
        return {
            "hinge_error_deg": torch.rad2deg(hinge.abs()).mean(dim=1),
            "body_error_deg": torch.rad2deg(rotation_angle(relative)).mean(dim=1),
            "segment_error_deg": torch.rad2deg(torch.acos((segment_directions(state) * self.segments).sum(-1)
                                                          .clamp(-1.0, 1.0))).mean(dim=1),
            "wrists_above_head": arms_raised(state, torch.zeros(0)).double(),
        }


def segment_directions(state: BodyState) -> torch.Tensor:
    """Unit directions (N, 9, 3), float64, of the :data:`SEGMENTS` in the pelvis's frame."""
    start = state.pos[:, [state.index(a) for a, _ in SEGMENTS]].double()
    end = state.pos[:, [state.index(b) for _, b in SEGMENTS]].double()
    pelvis = state.quat[:, state.index("pelvis")].double()[:, None].expand(-1, len(SEGMENTS), -1)
    local = rotate_to_local(pelvis, end - start)
    return local / local.norm(dim=-1, keepdim=True)


@torch.no_grad()
def rollout_pose_errors(agent: ActorCritic, goal: GoalPose, embodiment: str = "humanoid15_held", num_envs: int = 8,
                        steps: int | None = None, tail: int = 50, seed: int = 0) -> PoseErrors:
    """Roll ``agent``'s mean action out in ``num_envs`` environments for ``steps`` (default: one episode)."""
    env = make_vector_env(embodiment, num_envs, nthread=0)
    steps = env.max_episode_steps if steps is None else steps
    if not 1 <= tail <= steps:
        raise ValueError(f"tail: expected 1..{steps} steps, found {tail}")
    obs, _ = env.reset(seed=seed)
    per_step: dict[str, list[torch.Tensor]] = {name: [] for name in ERROR_NAMES}
    for _ in range(steps):
        action = agent.act(torch.from_numpy(obs), deterministic=True).numpy()
        env.advance(action)
        obs = env.observe()
        for name, value in goal.errors(env.body_state()).items():
            per_step[name].append(value.mean())
    env.close()
    means = {name: float(torch.stack(values).mean()) for name, values in per_step.items()}
    tails = {f"tail_{name}": float(torch.stack(values[-tail:]).mean()) for name, values in per_step.items()}
    return PoseErrors(**means, **tails)


__all__ = ["ERROR_NAMES", "GoalPose", "PoseErrors", "SEGMENTS", "rollout_pose_errors", "segment_directions"]
