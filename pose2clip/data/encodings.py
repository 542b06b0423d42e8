"""Pose encodings: the fixed-width vectors Pose2CLIP reads (docs/model.md).

Every encoding is computed from a canonical pose (``root_orient (3)``, ``body_pose (21,3)``
and the pelvis height, see :mod:`pose2clip.data.canonical`); all rotations are SMPL local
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
    The 15-body humanoid of grove_rl, in its body order. Each body's local rotation (relative
    to its parent body; the pelvis relative to the world) is the product, parent first, of the
    local rotations of the SMPL joints it spans (:data:`AMP15_SMPL_JOINTS`):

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
    grove_rl must give each simulated body's rotation relative to its parent body in the same
    frames (y-up, the body facing +z, its left at +x, rest pose = SMPL's T-pose) to produce the
    same vector; :func:`encode_rotations` turns such rotation matrices (torch) into the encoding.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from pose2clip.data.canonical import PoseSequence, root_height
from pose2clip.data.skeleton import NUM_BODY_JOINTS, joint_index, local_rotations

AMP15_BODY_NAMES: tuple[str, ...] = (
    "pelvis", "torso", "head",
    "right_upper_arm", "right_lower_arm", "right_hand",
    "left_upper_arm", "left_lower_arm", "left_hand",
    "right_thigh", "right_shin", "right_foot",
    "left_thigh", "left_shin", "left_foot",
)

#: Parent body of each body of the 15-body humanoid (None for the pelvis).
AMP15_PARENT_BODIES: dict[str, str | None] = {
    "pelvis": None, "torso": "pelvis", "head": "torso",
    "right_upper_arm": "torso", "right_lower_arm": "right_upper_arm", "right_hand": "right_lower_arm",
    "left_upper_arm": "torso", "left_lower_arm": "left_upper_arm", "left_hand": "left_lower_arm",
    "right_thigh": "pelvis", "right_shin": "right_thigh", "right_foot": "right_shin",
    "left_thigh": "pelvis", "left_shin": "left_thigh", "left_foot": "left_shin",
}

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

EULER_ORDER = "xyz"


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

    @property
    def num_rotations(self) -> int:
        """Rotations per pose: 24 or 15."""
        return 24 if self.bodies == "smpl24" else len(AMP15_BODY_NAMES)

    def from_rotations(self, local: np.ndarray) -> np.ndarray:
        """The rotation part (N, dim - height) from SMPL local rotations (N, 24, 3, 3)."""
        rotations = amp15_rotations(local) if self.bodies == "amp15" else local
        values = _euler(rotations) if self.rotation == "euler" else _rot6d(rotations)
        return values.reshape(len(local), -1)


def _euler(matrices: np.ndarray) -> np.ndarray:
    """Euler 'xyz' angles (..., 3) of rotation matrices (..., 3, 3)."""
    flat = matrices.reshape(-1, 3, 3)
    return Rotation.from_matrix(flat).as_euler(EULER_ORDER).reshape(*matrices.shape[:-2], 3)


def _rot6d(matrices: np.ndarray) -> np.ndarray:
    """The first two columns (..., 6) of rotation matrices (..., 3, 3): column 0, then column 1."""
    return np.concatenate([matrices[..., :, 0], matrices[..., :, 1]], axis=-1)


def amp15_rotations(local: np.ndarray) -> np.ndarray:
    """Local rotations (N, 15, 3, 3) of the 15 humanoid bodies from SMPL ones (N, 24, 3, 3)."""
    out = np.empty((local.shape[0], len(AMP15_BODY_NAMES), 3, 3))
    for b, body in enumerate(AMP15_BODY_NAMES):
        joints = [joint_index(j) for j in AMP15_SMPL_JOINTS[body]]
        rot = local[:, joints[0]]
        for j in joints[1:]:
            rot = rot @ local[:, j]
        out[:, b] = rot
    return out


ENCODINGS: dict[str, PoseEncoding] = {
    e.name: e
    for e in (
        PoseEncoding("smpl24_euler_height", 73, "smpl24", "euler", True,
                     "24 SMPL joints x Euler 'xyz' + root height (Pose2CLIP-M)"),
        PoseEncoding("smpl24_rot6d_height", 145, "smpl24", "rot6d", True, "24 SMPL joints x 6-D rotation + root height"),
        PoseEncoding("amp15_euler", 45, "amp15", "euler", False, "15 humanoid bodies x Euler 'xyz'"),
        PoseEncoding("amp15_rot6d", 90, "amp15", "rot6d", False, "15 humanoid bodies x 6-D rotation"),
    )
}


def get_encoding(name: str) -> PoseEncoding:
    """The encoding called ``name``; raises EncodingError listing the known names."""
    try:
        return ENCODINGS[name]
    except KeyError:
        raise EncodingError(f"unknown pose encoding {name!r}; expected one of {sorted(ENCODINGS)}") from None


def _pose_arrays(poses: PoseSequence | Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """root_orient (N,3), body_pose (N,21,3) and root height (N,) or None, with a batch axis."""
    if isinstance(poses, PoseSequence):
        poses = {"root_orient": poses.root_orient, "body_pose": poses.body_pose, "transl": poses.transl}
    for key in ("root_orient", "body_pose"):
        if key not in poses:
            raise EncodingError(f"poses: field {key!r}: expected an array, found nothing (keys {sorted(poses)})")
    root = np.asarray(poses["root_orient"], np.float64)
    body = np.asarray(poses["body_pose"], np.float64)
    single = root.ndim == 1
    if single:
        root, body = root[None], body[None]
    n = root.shape[0]
    if root.shape != (n, 3):
        raise EncodingError(f"poses: field 'root_orient': expected shape (N, 3), found {root.shape}")
    if body.shape not in ((n, NUM_BODY_JOINTS, 3), (n, NUM_BODY_JOINTS * 3)):
        raise EncodingError(f"poses: field 'body_pose': expected shape ({n}, 21, 3), found {body.shape}")
    height = None
    if "root_height" in poses:
        height = np.asarray(poses["root_height"], np.float64).reshape(-1)
    elif "transl" in poses:
        height = root_height(np.asarray(poses["transl"], np.float64).reshape(n, 3)).astype(np.float64)
    if height is not None and height.shape != (n,):
        raise EncodingError(f"poses: field 'root_height': expected shape ({n},), found {height.shape}")
    return root, body.reshape(n, NUM_BODY_JOINTS, 3), height


def encode_rotations(rotations: "torch.Tensor", encoding: str, root_height: "torch.Tensor | None" = None) -> "torch.Tensor":
    """The encoding from local rotation matrices in torch (any device, batched; for simulators).

    Args:
        rotations: (N, J, 3, 3) local rotations: J = 24 SMPL joints for ``smpl24_*``
            encodings, J = 15 humanoid bodies (AMP15_BODY_NAMES order, already composed as in
            the module docstring) for ``amp15_*`` encodings.
        encoding: a name from ENCODINGS.
        root_height: (N,) pelvis height, needed by the ``*_height`` encodings.

    Returns (N, dim) in the rotations' dtype, equal to ``encode_poses`` of the same poses
    (Euler via ``atan2``/``asin``: the scipy convention away from gimbal lock, |y| = 90 deg).
    """
    import torch

    spec = get_encoding(encoding)
    joints = spec.num_rotations
    if rotations.ndim != 4 or rotations.shape[1:] != (joints, 3, 3):
        raise EncodingError(f"rotations: expected shape (N, {joints}, 3, 3) for {encoding!r}, found {tuple(rotations.shape)}")
    if spec.rotation == "euler":
        r = rotations
        values = torch.stack([torch.atan2(r[..., 2, 1], r[..., 2, 2]),
                              torch.asin(torch.clamp(-r[..., 2, 0], -1.0, 1.0)),
                              torch.atan2(r[..., 1, 0], r[..., 0, 0])], dim=-1)
    else:
        values = torch.cat([rotations[..., :, 0], rotations[..., :, 1]], dim=-1)
    columns = [values.reshape(len(rotations), -1)]
    if spec.uses_height:
        if root_height is None:
            raise EncodingError(f"root_height: encoding {encoding!r} needs the pelvis height, found none")
        columns.append(root_height.reshape(-1, 1).to(values.dtype))
    return torch.cat(columns, dim=1)


def encode_poses(poses: PoseSequence | Mapping[str, np.ndarray], encoding: str) -> np.ndarray:
    """Encode canonical poses as float32 vectors (N, dim) of the named encoding.

    Args:
        poses: a PoseSequence, or a mapping with ``root_orient (N,3)``, ``body_pose (N,21,3)``
            and, for encodings with height, ``root_height (N,)`` or canonical ``transl (N,3)``.
            A single pose (``root_orient (3,)``) gives one row.
        encoding: a name from :data:`ENCODINGS`.
    """
    spec = get_encoding(encoding)
    root, body, height = _pose_arrays(poses)
    columns = [spec.from_rotations(local_rotations(root, body))]
    if spec.uses_height:
        if height is None:
            raise EncodingError(
                f"poses: field 'root_height': encoding {encoding!r} needs 'root_height' or 'transl', found neither"
            )
        columns.append(height[:, None])
    return np.concatenate(columns, axis=1).astype(np.float32)
