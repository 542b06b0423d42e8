"""humanoid15's ``BodyState`` read through :mod:`pose2clip.humanoid.body_map`: thin adapters, one line each.

The body map takes world quaternions, positions and body names; these hand it a state's
fields. :func:`canonical_to_qpos` joins the encodings' canonical pose -> amp15 rotations
(:func:`pose2clip.model.encodings.pose_rotations`) with the body map's rotations -> ``qpos``, and
:func:`shown_goal_state` turns a goal pose into the state the humanoid shows of it, by MuJoCo's
kinematics on the humanoid's model alone (no environment built).
"""

from __future__ import annotations

import numpy as np
import torch

from grove_rl.envs.body_state import BodyState
from pose2clip.formats.canonical import PoseSequence
from pose2clip.humanoid import body_map
from pose2clip.humanoid.body import HUMANOID15_BODIES
from pose2clip.humanoid.body_map import (
    HumanoidPose,
    humanoid15_model,
    qpos_to_world,
    rotations_to_qpos,
    smpl_root_height,
    world_to_poses,
    world_to_shared_smpl_rotations,
    world_to_smpl_rotations,
)
from pose2clip.model.encodings import PoseMapping, encode_rotations, get_encoding, pose_rotations


def canonical_to_qpos(poses: PoseSequence | PoseMapping, on_ground: bool = True) -> HumanoidPose:
    """Canonical poses fitted to humanoid15 (:func:`pose2clip.humanoid.body_map.rotations_to_qpos`).

    ``poses``: a PoseSequence or a mapping with ``root_orient (N,3)`` and ``body_pose (N,21,3)``
    (as for :func:`pose2clip.model.encodings.encode_poses_torch`); ``on_ground`` as for the body map.
    """
    return rotations_to_qpos(pose_rotations(poses, "amp15", "cpu").numpy(), on_ground)


def mujoco_local_rotations(state: BodyState) -> torch.Tensor:
    """Each body's rotation (N, 15, 3, 3) float64 relative to its parent body, in MuJoCo's frames
    (:func:`pose2clip.humanoid.body_map.mujoco_local_rotations`)."""
    return body_map.mujoco_local_rotations(state.quat, state.body_names)


def body_state_rotations(state: BodyState) -> torch.Tensor:
    """SMPL local rotations (N, 15, 3, 3) float64 of the state's bodies
    (:func:`pose2clip.humanoid.body_map.world_to_smpl_rotations`)."""
    return world_to_smpl_rotations(state.quat, state.body_names)


def body_state_smpl_rotations(state: BodyState) -> torch.Tensor:
    """SMPL local rotations (N, 24, 3, 3) float64, each body's shared among its SMPL joints."""
    return world_to_shared_smpl_rotations(state.quat, state.body_names)


def body_state_root_height(state: BodyState) -> torch.Tensor:
    """Pelvis heights (N,) float64 in SMPL's scale (:func:`pose2clip.humanoid.body_map.smpl_root_height`)."""
    return smpl_root_height(state.pos[:, 0, 2])


def body_state_to_poses(state: BodyState, sequence: str = "humanoid15", fps: float = 30.0) -> PoseSequence:
    """Canonical SMPL poses (y-up, heading removed, feet on the ground) of simulated humanoid15 poses."""
    return world_to_poses(state.quat, state.body_names, sequence, fps)


def encode_body_state(state: BodyState, encoding: str = "amp15_euler") -> torch.Tensor:
    """The pose encoding (N, dim) float32 of simulated humanoid15 poses, on the state's device.

    ``amp15_*``: equal to :func:`pose2clip.model.encodings.encode_poses_torch` of the same poses
    as canonical SMPL poses (same bodies, joint map, frames, heading removal and Euler order).
    The SMPL-joint encodings (``smpl24_*``, ``grove_*``) read :func:`body_state_smpl_rotations`
    (each body's rotation shared among its joints) and, with height, :func:`body_state_root_height`.
    """
    spec = get_encoding(encoding)
    if spec.bodies == "amp15":
        return encode_rotations(body_state_rotations(state), encoding).to(torch.float32)
    rotations = body_state_smpl_rotations(state)
    height = body_state_root_height(state).to(rotations.device) if spec.uses_height else None
    return encode_rotations(rotations, encoding, height).to(torch.float32)


def shown_goal_state(pose: PoseSequence) -> BodyState:
    """The body state (one row, float32, at rest) of humanoid15 showing the canonical pose ``pose`` (one frame)
    as its hinges can.

    The pose fitted to the hinges (:func:`canonical_to_qpos`), then the bodies' world frames by
    MuJoCo's kinematics (:func:`pose2clip.humanoid.body_map.qpos_to_world`): what an
    environment's body sensors report in that configuration, without building one.
    """
    qpos = canonical_to_qpos(pose).qpos[:1]
    pos, quat = qpos_to_world(qpos)
    nv = humanoid15_model().nv
    zeros = torch.zeros((1, len(HUMANOID15_BODIES), 3))
    as_float32 = [torch.from_numpy(a.astype(np.float32)) for a in (pos, quat, qpos)]
    return BodyState(HUMANOID15_BODIES, as_float32[0], as_float32[1], zeros, zeros.clone(), as_float32[2],
                     torch.zeros((1, nv)))


__all__ = [
    "body_state_root_height", "body_state_rotations", "body_state_smpl_rotations", "body_state_to_poses",
    "canonical_to_qpos", "encode_body_state", "mujoco_local_rotations", "shown_goal_state",
]
