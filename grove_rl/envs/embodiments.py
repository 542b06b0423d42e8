"""The registered embodiments: humanoid15, humanoid15_held, ant, cartpole, anymal_c and humanoid_v5.

Body orders (the ``B`` axis of every state tensor):

- ``humanoid15``: pelvis, torso, head, right_upper_arm, right_lower_arm, right_hand,
  left_upper_arm, left_lower_arm, left_hand, right_thigh, right_shin, right_foot,
  left_thigh, left_shin, left_foot. At rest every body frame is aligned with the world
  (x forward, y left, z up). Defined in :mod:`pose2clip.humanoid.body` (bodies, MJCF, body map);
  Pose2CLIP reads its states (``body_map="humanoid15"``).
- ``humanoid15_held``: humanoid15 with its pelvis held in place (welded to the world at the
  rest pose) and PD servos instead of torque motors (action 0 holds the rest pose), generated
  by ``grove_rl.envs.held_humanoid`` as ``pose2clip/humanoid/assets/humanoid15_held.xml``: the same bodies, joints,
  qpos layout and body map, for learning poses without first learning to balance.
- ``ant`` (gymnasium's v5 ``ant.xml``): torso, front_left_leg, aux_1, front_left_foot,
  front_right_leg, aux_2, front_right_foot, back_leg, aux_3, back_foot, right_back_leg,
  aux_4, right_back_foot (the feet are unnamed in gymnasium's file; named here).
- ``cartpole`` (gymnasium's v5 ``inverted_pendulum.xml``): cart, pole.
- ``anymal_c``: base, then per leg LF, RF, LH, RH: HIP, THIGH, SHANK, FOOT.
- ``humanoid_v5`` (gymnasium's v5 ``humanoid.xml``, the model of ``Humanoid-v5``), in the
  model's own order: torso, lwaist, pelvis, right_thigh, right_shin, right_foot, left_thigh,
  left_shin, left_foot, right_upper_arm, right_lower_arm, left_upper_arm, left_lower_arm.
  It has no head or hand bodies (the head is a geom of the torso, each hand a geom of its
  lower arm) and an extra lower-waist body, so of humanoid15's 15 bodies all but head and
  hands have a namesake here; the torso is the free root, at chest height. See
  docs/grove_rl.md for the correspondence table.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import gymnasium
import numpy as np
import torch

from grove_rl.envs.embodiment import BodyArrays, Embodiment
from pose2clip.humanoid import body as humanoid15

ASSETS = Path(__file__).resolve().parent.parent / "assets"
GYMNASIUM_ASSETS = Path(gymnasium.__file__).resolve().parent / "envs" / "mujoco" / "assets"

ANT_BODIES = (
    "torso",
    "front_left_leg", "aux_1", "front_left_foot",
    "front_right_leg", "aux_2", "front_right_foot",
    "back_leg", "aux_3", "back_foot",
    "right_back_leg", "aux_4", "right_back_foot",
)

HUMANOID_V5_BODIES = (
    "torso", "lwaist", "pelvis",
    "right_thigh", "right_shin", "right_foot",
    "left_thigh", "left_shin", "left_foot",
    "right_upper_arm", "right_lower_arm",
    "left_upper_arm", "left_lower_arm",
)

ANYMAL_LEGS = ("LF", "RF", "LH", "RH")  # model order of legs, joints and actuators
ANYMAL_BODIES = ("base",) + tuple(f"{leg}_{part}" for leg in ANYMAL_LEGS for part in ("HIP", "THIGH", "SHANK", "FOOT"))
#: Standing joint angles (HAA, HFE, KFE) per leg in ANYMAL_LEGS order, radians.
ANYMAL_STAND = {"LF": (0.0, 0.4, -0.8), "LH": (0.0, -0.4, 0.8), "RF": (0.0, 0.4, -0.8), "RH": (0.0, -0.4, 0.8)}
ANYMAL_BASE_HEIGHT = 0.55  # base height at reset: feet just touching the floor
ANYMAL_STAND_HEIGHT = 0.50  # base height it settles to under the PD actuators, standing pose held

HUMANOID_FALL_HEIGHT = 0.6  # pelvis height (m) below which the humanoid has fallen
ANT_HEALTHY_Z = (0.2, 1.0)  # torso height range of gymnasium's Ant-v5
CARTPOLE_MAX_TILT = 0.2  # pole angle (rad) beyond which the pole has fallen, as InvertedPendulum-v5
ANYMAL_FALL_HEIGHT = 0.25
HUMANOID_V5_HEALTHY_Z = (1.0, 2.0)  # torso height range (open) of gymnasium's Humanoid-v5


def _joints_and_velocities(qpos: np.ndarray, qvel: np.ndarray, bodies: BodyArrays) -> np.ndarray:
    """qpos without the root's x and y (a floating base is translation invariant), and qvel."""
    return np.concatenate([qpos[:, 2:], np.clip(qvel, -20.0, 20.0)], axis=1)


def _full_state(qpos: np.ndarray, qvel: np.ndarray, bodies: BodyArrays) -> np.ndarray:
    return np.concatenate([qpos, qvel], axis=1)


def _joints_and_velocities_torch(qpos: torch.Tensor, qvel: torch.Tensor, bodies: BodyArrays) -> torch.Tensor:
    """:func:`_joints_and_velocities` on torch tensors (the device env's observation)."""
    return torch.cat([qpos[:, 2:], qvel.clamp(-20.0, 20.0)], dim=1)


def _full_state_torch(qpos: torch.Tensor, qvel: torch.Tensor, bodies: BodyArrays) -> torch.Tensor:
    """:func:`_full_state` on torch tensors."""
    return torch.cat([qpos, qvel], dim=1)


#: The torch twin of each observation function above, for ``grove_rl.envs.device_env`` (the fall
#: tests below need none: indexing, comparisons and ``abs`` take numpy arrays and torch tensors alike).
TORCH_OBSERVERS = {_joints_and_velocities: _joints_and_velocities_torch, _full_state: _full_state_torch}


def _humanoid_fallen(qpos: np.ndarray, bodies: BodyArrays) -> np.ndarray:
    return bodies.pos[:, 0, 2] < HUMANOID_FALL_HEIGHT


def _ant_fallen(qpos: np.ndarray, bodies: BodyArrays) -> np.ndarray:
    z = qpos[:, 2]
    return (z < ANT_HEALTHY_Z[0]) | (z > ANT_HEALTHY_Z[1])


def _humanoid_v5_fallen(qpos: np.ndarray, bodies: BodyArrays) -> np.ndarray:
    """Unhealthy as in Humanoid-v5: the torso (free root) height is not strictly inside the range."""
    z = qpos[:, 2]
    return ~((z > HUMANOID_V5_HEALTHY_Z[0]) & (z < HUMANOID_V5_HEALTHY_Z[1]))


def _cartpole_fallen(qpos: np.ndarray, bodies: BodyArrays) -> np.ndarray:
    return abs(qpos[:, 1]) > CARTPOLE_MAX_TILT


def _anymal_fallen(qpos: np.ndarray, bodies: BodyArrays) -> np.ndarray:
    x, y = qpos[:, 4], qpos[:, 5]
    up_z = 1.0 - 2.0 * (x * x + y * y)  # world z of the base's z axis
    return (qpos[:, 2] < ANYMAL_FALL_HEIGHT) | (up_z < 0.3)


def _anymal_stand_qpos() -> tuple[float, ...]:
    joints = [angle for leg in ANYMAL_LEGS for angle in ANYMAL_STAND[leg]]
    return (0.0, 0.0, ANYMAL_BASE_HEIGHT, 1.0, 0.0, 0.0, 0.0, *joints)


HUMANOID15 = Embodiment(
    name="humanoid15",
    model_path=humanoid15.MODEL_PATH,
    body_names=humanoid15.HUMANOID15_BODIES,
    frame_skip=5,
    observe=_joints_and_velocities,
    is_fallen=_humanoid_fallen,
    default_task="bow",
    policy_widths=(400, 200, 100),
    learning_rate=5e-4,
    reset_qpos_noise=0.01,
    reset_qvel_noise=0.01,
    camera_distance=4.0,
    body_map="humanoid15",
)
# The same humanoid with its pelvis welded in place (``held_humanoid.py`` writes the MJCF).
HUMANOID15_HELD = replace(
    HUMANOID15, name="humanoid15_held", model_path=humanoid15.HELD_MODEL_PATH,
    default_task="arms_raised",  # the held pelvis stays at 0.975 m: only an unstable state ends an episode early
)

EMBODIMENTS: dict[str, Embodiment] = {
    "humanoid15": HUMANOID15,
    "humanoid15_held": HUMANOID15_HELD,
    "ant": Embodiment(
        name="ant",
        model_path=GYMNASIUM_ASSETS / "ant.xml",
        body_names=ANT_BODIES,
        frame_skip=5,
        observe=_joints_and_velocities,
        is_fallen=_ant_fallen,
        default_task="run_forward",
        policy_widths=(256, 128, 64),
        learning_rate=3e-4,
        reset_qpos_noise=0.1,
        reset_qvel_noise=0.1,
        rename_bodies={4: "front_left_foot", 7: "front_right_foot", 10: "back_foot", 13: "right_back_foot"},
        camera_distance=4.0,
    ),
    "cartpole": Embodiment(
        name="cartpole",
        model_path=GYMNASIUM_ASSETS / "inverted_pendulum.xml",
        body_names=("cart", "pole"),
        frame_skip=2,
        observe=_full_state,
        is_fallen=_cartpole_fallen,
        default_task="keep_upright",
        policy_widths=(64, 64),
        learning_rate=3e-4,
        reset_qpos_noise=0.01,
        reset_qvel_noise=0.01,
    ),
    "anymal_c": Embodiment(
        name="anymal_c",
        model_path=ASSETS / "anymal_c" / "anymal_c.xml",
        body_names=ANYMAL_BODIES,
        frame_skip=4,
        observe=_joints_and_velocities,
        is_fallen=_anymal_fallen,
        default_task="walk_sideways",
        policy_widths=(256, 128, 64),
        learning_rate=3e-4,
        reset_qpos_noise=0.02,
        reset_qvel_noise=0.02,
        init_qpos=_anymal_stand_qpos(),
        action_offset=tuple(angle for leg in ANYMAL_LEGS for angle in ANYMAL_STAND[leg]),
        action_scale=0.5,
    ),
    "humanoid_v5": Embodiment(
        name="humanoid_v5",
        model_path=GYMNASIUM_ASSETS / "humanoid.xml",
        body_names=HUMANOID_V5_BODIES,
        frame_skip=5,
        observe=_joints_and_velocities,
        is_fallen=_humanoid_v5_fallen,
        default_task="walk_forward",
        policy_widths=(400, 200, 100),
        learning_rate=5e-4,
        reset_qpos_noise=0.01,
        reset_qvel_noise=0.01,
        camera_distance=4.0,
    ),
}


def pose2clip_embodiments() -> tuple[str, ...]:
    """The registered embodiments whose states Pose2CLIP can read (a ``body_map``), in registry order."""
    return tuple(name for name, embodiment in EMBODIMENTS.items() if embodiment.reads_pose2clip)


def get_embodiment(name: str) -> Embodiment:
    """The registered embodiment ``name``, with a clear error listing the choices."""
    try:
        return EMBODIMENTS[name]
    except KeyError:
        raise KeyError(f"unknown embodiment {name!r}; choose one of {sorted(EMBODIMENTS)}") from None
