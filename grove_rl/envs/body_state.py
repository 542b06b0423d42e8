"""Per-body state tensors that reward functions read, and quaternion helpers in torch.

``quat_to_matrix`` is :func:`pose2clip.rotations.quat_to_matrix`, re-exported here for reward code.

All quantities are in the world frame, z up, metres and radians:

- ``pos``     (N, B, 3): body frame origin.
- ``quat``    (N, B, 4): body frame orientation, scalar first (w, x, y, z).
- ``lin_vel`` (N, B, 3): linear velocity of the body frame origin.
- ``ang_vel`` (N, B, 3): angular velocity of the body.
- ``qpos`` (N, nq) and ``qvel`` (N, nv): MuJoCo's generalised coordinates.

``B`` indexes bodies in the embodiment's documented order (``body_names``).

A state is built from its tensors, ``BodyState(body_names, pos, quat, ...)``, or with
:meth:`BodyState.deferred` from a function that makes each tensor when it is first read (the
batched environment's states: a reward that reads only ``quat`` never pays for the others).
Either way it is a frozen dataclass (``dataclasses.replace`` works) and every field reads the same.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from pose2clip.rotations import quat_to_matrix


@dataclass(frozen=True)
class BodyState:
    """Batched body state of N environments; see the module docstring for frames and units."""

    body_names: tuple[str, ...]
    pos: torch.Tensor
    quat: torch.Tensor
    lin_vel: torch.Tensor
    ang_vel: torch.Tensor
    qpos: torch.Tensor
    qvel: torch.Tensor

    @classmethod
    def deferred(cls, body_names: tuple[str, ...], make: Callable[[str], torch.Tensor]) -> BodyState:
        """A state whose tensor fields are made by ``make(field_name)`` on their first read, then kept.

        ``make`` must give what the field would have held had the state been built eagerly: it
        is called at any later time, so it reads a copy of the step's data, not a live buffer.
        """
        state = object.__new__(cls)
        object.__setattr__(state, "body_names", body_names)
        object.__setattr__(state, "_make", make)
        return state

    def __getattr__(self, name: str) -> torch.Tensor:
        # Reached only for attributes not set: the tensor fields of a deferred state not read yet.
        make = self.__dict__.get("_make")
        if make is None or name not in _TENSOR_FIELDS:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        value = make(name)
        object.__setattr__(self, name, value)
        return value

    def __getstate__(self) -> dict[str, object]:
        """What a pickle or a copy holds: every field (a deferred state's tensors made now)."""
        return {name: getattr(self, name) for name in ("body_names", *_FIELD_ORDER)}

    def index(self, name: str) -> int:
        """Index of body ``name`` along the body axis."""
        try:
            return self.body_names.index(name)
        except ValueError:
            raise KeyError(f"no body named {name!r}; bodies are {list(self.body_names)}") from None

    def axis(self, name: str, which: int) -> torch.Tensor:
        """World direction (N, 3) of the body's local axis ``which`` (0 = x, 1 = y, 2 = z)."""
        return quat_axis(self.quat.select(1, self.index(name)), which)


_FIELD_ORDER = ("pos", "quat", "lin_vel", "ang_vel", "qpos", "qvel")
_TENSOR_FIELDS = frozenset(_FIELD_ORDER)


def _rotation_coefficients() -> np.ndarray:
    """``C`` (4, 4, 3, 3) with ``R(q) = I + sum_ij q_i q_j C[i, j]`` for unit quaternions (w, x, y, z).

    The terms of :func:`quat_to_matrix`'s formulas (``R[0, 2] = 2 (x z + w y)``, ``R[2, 2] =
    1 - 2 (x x + y y)``, ...), so a column computed from ``C`` rounds as that matrix does.
    """
    w, x, y, z = range(4)
    terms = {  # (row, col): [(coefficient, i, j), ...]
        (0, 0): [(-2, y, y), (-2, z, z)], (0, 1): [(2, x, y), (-2, w, z)], (0, 2): [(2, x, z), (2, w, y)],
        (1, 0): [(2, x, y), (2, w, z)], (1, 1): [(-2, x, x), (-2, z, z)], (1, 2): [(2, y, z), (-2, w, x)],
        (2, 0): [(2, x, z), (-2, w, y)], (2, 1): [(2, y, z), (2, w, x)], (2, 2): [(-2, x, x), (-2, y, y)],
    }
    coefficients = np.zeros((4, 4, 3, 3))
    for (row, col), products in terms.items():
        for c, i, j in products:
            coefficients[i, j, row, col] = c
    return coefficients


_ROTATION_COEFFICIENTS = _rotation_coefficients()
_FORMS: dict[tuple[tuple[float, ...], torch.dtype, torch.device], tuple[torch.Tensor, torch.Tensor]] = {}


def quat_rotate(quat: torch.Tensor, local: tuple[float, float, float]) -> torch.Tensor:
    """World vectors (..., 3) of the fixed body-frame vector ``local`` under rotations ``quat`` (..., 4).

    ``R(q) v`` is quadratic in q: one outer product and one small matrix product, a handful of
    tensor operations whatever the batch shape (a reward's cost is mostly per-operation overhead).
    """
    key = (local if isinstance(local, tuple) else tuple(local), quat.dtype, quat.device)
    forms = _FORMS.get(key)  # (0, 0, 1) and (0.0, 0.0, 1.0) are one key
    if forms is None:
        vec = np.asarray(key[0], dtype=np.float64)
        form = np.einsum("ijab,b->ija", _ROTATION_COEFFICIENTS, vec).reshape(16, 3)
        forms = _FORMS[key] = (torch.as_tensor(form, dtype=quat.dtype, device=quat.device),
                               torch.as_tensor(vec, dtype=quat.dtype, device=quat.device))
    form, offset = forms
    products = (quat.unsqueeze(-1) * quat.unsqueeze(-2)).flatten(-2)
    return products @ form + offset  # the offset added last, as in quat_to_matrix's "1 - 2 (...)"


_AXES = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def quat_axis(quat: torch.Tensor, which: int) -> torch.Tensor:
    """Column ``which`` of the rotation matrices of ``quat`` (..., 4): a local axis in world frame."""
    if which not in (0, 1, 2):
        raise ValueError(f"axis must be 0, 1 or 2, got {which}")
    return quat_rotate(quat, _AXES[which])


def rotate_to_local(quat: torch.Tensor, vec: torch.Tensor) -> torch.Tensor:
    """Express world vectors ``vec`` (..., 3) in the frames of rotations ``quat`` (..., 4)."""
    return (quat_to_matrix(quat).transpose(-1, -2) @ vec.unsqueeze(-1)).squeeze(-1)


__all__ = ["BodyState", "quat_axis", "quat_rotate", "quat_to_matrix", "rotate_to_local"]
