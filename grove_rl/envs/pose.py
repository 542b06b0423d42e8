"""Pose adapter for the 15-body humanoid: each body's rotation relative to its parent.

At the rest pose every humanoid15 body frame is aligned with the world, so a body's rotation
relative to its parent *is* its joint rotation: identity at rest. For bodies with several
hinges MuJoCo composes them in the order the MJCF lists them (x, then y, then z), so the
relative rotation is ``Rx(a) @ Ry(b) @ Rz(c)`` -- intrinsic X-Y-Z Euler angles (scipy's
``"XYZ"``). The pelvis's "parent" is the world.
"""

from __future__ import annotations

import torch

from grove_rl.envs.body_state import BodyState, quat_to_matrix
from grove_rl.envs.embodiments import HUMANOID15_BODIES

#: Parent of each humanoid15 body, by index into HUMANOID15_BODIES (-1: the world).
HUMANOID15_PARENTS = (-1, 0, 1, 1, 3, 4, 1, 6, 7, 0, 9, 10, 0, 12, 13)


def local_rotations(state: BodyState, parents: tuple[int, ...] = HUMANOID15_PARENTS) -> torch.Tensor:
    """Rotation matrices (N, B, 3, 3) of each body relative to its parent (the world for -1)."""
    if len(parents) != len(state.body_names):
        raise ValueError(f"{len(parents)} parents for {len(state.body_names)} bodies")
    world = quat_to_matrix(state.quat)
    parent_index = torch.tensor([max(p, 0) for p in parents])
    parent_rot = world[:, parent_index]
    is_root = torch.tensor([p < 0 for p in parents])
    parent_rot[:, is_root] = torch.eye(3, dtype=world.dtype)
    return parent_rot.transpose(-1, -2) @ world


__all__ = ["HUMANOID15_BODIES", "HUMANOID15_PARENTS", "local_rotations"]
