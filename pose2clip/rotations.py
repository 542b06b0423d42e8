"""Rotation conversions, the one place the project writes them (numpy and torch).

Conventions, everywhere in the project:

- Rotation matrices act on column vectors (``v' = R @ v``); batches lead: ``(..., 3, 3)``.
- Axis-angle (rotation vectors): ``(..., 3)``, the axis scaled by the angle in radians.
- Quaternions: MuJoCo's order, scalar first ``(w, x, y, z)``.
- Euler angles follow scipy's ``Rotation`` naming: three distinct letters, lower case for
  *extrinsic* rotations about the fixed axes (``"xyz"``: first about x, then y, then z, so
  ``R = Rz @ Ry @ Rx``), upper case for *intrinsic* ones about the rotating axes (``"XYZ"``:
  ``R = Rx @ Ry @ Rz``, the order in which MuJoCo composes the hinges of one body).
  :func:`matrix_to_euler` returns the first and last angle in (-pi, pi] and the middle one in
  [-pi/2, pi/2], as scipy does away from gimbal lock (middle angle +-pi/2).
- The heading of a y-up body facing +z (the canonical pose of :mod:`pose2clip.formats.canonical`)
  is its yaw about +y: :func:`remove_heading`.

Functions that take "arrays" accept numpy arrays (computed in float64) or torch tensors
(computed in the tensor's dtype, on its device, differentiable) and return the same kind;
torch is never imported by this module, only used when it is given. Where scipy's
``Rotation`` does the job on numpy it does (:func:`axis_angle_to_matrix`,
:func:`matrix_to_axis_angle`, :func:`matrix_to_quat`); the torch versions are written here.
"""

from __future__ import annotations

import math
import sys
from functools import lru_cache
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial.transform import Rotation

if TYPE_CHECKING:
    import torch

#: A numpy array or a torch tensor; functions return the kind they were given.
Array = Any

AXES = "xyz"


def _namespace(x: Array) -> ModuleType:
    """torch for a torch tensor, numpy otherwise (without importing torch)."""
    torch = sys.modules.get("torch")
    return torch if torch is not None and isinstance(x, torch.Tensor) else np


def _as_array(x: Array) -> tuple[Array, ModuleType]:
    """``x`` itself (a tensor) or as a float64 numpy array, and its namespace."""
    xp = _namespace(x)
    return (x if xp is not np else np.asarray(x, np.float64)), xp


def _axis_index(axis: str) -> int:
    try:
        return AXES.index(axis.lower())
    except ValueError:
        raise ValueError(f"axis must be one of 'x', 'y', 'z' (either case), got {axis!r}") from None


def _check_order(order: str, lengths: tuple[int, ...]) -> tuple[int, ...]:
    """Axis indices of an Euler order: distinct letters, all lower or all upper case."""
    valid = (order.islower() or order.isupper()) and len(set(order.lower())) == len(order) and len(order) in lengths
    if not valid or not set(order.lower()) <= set(AXES):
        raise ValueError(f"Euler order must be {' or '.join(map(str, lengths))} distinct letters of 'xyz', "
                         f"all lower case (extrinsic) or all upper case (intrinsic), got {order!r}")
    return tuple(_axis_index(a) for a in order)


def axis_rotation(axis: str, angle: Array) -> Array:
    """Rotation matrices (..., 3, 3) by ``angle`` (..., radians) about the x, y or z axis."""
    angle, xp = _as_array(angle)
    k = _axis_index(axis)
    p, q = (k + 1) % 3, (k + 2) % 3
    cos, sin = xp.cos(angle), xp.sin(angle)
    one, zero = xp.ones_like(angle), xp.zeros_like(angle)
    entries = [[zero] * 3 for _ in range(3)]
    entries[k][k] = one
    entries[p][p], entries[p][q], entries[q][p], entries[q][q] = cos, -sin, sin, cos
    return xp.stack([e for row in entries for e in row], -1).reshape(tuple(angle.shape) + (3, 3))


@lru_cache(maxsize=8)
def _skew_basis(device: "torch.device", dtype: "torch.dtype") -> "torch.Tensor":
    """(3, 9): ``v @ basis`` is the cross-product matrix ``[v]x`` of v, flattened row by row."""
    import torch

    with torch.inference_mode(False):  # a cached tensor must stay usable outside inference mode
        basis = torch.zeros(3, 3, 3, dtype=dtype)
        for k, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):  # [v]x[j, i] = -[v]x[i, j] = v[k]
            basis[k, i, j], basis[k, j, i] = -1.0, 1.0
        return basis.reshape(3, 9).to(device)


def axis_angle_to_matrix(rotvec: Array) -> Array:
    """Rotation matrices (..., 3, 3) of axis-angle vectors (..., 3).

    numpy: scipy's ``Rotation.from_rotvec``. torch (any device, batched, differentiable):
    Rodrigues' formula ``R = cos(t) I + sin(t)/t [v]x + (1 - cos(t))/t^2 v v^T`` with t = |v|,
    its two ratios written as ``sinc`` (``(1 - cos t)/t^2 = sinc(t/2)^2 / 2``), so nothing is
    divided by t and nothing cancels: exact identity at t = 0, full precision near 0 and at pi.
    """
    xp = _namespace(rotvec)
    if xp is np:
        rotvec = np.asarray(rotvec, np.float64)
        return Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(rotvec.shape + (3,))
    torch = xp
    angle = torch.linalg.vector_norm(rotvec, dim=-1, keepdim=True)[..., None]
    sin_ratio = torch.sinc(angle / math.pi)  # torch.sinc(x) = sin(pi x) / (pi x)
    cos_ratio = 0.5 * torch.sinc(angle / (2 * math.pi)) ** 2
    skew = (rotvec @ _skew_basis(rotvec.device, rotvec.dtype)).unflatten(-1, (3, 3))
    outer = rotvec[..., :, None] * rotvec[..., None, :]
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device)
    return torch.cos(angle) * eye + sin_ratio * skew + cos_ratio * outer


def matrix_to_axis_angle(matrix: Array) -> Array:
    """Axis-angle vectors (..., 3) of rotation matrices (..., 3, 3), angle in [0, pi].

    numpy: scipy's ``as_rotvec``. torch (any device, batched): the unit quaternion by
    Shepperd's method (computed from the largest of its four components, so precise for every
    rotation), w made non-negative, then ``2 atan2(|v|, w) v / |v|`` (``2 v / w`` as |v| -> 0).
    """
    xp = _namespace(matrix)
    if xp is np:
        matrix = np.asarray(matrix, np.float64)
        return Rotation.from_matrix(matrix.reshape(-1, 3, 3)).as_rotvec().reshape(matrix.shape[:-1])
    torch = xp
    m = matrix
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    size = torch.sqrt(torch.clamp(torch.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22,
                                               1 - m00 - m11 + m22], -1), min=0.0))
    d21, d02, d10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    s10, s02, s21 = m[..., 1, 0] + m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] + m[..., 1, 2]
    candidates = torch.stack([  # 4 * q * q_k for each choice of k: rows (w, x, y, z) * 4 q_k
        torch.stack([size[..., 0] ** 2, d21, d02, d10], -1),
        torch.stack([d21, size[..., 1] ** 2, s10, s02], -1),
        torch.stack([d02, s10, size[..., 2] ** 2, s21], -1),
        torch.stack([d10, s02, s21, size[..., 3] ** 2], -1),
    ], -2)
    best = size.argmax(-1, keepdim=True)
    quat = torch.take_along_dim(candidates, best[..., None], -2)[..., 0, :]
    quat = quat / (2 * torch.take_along_dim(size, best, -1).clamp(min=1e-12))
    quat = torch.where(quat[..., :1] < 0, -quat, quat)
    w, v = quat[..., :1], quat[..., 1:]
    norm = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    small = norm < 1e-12
    scale = torch.where(small, 2 / w.clamp(min=1e-12), 2 * torch.atan2(norm, w) / torch.where(small, 1.0, norm))
    return scale * v


def quat_to_matrix(quat: Array) -> Array:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) in MuJoCo's (w, x, y, z) order."""
    quat, xp = _as_array(quat)
    w, x, y, z = (quat[..., i] for i in range(4))
    rows = (
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    )
    return xp.stack(rows, -1).reshape(tuple(quat.shape[:-1]) + (3, 3))


def matrix_to_quat(matrix: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), (w, x, y, z) with w >= 0, of rotation matrices (..., 3, 3) (numpy, scipy)."""
    matrix = np.asarray(matrix, np.float64)
    quat = Rotation.from_matrix(matrix.reshape(-1, 3, 3)).as_quat(canonical=True, scalar_first=True)
    return quat.reshape(matrix.shape[:-2] + (4,))


def euler_to_matrix(angles: Array, order: str) -> Array:
    """Rotation matrices (..., 3, 3) of Euler angles (..., k) about the k (1 to 3) axes of ``order``.

    Upper case ``order`` (intrinsic): ``R = R_1 @ R_2 @ ...``; lower case (extrinsic): ``... @ R_2 @ R_1``.
    """
    angles, xp = _as_array(angles)
    _check_order(order, (1, 2, 3))
    if angles.shape[-1] != len(order):
        raise ValueError(f"Euler order {order!r} needs {len(order)} angles per rotation, got {angles.shape[-1]}")
    factors = [axis_rotation(axis, angles[..., i]) for i, axis in enumerate(order)]
    if order.islower():
        factors.reverse()
    product = factors[0]
    for factor in factors[1:]:
        product = product @ factor
    return product


def matrix_to_euler(matrix: Array, order: str) -> Array:
    """Euler angles (..., 3) of rotation matrices (..., 3, 3) in a three-axis order such as ``"xyz"``.

    Closed form (``atan2`` for the outer angles, ``asin`` for the middle one), scipy's
    ``as_euler`` convention away from gimbal lock; at the lock the split between the outer
    angles is arbitrary (use :func:`twist_angle` on the remainder where that matters).
    """
    matrix, xp = _as_array(matrix)
    axes = _check_order(order, (3,))
    intrinsic = order.isupper()
    i, j, k = axes if intrinsic else axes[::-1]  # extrinsic "abc" = intrinsic "CBA", angles reversed
    sign = 1.0 if (j - i) % 3 == 1 else -1.0  # +1 for the cyclic orders (XYZ, YZX, ZXY)
    first = xp.atan2(-sign * matrix[..., j, k], matrix[..., k, k])
    middle = xp.asin(xp.clip(sign * matrix[..., i, k], -1.0, 1.0))
    last = xp.atan2(-sign * matrix[..., i, j], matrix[..., i, i])
    return xp.stack([first, middle, last] if intrinsic else [last, middle, first], -1)


def matrix_to_rot6d(matrix: Array) -> Array:
    """The 6-D rotation representation (..., 6): the first two columns ``R[:, 0], R[:, 1]``."""
    matrix, xp = _as_array(matrix)
    return xp.concatenate([matrix[..., :, 0], matrix[..., :, 1]], -1)


def twist_angle(matrix: Array, axis: str) -> Array:
    """Angle (...,) of the rotation about ``axis`` nearest to ``matrix`` (..., 3, 3).

    Nearest in the geodesic (rotation-angle) sense: it maximises ``trace(R_axis(t)^T R)``,
    which is ``atan2(R[q,p] - R[p,q], R[p,p] + R[q,q])`` for the two other axes p, q. For a
    rotation about ``axis`` it is that rotation's angle.
    """
    matrix, xp = _as_array(matrix)
    k = _axis_index(axis)
    p, q = (k + 1) % 3, (k + 2) % 3
    return xp.atan2(matrix[..., q, p] - matrix[..., p, q], matrix[..., p, p] + matrix[..., q, q])


def aim_angle(matrix: Array, axis: str, direction: Array) -> Array:
    """Angle (...,) about ``axis`` that turns ``direction`` (3,) nearest to ``matrix @ direction``.

    The signed angle, about the axis, between the parts of ``direction`` and of its image
    ``d = R @ direction`` perpendicular to the axis: ``atan2(u . (v x d), v . d - (u . v)(u . d))``
    for the unit axis u and v = ``direction``. A one-hinge joint set to it points its segment
    (along ``direction``) as close as it can to where ``matrix`` points it; 0 where ``d`` lies
    along the axis.
    """
    matrix, xp = _as_array(matrix)
    v = np.asarray(direction, np.float64)
    d = sum(matrix[..., :, i] * float(v[i]) for i in range(3))  # R @ v, batched, in the matrix's namespace
    k = _axis_index(axis)
    p, q = (k + 1) % 3, (k + 2) % 3
    along = v[p] * d[..., q] - v[q] * d[..., p]  # u . (v x d) with u = e_k
    across = sum(d[..., i] * float(v[i]) for i in range(3)) - float(v[k]) * d[..., k]
    return xp.atan2(along, across)


def rotation_angle(matrix: Array) -> Array:
    """Rotation angle (...,) in [0, pi] of rotation matrices (..., 3, 3), precise near 0 and pi.

    ``atan2(|vee(R - R^T)| / 2, (trace R - 1) / 2)``; of ``A^T @ B`` it is the geodesic
    distance between A and B.
    """
    matrix, xp = _as_array(matrix)
    m = matrix
    vee = xp.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1)
    sin = 0.5 * xp.sqrt((vee * vee).sum(-1))
    cos = 0.5 * (m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2] - 1.0)
    return xp.atan2(sin, cos)


def remove_heading(matrix: Array) -> Array:
    """Rotations (..., 3, 3) of y-up bodies with their heading (yaw about +y) removed.

    The canonical pose's convention: the rotated +z (the body's forward direction) is turned
    about +y until it lies in the y-z half-plane of positive z, ``Ry(-yaw) @ R`` with
    ``yaw = atan2(f_x, f_z)`` for ``f = R @ e_z``.
    """
    matrix, xp = _as_array(matrix)
    yaw = xp.atan2(matrix[..., 0, 2], matrix[..., 2, 2])
    return axis_rotation("y", -yaw) @ matrix


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least rotation matrices (..., 3, 3) turning directions ``a`` onto ``b`` (..., 3) (numpy)."""
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    axis = np.cross(a, b)
    sin = np.linalg.norm(axis, axis=-1, keepdims=True)
    cos = np.sum(a * b, axis=-1, keepdims=True)
    # Opposite directions: turn half a circle about any axis perpendicular to a.
    helper = np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    perpendicular = np.cross(a, helper)
    perpendicular /= np.linalg.norm(perpendicular, axis=-1, keepdims=True)
    unit_axis = np.where(sin > 1e-9, axis / np.maximum(sin, 1e-12), perpendicular)
    return axis_angle_to_matrix(unit_axis * np.arctan2(sin, cos))
