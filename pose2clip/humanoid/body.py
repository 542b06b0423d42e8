"""The 15-body humanoid ("humanoid15", the AMP humanoid's bodies): its one definition.

Everything that says what humanoid15 *is* lives here, as plain data (no MuJoCo, no torch):

- its bodies, their order (the ``B`` axis of every state tensor) and their parents;
- which SMPL joints each body spans (the ``amp15_*`` pose encodings of
  :mod:`pose2clip.model.encodings` compose their local rotations, docs/model.md);
- the MJCF models (:data:`MODEL_PATH`, and the held variant :data:`HELD_MODEL_PATH` that
  ``python -m grove_rl.envs.held_humanoid`` generates from it);
- the frames between SMPL and MuJoCo (:data:`SMPL_TO_MUJOCO`, :data:`REST_TURN_DEG`) and how a
  body's rotation is shared among its SMPL joints going back to a canonical pose
  (:data:`JOINT_SHARES`), read by the body map :mod:`pose2clip.humanoid.body_map`;
- the head sphere (the crown of the expert rewards) and the bodies whose frame origin is a joint
  the realism probe looks for (:data:`JOINT_BODIES`).

The simulator camera around it is :mod:`pose2clip.humanoid.views`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: The MJCF files of the humanoid (shipped as package data).
ASSETS = Path(__file__).resolve().parent / "assets"
MODEL_PATH = ASSETS / "humanoid15.xml"
#: humanoid15 with its pelvis welded in place and PD servos (generated from MODEL_PATH).
HELD_MODEL_PATH = ASSETS / "humanoid15_held.xml"

AMP15_BODY_NAMES: tuple[str, ...] = (
    "pelvis", "torso", "head",
    "right_upper_arm", "right_lower_arm", "right_hand",
    "left_upper_arm", "left_lower_arm", "left_hand",
    "right_thigh", "right_shin", "right_foot",
    "left_thigh", "left_shin", "left_foot",
)
#: humanoid15's bodies are the amp15 pose encoding's, in its order (one tuple, two names).
HUMANOID15_BODIES = AMP15_BODY_NAMES

#: Parent body of each body of the 15-body humanoid (None for the pelvis).
AMP15_PARENT_BODIES: dict[str, str | None] = {
    "pelvis": None, "torso": "pelvis", "head": "torso",
    "right_upper_arm": "torso", "right_lower_arm": "right_upper_arm", "right_hand": "right_lower_arm",
    "left_upper_arm": "torso", "left_lower_arm": "left_upper_arm", "left_hand": "left_lower_arm",
    "right_thigh": "pelvis", "right_shin": "right_thigh", "right_foot": "right_shin",
    "left_thigh": "pelvis", "left_shin": "left_thigh", "left_foot": "left_shin",
}

#: Parent of each humanoid15 body, by index into HUMANOID15_BODIES (-1: the world).
HUMANOID15_PARENTS: tuple[int, ...] = tuple(
    -1 if AMP15_PARENT_BODIES[b] is None else HUMANOID15_BODIES.index(AMP15_PARENT_BODIES[b]) for b in HUMANOID15_BODIES
)

#: For each body of the 15-body humanoid, the SMPL joints whose local rotations it composes.
AMP15_SMPL_JOINTS: dict[str, tuple[str, ...]] = {
    "pelvis": ("pelvis",),
    "torso": ("spine1", "spine2", "spine3"),
    "head": ("neck", "head"),
    "right_upper_arm": ("right_collar", "right_shoulder"),
    "right_lower_arm": ("right_elbow",),
    "right_hand": ("right_wrist", "right_hand"),
    "left_upper_arm": ("left_collar", "left_shoulder"),
    "left_lower_arm": ("left_elbow",),
    "left_hand": ("left_wrist", "left_hand"),
    "right_thigh": ("right_hip",),
    "right_shin": ("right_knee",),
    "right_foot": ("right_ankle", "right_foot"),
    "left_thigh": ("left_hip",),
    "left_shin": ("left_knee",),
    "left_foot": ("left_ankle", "left_foot"),
}

#: Columns: MuJoCo coordinates of SMPL's x (left), y (up) and z (forward) axes.
SMPL_TO_MUJOCO = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

#: Turn (degrees about SMPL's forward axis z) from a body's T-pose frame to its rest-posture frame.
REST_TURN_DEG: dict[str, float] = {
    "left_upper_arm": -90.0, "left_lower_arm": -90.0, "left_hand": -90.0,  # the left arm from +x down to -y
    "right_upper_arm": 90.0, "right_lower_arm": 90.0, "right_hand": 90.0,  # the right arm from -x down to -y
}

#: Share of a body's rotation (same axis, fraction of the angle) given to each of its SMPL
#: joints when going back to a canonical pose; the spine and neck bend evenly, the collars,
#: toes and SMPL's hand joints keep their rest rotation. Bodies of one joint give it all.
JOINT_SHARES: dict[str, tuple[float, ...]] = {
    "torso": (1 / 3, 1 / 3, 1 / 3),
    "head": (0.5, 0.5),
    "right_upper_arm": (0.0, 1.0), "left_upper_arm": (0.0, 1.0),
    "right_hand": (1.0, 0.0), "left_hand": (1.0, 0.0),
    "right_foot": (1.0, 0.0), "left_foot": (1.0, 0.0),
}

#: Centre of humanoid15's head sphere in the head body's frame (m) and its radius: the crown
#: is the sphere's top (assets/humanoid15.xml, geom "head").
HEAD_SPHERE_CENTRE = (0.01, 0.0, 0.12)
HEAD_SPHERE_RADIUS = 0.10

#: humanoid15 bodies whose frame origin is a joint the realism probe looks for (shoulder, elbow,
#: wrist, hip, knee, ankle; the body's frame origin is its proximal joint, see assets/humanoid15.xml).
JOINT_BODIES: dict[str, str] = {
    "left_shoulder": "left_upper_arm", "right_shoulder": "right_upper_arm",
    "left_elbow": "left_lower_arm", "right_elbow": "right_lower_arm",
    "left_wrist": "left_hand", "right_wrist": "right_hand",
    "left_hip": "left_thigh", "right_hip": "right_thigh",
    "left_knee": "left_shin", "right_knee": "right_shin",
    "left_ankle": "left_foot", "right_ankle": "right_foot",
}

__all__ = [
    "AMP15_BODY_NAMES", "AMP15_PARENT_BODIES", "AMP15_SMPL_JOINTS", "ASSETS", "HEAD_SPHERE_CENTRE",
    "HEAD_SPHERE_RADIUS", "HELD_MODEL_PATH", "HUMANOID15_BODIES", "HUMANOID15_PARENTS", "JOINT_BODIES",
    "JOINT_SHARES", "MODEL_PATH", "REST_TURN_DEG", "SMPL_TO_MUJOCO",
]
