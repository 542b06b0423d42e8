"""poselib ``SkeletonMotion`` files (the AMP / ASE / CALM humanoid motion libraries), read into SMPL.

A file is ``np.save`` of a pickled ``OrderedDict``::

    rotation                 {"arr": (T, J, 4) float32 local quaternions x y z w, "context": {...}}
    root_translation         {"arr": (T, 3)}
    global_velocity          {"arr": (T, J, 3)}     (not needed here)
    global_angular_velocity  {"arr": (T, J, 3)}     (not needed here)
    skeleton_tree            {"node_names": [J names], "parent_indices": {"arr": (J,)},
                              "local_translation": {"arr": (J, 3)}}
    is_local                 True (False: ``rotation`` holds world rotations)
    fps                      frames per second
    __name__                 "SkeletonMotion"

It is read **without unpickling anything but arrays**: a restricted unpickler accepts only
``collections.OrderedDict`` and NumPy's array and dtype reconstruction; any other global named
in the pickle (a class, a function) refuses the file, and nothing of it is run.

Forward kinematics: a body's world rotation is its parent's times its local rotation; it sits
at its parent's position plus the parent's world rotation applied to its local translation;
the root at ``root_translation``. The AMP humanoid (15 bodies, grove_rl's humanoid15: pelvis,
torso, head, upper and lower arms, hands, thighs, shins, feet) is mapped onto SMPL by the
shipped map ``amp_humanoid``; other skeletons are recognised (``rig_recognition``). The world
is z-up in metres (found from the motion, as for BVH).
"""

from __future__ import annotations

import io
import os
import pickle
from pathlib import Path

import numpy as np
from numpy.lib import format as npy_format
from scipy.spatial.transform import Rotation

from pose2clip.formats.canonical import PoseSequence
from pose2clip.formats.errors import PoseDataError
from pose2clip.sources.joint_maps import JointMap
from pose2clip.sources.orientation import orient
from pose2clip.sources.retarget import SkeletonMotion, resolve_joints, retarget_sequence
from pose2clip.sources.rig_recognition import select_joint_map

EXPECTED = "a poselib SkeletonMotion .npy file (np.save of its OrderedDict)"
ALLOWED_GLOBALS = {
    ("collections", "OrderedDict"),
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
}


class _ArraysOnly(pickle.Unpickler):
    """An unpickler that builds dicts, lists, numbers, strings and NumPy arrays, and nothing else."""

    def find_class(self, module: str, name: str):
        if (module, name) not in ALLOWED_GLOBALS:
            raise pickle.UnpicklingError(f"{module}.{name}")
        return super().find_class(module, name)


def read_skeleton_motion(path: str | os.PathLike) -> dict:
    """The OrderedDict of a poselib SkeletonMotion file; PoseDataError for anything else."""
    path = Path(path)
    with open(path, "rb") as f:
        try:
            version = npy_format.read_magic(f)
            read_header = npy_format.read_array_header_1_0 if version == (1, 0) else npy_format.read_array_header_2_0
            shape, _, dtype = read_header(f)
        except ValueError as exc:
            raise PoseDataError(str(path), "file", EXPECTED, f"no .npy header ({exc})") from None
        if dtype != object or shape != ():
            raise PoseDataError(str(path), "file", EXPECTED, f"an array of {dtype} and shape {shape}")
        try:
            value = _ArraysOnly(io.BytesIO(f.read())).load()
        except pickle.UnpicklingError as exc:
            raise PoseDataError(str(path), "file", f"{EXPECTED}, holding only arrays",
                                f"a pickle that names {exc} (refused; nothing of it was run)") from None
        except (EOFError, ValueError, TypeError, AttributeError) as exc:
            raise PoseDataError(str(path), "file", EXPECTED, f"a broken pickle ({exc})") from None
    data = value.item() if isinstance(value, np.ndarray) else value
    if not isinstance(data, dict) or data.get("__name__") != "SkeletonMotion":
        name = data.get("__name__") if isinstance(data, dict) else type(data).__name__
        raise PoseDataError(str(path), "__name__", "'SkeletonMotion'", repr(name))
    return data


def _arr(path: Path, data: dict, key: str, shape: tuple) -> np.ndarray:
    """A tensor entry ``{"arr": ...}`` of the given shape (None: any length)."""
    entry = data.get(key)
    arr = entry.get("arr") if isinstance(entry, dict) else None
    if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "fiu":
        raise PoseDataError(str(path), key, "a numeric array {'arr': ...}", repr(type(arr).__name__))
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        raise PoseDataError(str(path), key, f"shape {tuple('T' if s is None else s for s in shape)}", f"{arr.shape}")
    arr = arr.astype(np.float64)
    if not np.isfinite(arr).all():
        raise PoseDataError(str(path), key, "finite values", "NaN/Inf")
    return arr


def poselib_forward_kinematics(path: str | os.PathLike) -> SkeletonMotion:
    """World positions and rotations of every body of a SkeletonMotion file (its z-up world, metres)."""
    path = Path(path)
    data = read_skeleton_motion(path)
    tree = data.get("skeleton_tree")
    names = tree.get("node_names") if isinstance(tree, dict) else None
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise PoseDataError(str(path), "skeleton_tree.node_names", "a list of body names", repr(names))
    j = len(names)
    parents = _arr(path, tree, "parent_indices", (j,)).astype(int)
    if parents[0] != -1 or any(not 0 <= p < i for i, p in enumerate(parents) if i):
        raise PoseDataError(str(path), "skeleton_tree.parent_indices", "-1 then each body's parent before it",
                            repr(parents.tolist()))
    offsets = _arr(path, tree, "local_translation", (j, 3))
    quats = _arr(path, data, "rotation", (None, j, 4))
    root = _arr(path, data, "root_translation", (len(quats), 3))
    if len(quats) == 0:
        raise PoseDataError(str(path), "rotation", "at least one frame", "0 frames")
    fps = data.get("fps")
    if not isinstance(fps, (int, float, np.number)) or not np.isfinite(fps) or fps <= 0:
        raise PoseDataError(str(path), "fps", "a positive frame rate", repr(fps))
    norms = np.linalg.norm(quats, axis=-1)
    if (norms < 1e-6).any():
        raise PoseDataError(str(path), "rotation", "unit quaternions (x y z w)", "a zero quaternion")
    given = Rotation.from_quat(quats.reshape(-1, 4)).as_matrix().reshape(len(quats), j, 3, 3)
    t = len(quats)
    is_local = bool(data.get("is_local", True))
    rotations, positions, rest = np.empty((t, j, 3, 3)), np.empty((t, j, 3)), np.empty((j, 3))
    for i in range(j):
        p = parents[i]
        if p < 0:
            rotations[:, i], positions[:, i], rest[i] = given[:, i], root, offsets[i]
            continue
        rotations[:, i] = rotations[:, p] @ given[:, i] if is_local else given[:, i]
        positions[:, i] = positions[:, p] + np.einsum("tij,j->ti", rotations[:, p], offsets[i])
        rest[i] = rest[p] + offsets[i]
    return SkeletonMotion(tuple(names), tuple(int(p) for p in parents), rest, positions, rotations, float(fps),
                          str(path))


def load_poselib(
    path: str | os.PathLike,
    joint_map: str | os.PathLike | JointMap | None = None,
    up: str | None = None,
    source: str = "poselib",
    step: int = 1,
    keep_implausible: bool = False,
) -> list[PoseSequence]:
    """Load a poselib SkeletonMotion ``.npy`` file as one canonical SMPL sequence.

    Args:
        path: the motion file.
        joint_map: a map made for poselib skeletons, or None: ``amp_humanoid`` when the bodies
            are the AMP humanoid's, else the skeleton recognised from its shape.
        up: the world's up axis, or None to find it from the motion (poselib's is z).
        source: the provenance source name.
        step: keep every ``step``-th frame.
        keep_implausible: keep a sequence that fails the plausibility gate (its import report says so).
    """
    path = Path(path)
    motion = poselib_forward_kinematics(path)
    frame = np.arange(len(motion))[::step]
    motion = motion.every(step)
    jmap, found = select_joint_map(motion, joint_map, "poselib")
    motion, report = orient(motion, resolve_joints(motion, jmap), up, 1.0)
    report = found | report | {"notes": []}
    sequence = path.name.removesuffix(".npy")
    return [retarget_sequence(motion, jmap, source, sequence, frame=frame, keep_implausible=keep_implausible,
                              report=report)]
