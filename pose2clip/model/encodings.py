"""Pose encodings: the fixed-width vectors Pose2CLIP reads (docs/model.md).

Every encoding is computed from a canonical pose (``root_orient (3)``, ``body_pose (21,3)``
and the pelvis height, see :mod:`pose2clip.formats.canonical`); all rotations are SMPL local
rotations (each joint relative to its parent, rest frames aligned with the y-up world of the
SMPL rest pose).

``smpl24_euler_height`` (73-D), the paper's Pose2CLIP-M
    The 24 SMPL joints in the order of ``SMPL_JOINT_NAMES``, each as Euler angles
    ``Rotation.as_euler("xyz")`` of scipy (lower case: extrinsic x, then y, then z; radians,
    first and last angle in (-pi, pi], middle one in [-pi/2, pi/2]), then the root height in
    metres. Joints 22/23 (SMPL's hands) are identity in canonical poses, so their six values
    are zero.

``smpl24_rot6d_height`` (145-D)
    The same 24 joints as the first two columns of their rotation matrices
    (``R[:, 0], R[:, 1]``, 6 values per joint, continuous, no wrap-around), then the root height.

``amp15_euler`` (45-D) and ``amp15_rot6d`` (90-D)
    The 15-body humanoid (:mod:`pose2clip.humanoid.body`, which holds these tables), in its body
    order. Each body's local rotation (relative to its parent body; the pelvis relative to the
    world) is the product, parent first, of the local rotations of the SMPL joints it spans
    (:data:`AMP15_SMPL_JOINTS`):

    ==================  ============  =======================================
    body                parent body   SMPL joints composed (parent first)
    ==================  ============  =======================================
    pelvis              (world)       pelvis (0)
    torso               pelvis        spine1 (3), spine2 (6), spine3 (9)
    head                torso         neck (12), head (15)
    right_upper_arm     torso         right_collar (14), right_shoulder (17)
    right_lower_arm     right_upper   right_elbow (19)
    right_hand          right_lower   right_wrist (21), right_hand (23)
    left_upper_arm      torso         left_collar (13), left_shoulder (16)
    left_lower_arm      left_upper    left_elbow (18)
    left_hand           left_lower    left_wrist (20), left_hand (22)
    right_thigh         pelvis        right_hip (2)
    right_shin          right_thigh   right_knee (5)
    right_foot          right_shin    right_ankle (8), right_foot (11)
    left_thigh          pelvis        left_hip (1)
    left_shin           left_thigh    left_knee (4)
    left_foot           left_shin     left_ankle (7), left_foot (10)
    ==================  ============  =======================================

    Each composed rotation is then written as Euler ``"xyz"`` (3 values) or 6-D (6 values).
    ``amp15_euler``'s angles lie in (-pi + 1e-3, pi + 1e-3]: an angle within 1e-3 rad above -pi
    is written as its +pi equivalent (:func:`unwrap_near_minus_pi`), so that an elbow bent past
    90 degrees (outer angles at +-pi exactly) gets one value from a simulator and from the
    canonical pose alike; the smpl24 Euler encoding keeps scipy's (-pi, pi].
    A simulated body's rotation must be given relative to its parent body in the same frames
    (y-up, the body facing +z, its left at +x, rest pose = SMPL's T-pose) to produce the same
    vector; :func:`encode_rotations` turns such rotation matrices (torch) into the encoding, and
    :mod:`pose2clip.humanoid.body_map` does it for the simulated humanoid15 (both directions).

``grove_calm15_euler`` (45-D) and ``grove_smpl24_euler_height`` (73-D): the GROVE authors' released models
    The inputs the authors' released models were trained with (docs/model.md, "The authors'
    released models", has the evidence and how sure it is): scipy ``as_euler("xyz")`` of SMPL
    local rotations with the root rotation in a Z-up world as AMASS stores it
    (``Rx(+90 deg) @ root``, :data:`Y_UP_TO_Z_UP`: the canonical body, facing +z in y-up, then
    faces -y, its up +z). ``grove_smpl24_euler_height``: the 24 SMPL joints in SMPL order, then
    the root height (as ``smpl24_euler_height``'s). ``grove_calm15_euler``: the 15 joints
    :data:`CALM15_SMPL_JOINTS` in that order (the CALM humanoid's bodies; foot and hand joints,
    not ankle and wrist; spine1 alone for the torso). Joints 22/23 are the first two joints of
    ``hand_pose`` when the poses have one (the authors took ``pose[:, 0:72]`` of SMPL-H/SMPL-X
    poses: the left hand's first two finger joints), else identity. At gimbal lock the Euler
    angles are scipy's (:func:`scipy_gimbal_lock`).

Everything is computed in torch, batched, on any device with float64 (the rotation
conversions are :mod:`pose2clip.rotations`'):
:func:`encode_poses_torch` (canonical poses as numpy arrays or torch tensors -> a float32
tensor; what ``Pose2CLIP.encode`` uses) and :func:`encode_poses`, its numpy face on the CPU
(training data). The tests compare it with an independent scipy computation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from pose2clip.formats.canonical import PoseSequence
from pose2clip.humanoid.body import AMP15_BODY_NAMES, AMP15_SMPL_JOINTS
from pose2clip.rotations import axis_angle_to_matrix, matrix_to_euler, matrix_to_rot6d
from pose2clip.skeleton import NUM_BODY_JOINTS, SMPL_JOINT_NAMES, joint_index, rest_joints

if TYPE_CHECKING:  # torch is imported on first use: the `pose2clip` command starts without it
    import torch

#: The SMPL joints of the GROVE authors' 45-input model, in its input order (pelvis, left hip, knee, foot, right
#: hip, knee, foot, spine1, head, left shoulder, elbow, hand, right shoulder, elbow, hand).
CALM15_SMPL_JOINTS: tuple[int, ...] = (0, 1, 4, 10, 2, 5, 11, 3, 15, 16, 18, 22, 17, 19, 23)

#: Canonical y-up world -> the Z-up world AMASS stores (the inverse of the AMASS reader's ``Rx(-90 deg)``).
Y_UP_TO_Z_UP: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))

#: Pose fields a mapping may hold as numpy arrays or torch tensors (any device).
PoseMapping = Mapping[str, Any]


class EncodingError(ValueError):
    """An unknown encoding name or poses of the wrong shape for an encoding."""


@dataclass(frozen=True)
class PoseEncoding:
    """One named encoding: which rotations (SMPL joints or humanoid bodies), how each is
    written (Euler angles or 6-D), whether the root height follows, and the total width."""

    name: str
    dim: int
    bodies: str  # "smpl24" (the 24 SMPL joints) or "amp15" (the 15 humanoid bodies)
    rotation: str  # "euler" or "rot6d"
    uses_height: bool
    description: str
    joints: tuple[int, ...] | None = None  # the SMPL joints written, in order (None: all of ``bodies``)
    root_frame: str = "canonical"  # the root rotation's world: "canonical" (y-up) or "zup" (AMASS's Z-up)
    scipy_lock: bool = False  # at gimbal lock, write Euler angles as scipy does (:func:`scipy_gimbal_lock`)
    hand_slots: bool = False  # SMPL joints 22/23 from the first two hand-pose joints (:func:`hand_slot_rotvecs`)

    @property
    def num_rotations(self) -> int:
        """Rotations per pose the encoding is computed from: 24 (SMPL joints) or 15 (humanoid bodies)."""
        return 24 if self.bodies == "smpl24" else len(AMP15_BODY_NAMES)


ENCODINGS: dict[str, PoseEncoding] = {
    e.name: e
    for e in (
        PoseEncoding("smpl24_euler_height", 73, "smpl24", "euler", True,
                     "24 SMPL joints x Euler 'xyz' + root height (Pose2CLIP-M)"),
        PoseEncoding("smpl24_rot6d_height", 145, "smpl24", "rot6d", True, "24 SMPL joints x 6-D rotation + root height"),
        PoseEncoding("amp15_euler", 45, "amp15", "euler", False, "15 humanoid bodies x Euler 'xyz'"),
        PoseEncoding("amp15_rot6d", 90, "amp15", "rot6d", False, "15 humanoid bodies x 6-D rotation"),
        PoseEncoding("grove_calm15_euler", 45, "smpl24", "euler", False,
                     "GROVE release: 15 SMPL joints (CALM order) x Euler 'xyz', root in AMASS's Z-up world",
                     CALM15_SMPL_JOINTS, "zup", True, True),
        PoseEncoding("grove_smpl24_euler_height", 73, "smpl24", "euler", True,
                     "GROVE release: 24 SMPL joints x Euler 'xyz' + root height, root in AMASS's Z-up world",
                     None, "zup", True, True),
    )
}


def get_encoding(name: str) -> PoseEncoding:
    """The encoding called ``name``; raises EncodingError listing the known names."""
    try:
        return ENCODINGS[name]
    except KeyError:
        raise EncodingError(f"unknown pose encoding {name!r}; expected one of {sorted(ENCODINGS)}") from None


def smpl_local_rotations(root_orient: "torch.Tensor", body_pose: "torch.Tensor") -> "torch.Tensor":
    """Local rotation matrices (N, 24, 3, 3) of the SMPL joints; joints 22/23 (SMPL's hands) identity.

    Args:
        root_orient: (N, 3) axis-angle of the pelvis.
        body_pose: (N, 21, 3) axis-angle of joints 1..21 relative to their parents.
    """
    import torch

    hands = root_orient.new_zeros((len(root_orient), len(SMPL_JOINT_NAMES) - 1 - NUM_BODY_JOINTS, 3))
    return axis_angle_to_matrix(torch.cat([root_orient[:, None], body_pose, hands], dim=1))


@lru_cache(maxsize=8)
def _amp15_joint_table(device: "torch.device") -> "torch.Tensor":
    """(15, 3) long: each humanoid body's SMPL joint indices, parent first, padded with 24 (identity)."""
    import torch

    width = max(len(joints) for joints in AMP15_SMPL_JOINTS.values())
    identity = len(SMPL_JOINT_NAMES)
    rows = [[joint_index(j) for j in AMP15_SMPL_JOINTS[body]] for body in AMP15_BODY_NAMES]
    with torch.inference_mode(False):  # a cached tensor must stay usable outside inference mode
        return torch.tensor([row + [identity] * (width - len(row)) for row in rows], device=device)


def amp15_rotations(local: "torch.Tensor") -> "torch.Tensor":
    """Local rotations (N, 15, 3, 3) of the 15 humanoid bodies from SMPL ones (N, 24, 3, 3).

    Each body's rotation is the product, parent joint first, of its joints' local rotations.
    """
    import torch

    identity = torch.eye(3, dtype=local.dtype, device=local.device).expand(len(local), 1, 3, 3)
    table = _amp15_joint_table(local.device)
    factors = torch.cat([local, identity], dim=1).index_select(1, table.flatten()).unflatten(1, table.shape)
    product = factors[:, :, 0]
    for column in range(1, table.shape[1]):
        product = product @ factors[:, :, column]
    return product


#: ``amp15_euler`` writes an angle within this many radians above -pi as its +pi equivalent (see
#: :func:`unwrap_near_minus_pi`).
EULER_WRAP_TOL = 1e-3


def unwrap_near_minus_pi(angles: "torch.Tensor") -> "torch.Tensor":
    """Euler angles with those in (-pi, -pi + EULER_WRAP_TOL) moved up by 2 pi, so that range is (-pi + tol, pi + tol].

    An elbow bent past 90 degrees is a turn about one axis that Euler ``"xyz"`` writes with both
    outer angles at +-pi exactly, the sign set by rounding: computed from a simulator's float32
    state and from the canonical pose, the same bend came out 2 pi apart (52 of 128 random
    humanoid poses). Moving the cut off +-pi puts such rotations on one side, whichever way
    they were computed; only angles within ``EULER_WRAP_TOL`` (0.06 degrees) of -pi change.
    """
    import torch

    return torch.where(angles < -math.pi + EULER_WRAP_TOL, angles + 2 * math.pi, angles)


#: scipy's gimbal lock: the middle Euler angle within this many radians of +-pi/2 (measured on scipy 1.17).
SCIPY_LOCK_TOL = 1e-7


def scipy_gimbal_lock(rotations: "torch.Tensor", angles: "torch.Tensor") -> "torch.Tensor":
    """Euler ``"xyz"`` angles (..., 3) of ``rotations`` (..., 3, 3) with scipy's choice at gimbal lock.

    Where the middle angle is within :data:`SCIPY_LOCK_TOL` of +-pi/2 only the outer angles'
    difference (or sum) is defined; scipy's ``as_euler`` then sets the last angle to 0 and
    gives the whole turn to the first, ``atan2(-R[1, 2], R[1, 1])``. Elsewhere ``angles`` as given.
    Used by the ``grove_*`` encodings, whose models saw scipy's values (an exactly bent 90-degree
    elbow is at the lock: the two ways of writing it moved a released model's output by 0.1).
    """
    import torch

    lock = (math.pi / 2 - angles[..., 1].abs()) <= SCIPY_LOCK_TOL
    first = torch.atan2(-rotations[..., 1, 2], rotations[..., 1, 1])
    locked = torch.stack([first, angles[..., 1], torch.zeros_like(first)], -1)
    return torch.where(lock[..., None], locked, angles)


def encode_rotations(rotations: "torch.Tensor", encoding: str, root_height: "torch.Tensor | None" = None) -> "torch.Tensor":
    """The encoding from local rotation matrices in torch (any device, batched; for simulators).

    Args:
        rotations: (N, J, 3, 3) local rotations: J = 24 SMPL joints for ``smpl24_*``
            encodings, J = 15 humanoid bodies (AMP15_BODY_NAMES order, already composed as in
            the module docstring) for ``amp15_*`` encodings.
        encoding: a name from ENCODINGS.
        root_height: (N,) pelvis height, needed by the ``*_height`` encodings.

    Returns (N, dim) in the rotations' dtype; the last step of :func:`encode_poses_torch`, so
    it equals ``encode_poses`` of the same poses (Euler via ``atan2``/``asin``: scipy's
    ``as_euler("xyz")`` convention away from gimbal lock, |y| = 90 deg).
    """
    import torch

    spec = get_encoding(encoding)
    joints = spec.num_rotations
    if rotations.ndim != 4 or rotations.shape[1:] != (joints, 3, 3):
        raise EncodingError(f"rotations: expected shape (N, {joints}, 3, 3) for {encoding!r}, found {tuple(rotations.shape)}")
    if spec.root_frame == "zup":
        to_zup = torch.tensor(Y_UP_TO_Z_UP, dtype=rotations.dtype, device=rotations.device)
        rotations = torch.cat([to_zup @ rotations[:, :1], rotations[:, 1:]], dim=1)
    if spec.joints is not None:
        rotations = rotations[:, list(spec.joints)]
    if spec.rotation == "rot6d":
        values = matrix_to_rot6d(rotations)
    else:
        values = matrix_to_euler(rotations, "xyz")
        if spec.scipy_lock:
            values = scipy_gimbal_lock(rotations, values)
        if spec.bodies == "amp15":
            values = unwrap_near_minus_pi(values)
    columns = [values.reshape(len(rotations), -1)]
    if spec.uses_height:
        if root_height is None:
            raise EncodingError(f"root_height: encoding {encoding!r} needs the pelvis height, found none")
        columns.append(root_height.reshape(-1, 1).to(values.dtype))
    return torch.cat(columns, dim=1)


@lru_cache(maxsize=1)
def _pelvis_rest_height() -> float:
    """Height of the neutral body's pelvis at zero ``transl``: root height = ``transl[:, 1]`` + this.

    The definition of :func:`pose2clip.formats.canonical.root_height`, here for tensors.
    """
    return float(rest_joints()[0, 1])


def _field(poses: PoseMapping, key: str, device: "torch.device | str | None") -> "torch.Tensor":
    """One pose field as a float64 tensor on ``device`` (None: where it is; numpy goes to the CPU)."""
    import torch

    value = poses[key]
    if not isinstance(value, torch.Tensor):
        array = np.asarray(value, np.float64)
        value = torch.from_numpy(array if array.flags.writeable else array.copy())  # torch wants writable memory
    return value.to(device=device, dtype=torch.float64)


def _pose_tensors(poses: PoseSequence | PoseMapping, device: "torch.device | str | None"
                  ) -> tuple["torch.Tensor", "torch.Tensor", "torch.Tensor | None"]:
    """root_orient (N,3), body_pose (N,21,3) and root height (N,) or None: float64, batched, on device."""
    if isinstance(poses, PoseSequence):
        poses = {"root_orient": poses.root_orient, "body_pose": poses.body_pose, "transl": poses.transl}
    for key in ("root_orient", "body_pose"):
        if key not in poses:
            raise EncodingError(f"poses: field {key!r}: expected an array, found nothing (keys {sorted(poses)})")
    root = _field(poses, "root_orient", device)
    body = _field(poses, "body_pose", root.device)
    if root.ndim == 1:
        root, body = root[None], body[None]
    n = root.shape[0]
    if root.shape != (n, 3):
        raise EncodingError(f"poses: field 'root_orient': expected shape (N, 3), found {tuple(root.shape)}")
    if body.shape not in ((n, NUM_BODY_JOINTS, 3), (n, NUM_BODY_JOINTS * 3)):
        raise EncodingError(f"poses: field 'body_pose': expected shape ({n}, 21, 3), found {tuple(body.shape)}")
    return root, body.reshape(n, NUM_BODY_JOINTS, 3), _height(poses, n, root.device)


def _height(poses: PoseMapping, n: int, device: "torch.device") -> "torch.Tensor | None":
    """Root height (N,) from ``root_height``, else from canonical ``transl``; None without either."""
    if "root_height" in poses:
        key, height = "root_height", _field(poses, "root_height", device).reshape(-1)
    elif "transl" in poses:
        transl = _field(poses, "transl", device)
        if transl.shape[-1:] != (3,):
            raise EncodingError(f"poses: field 'transl': expected shape ({n}, 3), found {tuple(transl.shape)}")
        key, height = "transl", transl.reshape(-1, 3)[:, 1] + _pelvis_rest_height()
    else:
        return None
    if height.shape != (n,):
        raise EncodingError(f"poses: field {key!r}: expected {n} values (one per pose), found {height.shape[0]}")
    return height


def hand_slot_rotvecs(poses: PoseSequence | PoseMapping, n: int, device: "torch.device") -> "torch.Tensor | None":
    """(N, 2, 3) float64: the first two ``hand_pose`` joints, what the GROVE authors' data held as SMPL joints 22/23.

    None when the poses carry no ``hand_pose`` (a PoseSequence without hands, a mapping without the key).
    """
    hands = poses.hand_pose if isinstance(poses, PoseSequence) else poses.get("hand_pose")
    if hands is None:
        return None
    hands = _field({"hand_pose": hands}, "hand_pose", device)
    if n == 1 and hands.ndim == 2 and hands.shape[0] != 1:  # one pose's (J, 3)
        hands = hands[None]
    per_pose = hands[0].numel() if len(hands) else 0
    if hands.ndim < 2 or hands.shape[0] != n or per_pose % 3 or per_pose < 6:
        raise EncodingError(f"poses: field 'hand_pose': expected shape ({n}, J, 3) with J >= 2, "
                            f"found {tuple(hands.shape)}")
    return hands.reshape(n, -1, 3)[:, :2]


def _local_rotations(root: "torch.Tensor", body: "torch.Tensor", bodies: str) -> "torch.Tensor":
    """SMPL local rotations (N, 24, 3, 3), composed into the 15 humanoid bodies' for ``bodies="amp15"``."""
    local = smpl_local_rotations(root, body)
    return amp15_rotations(local) if bodies == "amp15" else local


def pose_rotations(poses: PoseSequence | PoseMapping, bodies: str = "amp15",
                   device: "torch.device | str | None" = None) -> "torch.Tensor":
    """Local rotation matrices of canonical poses, float64, on ``device``: what the encodings write.

    ``bodies="smpl24"``: (N, 24, 3, 3), each SMPL joint relative to its parent; ``"amp15"``:
    (N, 15, 3, 3), the humanoid bodies of :data:`AMP15_BODY_NAMES` (the module docstring).
    ``poses`` and ``device`` as for :func:`encode_poses_torch`.
    """
    if bodies not in ("smpl24", "amp15"):
        raise EncodingError(f"bodies: expected 'smpl24' or 'amp15', found {bodies!r}")
    root, body, _ = _pose_tensors(poses, device)
    return _local_rotations(root, body, bodies)


def encode_poses_torch(poses: PoseSequence | PoseMapping, encoding: str,
                       device: "torch.device | str | None" = None) -> "torch.Tensor":
    """Encode canonical poses as float32 tensors (N, dim) of the named encoding, all in torch.

    Args:
        poses: a PoseSequence, or a mapping with ``root_orient (N,3)``, ``body_pose (N,21,3)``
            and, for encodings with height, ``root_height (N,)`` or canonical ``transl (N,3)``;
            numpy arrays or torch tensors. A single pose (``root_orient (3,)``) gives one row.
        encoding: a name from :data:`ENCODINGS`.
        device: where to compute; default where ``root_orient`` is (the CPU for numpy).

    Axis-angle -> rotation matrices (:func:`pose2clip.rotations.axis_angle_to_matrix`) -> the amp15 composition
    where needed -> :func:`encode_rotations`, computed in float64 (Euler angles near gimbal
    lock need it: float32 is off by about 1e-4 within 1e-3 rad of it) and returned as float32.
    The device must support float64 (CPU and CUDA do; Apple's MPS does not).
    """
    import torch

    spec = get_encoding(encoding)
    root, body, height = _pose_tensors(poses, device)
    if spec.uses_height and height is None:
        raise EncodingError(
            f"poses: field 'root_height': encoding {encoding!r} needs 'root_height' or 'transl', found neither"
        )
    local = _local_rotations(root, body, spec.bodies)
    hands = hand_slot_rotvecs(poses, len(root), root.device) if spec.hand_slots else None
    if hands is not None:
        local = torch.cat([local[:, :22], axis_angle_to_matrix(hands)], dim=1)
    return encode_rotations(local, encoding, height).to(torch.float32)


def encode_poses(poses: PoseSequence | PoseMapping, encoding: str) -> np.ndarray:
    """Encode canonical poses as float32 numpy vectors (N, dim): :func:`encode_poses_torch` on the CPU."""
    return encode_poses_torch(poses, encoding, "cpu").numpy()
