"""The humanoid15 <-> SMPL body map: canonical poses to MuJoCo joint positions, and back.

The bodies, their order and parents, which SMPL joints each body composes (the ``amp15``
encodings' tables), the frames and the MJCF are :mod:`pose2clip.humanoid.body`'s. The functions
here take rotations, positions and body names (numpy or torch), never a simulator's state class:
grove_rl's ``BodyState`` is read by thin adapters in :mod:`grove_rl.envs.humanoid15`.

Frames. The canonical SMPL world is y-up with the body facing +z and its left at +x; MuJoCo's
is z-up with the humanoid facing +x and its left at +y. :data:`SMPL_TO_MUJOCO` (``C``) takes
SMPL coordinates to MuJoCo's (x -> y, y -> z, z -> x). Every humanoid15 body frame is the
world frame at the MJCF's rest posture (standing, arms hanging at the sides), while every SMPL
joint frame is the world frame at SMPL's T-pose (arms out sideways). The arms' rest differs by
a quarter turn about the forward axis, :data:`REST_TURN_DEG`; so each body b has a fixed frame
``F_b = C @ Rz(turn_b)`` (the pelvis's parent, the world, has ``C``) and

    SMPL local rotation of b  L_b = F_parent^T @ M_b @ F_b,  M_b = MuJoCo local rotation,

both relative to the parent body. The SMPL rest pose is the humanoid's rest posture
(all joint angles 0) and vice versa.

Directions:

- :func:`rotations_to_qpos`: the amp15 local rotations of canonical poses
  (:func:`pose2clip.model.encodings.pose_rotations`) -> ``qpos`` of ``assets/humanoid15.xml``. The
  free joint gets the pelvis orientation (the canonical heading: facing +x) and a height that
  puts the lowest geom on the floor; each body's hinges (in MJCF order, composed as intrinsic
  Euler angles about their axes) are fitted to ``M_b``: three hinges exactly (of the two Euler
  solutions, the one needing less clipping), two hinges exactly up to the missing third axis,
  one hinge so that the segment points where the SMPL bone points as nearly as the hinge allows;
  then clipped to the joint ranges. It
  reports the clipping per hinge and the angle per body between the SMPL rotation and what the
  hinges show (``residual``): the elbows and knees bend only, the ankles do not turn about
  the shin, the hands have no joints at all.
- :func:`world_to_smpl_rotations`: world quaternions of the 15 bodies (a simulator's state) ->
  the SMPL local rotations above, the pelvis's heading removed as in canonical poses, batched in
  torch on the quaternions' device: what the ``amp15_*`` encodings write, with the training
  data's conventions; the SMPL-joint encodings (``smpl24_*``, ``grove_*``) read
  :func:`world_to_shared_smpl_rotations` (each body's rotation shared among its SMPL joints, as
  below) and :func:`smpl_root_height`.
- :func:`world_to_poses`: world quaternions -> canonical poses (each body's rotation shared
  among its SMPL joints, :data:`JOINT_SHARES`), for rendering simulated poses as SMPL bodies.
- :func:`qpos_to_world`: joint positions -> the bodies' world positions and quaternions, by
  MuJoCo's kinematics on the humanoid's model alone (no environment).

docs/grove_rl.md ("The body map") has the measured round-trip errors.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from pose2clip.formats.canonical import PoseSequence, canonicalize, root_height
from pose2clip.humanoid.body import (
    AMP15_SMPL_JOINTS,
    HUMANOID15_BODIES,
    HUMANOID15_PARENTS,
    JOINT_SHARES,
    MODEL_PATH,
    REST_TURN_DEG,
    SMPL_TO_MUJOCO,
)
from pose2clip.rotations import (
    aim_angle,
    axis_angle_to_matrix,
    axis_rotation,
    euler_to_matrix,
    matrix_to_axis_angle,
    matrix_to_euler,
    matrix_to_quat,
    quat_to_matrix,
    remove_heading,
    rotation_angle,
    twist_angle,
)
from pose2clip.skeleton import NUM_BODY_JOINTS, SMPL_JOINT_NAMES, joint_index

if TYPE_CHECKING:
    import torch

def body_frames() -> tuple[np.ndarray, np.ndarray]:
    """``F_b`` of every body and of its parent (15, 3, 3) each: SMPL rest frame -> MuJoCo rest frame."""
    turns = np.radians([REST_TURN_DEG.get(b, 0.0) for b in HUMANOID15_BODIES])
    frames = SMPL_TO_MUJOCO @ axis_rotation("z", turns)
    parents = np.stack([SMPL_TO_MUJOCO if p < 0 else frames[p] for p in HUMANOID15_PARENTS])
    return frames, parents


@dataclass(frozen=True)
class Hinge:
    """One hinge joint of humanoid15: its body, axis (a signed coordinate axis of the body frame),
    qpos address and range (radians)."""

    name: str
    body: int  # index into HUMANOID15_BODIES
    axis: str  # "x", "y" or "z" of the body frame
    sign: float  # +1 or -1: the joint turns about sign * axis
    qpos: int
    low: float
    high: float


@lru_cache(maxsize=1)
def humanoid15_model() -> mujoco.MjModel:
    """The humanoid15 MJCF compiled as it ships (no sensors added; the qpos layout of the environments)."""
    return mujoco.MjModel.from_xml_path(str(MODEL_PATH))


@lru_cache(maxsize=1)
def hinges() -> tuple[Hinge, ...]:
    """The model's hinge joints in MJCF order, read from the compiled model."""
    model = humanoid15_model()
    out = []
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            continue
        name = model.joint(j).name
        axis = model.jnt_axis[j]
        k = int(np.argmax(np.abs(axis)))
        if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or not np.isclose(abs(axis[k]), 1.0):
            raise ValueError(f"humanoid15: joint {name!r} is not a hinge about a body axis (axis {axis})")
        low, high = model.jnt_range[j] if model.jnt_limited[j] else (-np.pi, np.pi)
        body = HUMANOID15_BODIES.index(model.body(model.jnt_bodyid[j]).name)
        out.append(Hinge(name, body, "xyz"[k], float(np.sign(axis[k])), int(model.jnt_qposadr[j]), float(low), float(high)))
    return tuple(out)


@dataclass(frozen=True)
class HumanoidPose:
    """Canonical poses fitted to humanoid15 by :func:`rotations_to_qpos`.

    Attributes:
        qpos: (N, nq) joint positions of the MJCF (free root: position, quaternion w x y z).
        hinge_names: the hinge joints, in the order of ``clipped``'s columns.
        clipped: (N, H) radians each hinge angle lay outside its range before clipping (0: inside).
        residual: (N, 15) angle (radians) between each body's SMPL local rotation and what its
            hinges show (0 for a body whose joints could follow it exactly).
    """

    qpos: np.ndarray
    hinge_names: tuple[str, ...]
    clipped: np.ndarray
    residual: np.ndarray

    @property
    def was_clipped(self) -> np.ndarray:
        """(N, 15) bool: a hinge of that body was clipped."""
        out = np.zeros(self.residual.shape, bool)
        for column, hinge in enumerate(hinges()):
            out[:, hinge.body] |= self.clipped[:, column] > 0
        return out


def _nearest_in_range(angle: np.ndarray, hinge: Hinge) -> np.ndarray:
    """The angle plus a whole number of turns nearest the middle of the hinge's range."""
    middle = 0.5 * (hinge.low + hinge.high)
    return angle + 2 * np.pi * np.round((middle - angle) / (2 * np.pi))


@lru_cache(maxsize=None)
def _segment(body: int) -> np.ndarray:
    """Unit direction (3,) from a body's origin to its child body's in the rest posture (the limb's axis)."""
    model = humanoid15_model()
    body_id = model.body(HUMANOID15_BODIES[body]).id
    [child] = np.flatnonzero(model.body_parentid == body_id)
    offset = model.body_pos[child]
    return offset / np.linalg.norm(offset)


def _clipping(angles: np.ndarray, body_hinges: list[Hinge]) -> tuple[np.ndarray, np.ndarray]:
    """Hinge angles (N, k) moved into range by whole turns and clipped, and how much was clipped."""
    wrapped = np.stack([_nearest_in_range(angles[:, i], h) for i, h in enumerate(body_hinges)], 1)
    low, high = np.array([h.low for h in body_hinges]), np.array([h.high for h in body_hinges])
    clipped = np.clip(wrapped, low, high)
    return clipped, np.abs(wrapped - clipped)


def _fit_hinges(local: np.ndarray, body_hinges: list[Hinge]) -> tuple[np.ndarray, np.ndarray]:
    """Hinge angles (N, k) showing the MuJoCo local rotations ``local`` (N, 3, 3), and the clipping.

    One hinge (elbows, knees): the angle that points the segment (towards the child body) as
    close as it can to where ``local`` points it; what is lost is the segment's turn about
    itself and any sideways swing. Two or three: intrinsic Euler angles in the
    hinges' order (a missing third axis last and dropped); the last angle is read from what the
    first two leave, so it stays exact at gimbal lock. Three hinges have a second solution
    (a + pi, pi - b, c + pi); the one clipped less is kept.
    """
    if len(body_hinges) == 1:
        hinge = body_hinges[0]
        return _clipping(hinge.sign * aim_angle(local, hinge.axis, _segment(hinge.body))[:, None], body_hinges)
    axes = "".join(h.axis for h in body_hinges)
    axes += "".join(a for a in "xyz" if a not in axes)
    first, middle, _ = np.moveaxis(matrix_to_euler(local, axes.upper()), -1, 0)
    rest = np.swapaxes(euler_to_matrix(np.stack([first, middle], -1), axes[:2].upper()), -1, -2) @ local
    euler = np.stack([first, middle, twist_angle(rest, axes[2])], -1)
    signs = np.array([h.sign for h in body_hinges])
    angles, clipped = _clipping(signs * euler[:, : len(body_hinges)], body_hinges)
    if len(body_hinges) == 3:
        other = np.stack([first + np.pi, np.pi - middle, euler[:, 2] + np.pi], -1)
        other, other_clipped = _clipping(signs * other, body_hinges)
        better = other_clipped.sum(1) < clipped.sum(1)
        angles = np.where(better[:, None], other, angles)
        clipped = np.where(better[:, None], other_clipped, clipped)
    return angles, clipped


def _hinge_rotations(angles: np.ndarray, body_hinges: list[Hinge]) -> np.ndarray:
    """MuJoCo local rotations (N, 3, 3) of one body's hinges at ``angles`` (N, k), composed in order."""
    turns = angles * np.array([h.sign for h in body_hinges])
    return euler_to_matrix(turns, "".join(h.axis for h in body_hinges).upper())


def _lowest_point(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Height of the lowest point of the humanoid's geoms (spheres, capsules, boxes) after kinematics."""
    lowest = np.inf
    for g in np.flatnonzero(model.geom_bodyid > 0):
        z, size, zrow = data.geom_xpos[g, 2], model.geom_size[g], data.geom_xmat[g].reshape(3, 3)[2]
        kind = model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            bottom = z - size[0]
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            bottom = z - size[1] * abs(zrow[2]) - size[0]
        elif kind == mujoco.mjtGeom.mjGEOM_BOX:
            bottom = z - np.abs(zrow) @ size
        else:
            raise ValueError(f"humanoid15: geom {model.geom(g).name!r} of type {kind} has no lowest-point rule")
        lowest = min(lowest, bottom)
    return float(lowest)


def rotations_to_qpos(smpl_local: np.ndarray, on_ground: bool = True) -> HumanoidPose:
    """Fit poses to humanoid15: its ``qpos`` showing each pose (module docstring).

    Args:
        smpl_local: (N, 15, 3, 3) SMPL local rotations of the 15 bodies, the pelvis's in the
            canonical world (:func:`pose2clip.model.encodings.pose_rotations` of canonical poses
            with ``bodies="amp15"``).
        on_ground: lift each pose so that its lowest geom touches the floor (z = 0); otherwise
            the pelvis stays at the model's rest height.

    Returns the joint positions with the clipping and the per-body residual.
    """
    smpl_local = np.asarray(smpl_local, np.float64)
    if smpl_local.ndim != 4 or smpl_local.shape[1:] != (len(HUMANOID15_BODIES), 3, 3):
        raise ValueError(f"rotations: expected shape (N, {len(HUMANOID15_BODIES)}, 3, 3), found {smpl_local.shape}")
    model = humanoid15_model()
    frames, parent_frames = body_frames()
    local = parent_frames @ smpl_local @ np.swapaxes(frames, -1, -2)  # MuJoCo local rotations
    n = len(local)
    qpos = np.tile(model.qpos0, (n, 1))
    qpos[:, 3:7] = matrix_to_quat(local[:, 0])
    all_hinges = hinges()
    clipped = np.zeros((n, len(all_hinges)))
    residual = np.zeros((n, len(HUMANOID15_BODIES)))
    for b in range(1, len(HUMANOID15_BODIES)):
        columns = [i for i, h in enumerate(all_hinges) if h.body == b]
        body_hinges = [all_hinges[i] for i in columns]
        if not body_hinges:
            residual[:, b] = rotation_angle(local[:, b])
            continue
        angles, clipped[:, columns] = _fit_hinges(local[:, b], body_hinges)
        qpos[:, [h.qpos for h in body_hinges]] = angles
        shown = _hinge_rotations(angles, body_hinges)
        residual[:, b] = rotation_angle(np.swapaxes(shown, -1, -2) @ local[:, b])
    if on_ground:
        data = mujoco.MjData(model)
        for row in qpos:
            data.qpos[:] = row
            data.qpos[2] = 0.0
            mujoco.mj_kinematics(model, data)
            row[2] = -_lowest_point(model, data)
    return HumanoidPose(qpos, tuple(h.name for h in all_hinges), clipped, residual)


@lru_cache(maxsize=8)
def _frames_on(device: "torch.device", dtype: "torch.dtype") -> tuple["torch.Tensor", "torch.Tensor"]:
    """:func:`body_frames` as tensors on ``device``."""
    import torch

    with torch.inference_mode(False):  # a cached tensor must stay usable outside inference mode
        return tuple(torch.as_tensor(f, dtype=dtype, device=device) for f in body_frames())


def check_bodies(body_names: tuple[str, ...]) -> None:
    """Raise ValueError unless ``body_names`` are humanoid15's bodies in their order (the quaternions' body axis)."""
    if tuple(body_names) != HUMANOID15_BODIES:
        raise ValueError(f"body_state: expected humanoid15's bodies {HUMANOID15_BODIES}, found {body_names}")


def mujoco_local_rotations(quat: "torch.Tensor", body_names: tuple[str, ...] = HUMANOID15_BODIES) -> "torch.Tensor":
    """Rotation matrices (N, 15, 3, 3), float64, of each humanoid15 body relative to its parent
    body (the world for the pelvis), in MuJoCo's frames: identity at the rest posture; for a body
    with hinges x, y, z, ``Rx @ Ry @ Rz`` of its joint angles (signed by the hinge axes).

    ``quat``: (N, 15, 4) world orientations (w, x, y, z) of the bodies ``body_names`` (humanoid15's).
    """
    import torch

    check_bodies(body_names)
    world = quat_to_matrix(quat.to(torch.float64))
    eye = torch.eye(3, dtype=world.dtype, device=world.device).expand(len(world), 1, 3, 3)
    parents = torch.cat([eye, world], dim=1)[:, [p + 1 for p in HUMANOID15_PARENTS]]
    return parents.transpose(-1, -2) @ world


def world_to_smpl_rotations(quat: "torch.Tensor", body_names: tuple[str, ...] = HUMANOID15_BODIES) -> "torch.Tensor":
    """SMPL local rotations (N, 15, 3, 3), float64, of simulated humanoid15 poses (torch, the quaternions' device).

    ``L_b = F_parent^T @ M_b @ F_b`` for the MuJoCo local rotations ``M_b`` (module docstring) of
    the world quaternions ``quat`` (N, 15, 4); the pelvis's is its canonical orientation, the
    heading removed as in canonical poses. These are the rotations
    :func:`pose2clip.model.encodings.pose_rotations` gives for canonical poses.
    """
    import torch

    local = mujoco_local_rotations(quat, body_names)
    frames, parent_frames = _frames_on(local.device, local.dtype)
    smpl = parent_frames.transpose(-1, -2) @ local @ frames
    return torch.cat([remove_heading(smpl[:, :1]), smpl[:, 1:]], dim=1)


@lru_cache(maxsize=8)
def _share_table(device: "torch.device", dtype: "torch.dtype") -> "torch.Tensor":
    """(24, 15): the share of each humanoid15 body's rotation vector each SMPL joint gets (:data:`JOINT_SHARES`)."""
    import torch

    table = np.zeros((len(SMPL_JOINT_NAMES), len(HUMANOID15_BODIES)))
    for b, body in enumerate(HUMANOID15_BODIES):
        names = AMP15_SMPL_JOINTS[body]
        for name, share in zip(names, JOINT_SHARES.get(body, (1.0,) * len(names))):
            if joint_index(name) <= NUM_BODY_JOINTS:
                table[joint_index(name), b] = share
    with torch.inference_mode(False):  # a cached tensor must stay usable outside inference mode
        return torch.as_tensor(table, dtype=dtype, device=device)


def world_to_shared_smpl_rotations(quat: "torch.Tensor",
                                   body_names: tuple[str, ...] = HUMANOID15_BODIES) -> "torch.Tensor":
    """SMPL local rotations (N, 24, 3, 3), float64, of simulated humanoid15 poses (torch, the quaternions' device).

    Each body's rotation (:func:`world_to_smpl_rotations`) shared among its SMPL joints by
    :data:`JOINT_SHARES`, the joints no body drives at rest: the rotations of
    :func:`world_to_poses`'s canonical poses, without leaving the device.
    """
    import torch

    rotvec = matrix_to_axis_angle(world_to_smpl_rotations(quat, body_names))
    table = _share_table(rotvec.device, rotvec.dtype)
    return axis_angle_to_matrix(torch.einsum("jb,nbk->njk", table, rotvec))


@lru_cache(maxsize=1)
def _height_scale() -> float:
    """SMPL's standing pelvis height over humanoid15's (metres per metre): simulated pelvis heights in SMPL's scale."""
    zeros = np.zeros((1, 3))
    rest = canonicalize(PoseSequence(zeros, np.zeros((1, NUM_BODY_JOINTS, 3)), zeros, source="rest", sequence="rest",
                                     fps=30.0), up="y")
    standing = rotations_to_qpos(np.tile(np.eye(3), (1, len(HUMANOID15_BODIES), 1, 1))).qpos[0, 2]
    return float(root_height(rest.transl)[0] / standing)


def smpl_root_height(pelvis_z: "torch.Tensor") -> "torch.Tensor":
    """Pelvis heights (N,) float64 of simulated poses in SMPL's scale: the pelvis's z (N,) times :func:`_height_scale`.

    The ``*_height`` encodings' last value; the floor is at z = 0. (An approximation: the
    canonical pose of the state would put the SMPL body's lowest point on the ground instead.)
    """
    import torch

    return pelvis_z.to(torch.float64) * _height_scale()


def rotations_to_pose(rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Canonical ``root_orient (N, 3)`` and ``body_pose (N, 21, 3)`` whose amp15 rotations are ``rotations`` (N, 15, 3, 3).

    Each body's rotation is shared among its SMPL joints by :data:`JOINT_SHARES` (same axis,
    so their product is the body's rotation again); SMPL joints no body drives stay at rest.
    """
    rotvec = matrix_to_axis_angle(rotations)
    joints = np.zeros((len(rotations), NUM_BODY_JOINTS + 1, 3))
    for b, body in enumerate(HUMANOID15_BODIES):
        names = AMP15_SMPL_JOINTS[body]
        for name, share in zip(names, JOINT_SHARES.get(body, (1.0,) * len(names))):
            index = joint_index(name)
            if share and index <= NUM_BODY_JOINTS:
                joints[:, index] = share * rotvec[:, b]
    return joints[:, 0], joints[:, 1:]


def hinge_angles_to_poses(angles: np.ndarray, sequence: str = "humanoid15", fps: float = 30.0) -> PoseSequence:
    """Canonical SMPL poses of humanoid15 at hinge angles ``angles`` (N, 26; radians, :func:`hinges` order), pelvis upright.

    The poses :func:`world_to_poses` gives for those joint positions, without a simulator:
    each body's hinges composed as in the MJCF, the frames of the module docstring, the feet put
    on the ground.
    """
    angles = np.asarray(angles, np.float64)
    all_hinges = hinges()
    if angles.ndim != 2 or angles.shape[1] != len(all_hinges):
        raise ValueError(f"angles: expected shape (N, {len(all_hinges)}) (one column per hinge), found {angles.shape}")
    n = len(angles)
    local = np.tile(np.eye(3), (n, len(HUMANOID15_BODIES), 1, 1))
    for b in range(1, len(HUMANOID15_BODIES)):
        columns = [i for i, h in enumerate(all_hinges) if h.body == b]
        if columns:
            local[:, b] = _hinge_rotations(angles[:, columns], [all_hinges[i] for i in columns])
    frames, parent_frames = body_frames()
    root_orient, body_pose = rotations_to_pose(np.swapaxes(parent_frames, -1, -2) @ local @ frames)
    return canonicalize(PoseSequence(root_orient, body_pose, np.zeros((n, 3)), source="grove_rl", sequence=sequence,
                                     fps=fps), up="y")


def world_to_poses(quat: "torch.Tensor", body_names: tuple[str, ...] = HUMANOID15_BODIES,
                   sequence: str = "humanoid15", fps: float = 30.0) -> PoseSequence:
    """Canonical SMPL poses (y-up, heading removed, feet on the ground) of simulated humanoid15 poses.

    ``quat``: (N, 15, 4) world orientations (w, x, y, z) of the bodies ``body_names``.
    """
    root_orient, body_pose = rotations_to_pose(world_to_smpl_rotations(quat, body_names).cpu().numpy())
    n = len(root_orient)
    seq = PoseSequence(root_orient, body_pose, np.zeros((n, 3)), source="grove_rl", sequence=sequence, fps=fps)
    return canonicalize(seq, up="y")


def qpos_to_world(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions (N, 15, 3) and orientations (N, 15, 4; w, x, y, z) of the bodies at joint positions ``qpos``.

    ``qpos``: (N, nq). MuJoCo's kinematics on :func:`humanoid15_model` (the body frames, as an environment's body
    sensors report them), float64, in :data:`HUMANOID15_BODIES` order; no environment is built.
    """
    model = humanoid15_model()
    qpos = np.asarray(qpos, np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise ValueError(f"qpos: expected shape (N, {model.nq}), found {qpos.shape}")
    ids = [model.body(name).id for name in HUMANOID15_BODIES]
    data = mujoco.MjData(model)
    pos, quat = np.zeros((len(qpos), len(ids), 3)), np.zeros((len(qpos), len(ids), 4))
    for row, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        pos[row], quat[row] = data.xpos[ids], data.xquat[ids]
    return pos, quat


__all__ = [
    "Hinge", "HumanoidPose", "body_frames", "check_bodies", "hinge_angles_to_poses", "hinges", "humanoid15_model",
    "mujoco_local_rotations", "qpos_to_world", "rotations_to_pose", "rotations_to_qpos", "smpl_root_height",
    "world_to_poses", "world_to_shared_smpl_rotations", "world_to_smpl_rotations",
]
