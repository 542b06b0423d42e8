"""The up axis and length unit of a mocap file, found from its motion.

Up: over the motion, the direction from the feet (the mapped ankles and feet) to the head (or
the highest mapped trunk joint) is averaged; the world axis nearest it, with its sign, is the
file's up axis (``y``, ``z``, ``-y``, ``x``, ...). A motion whose mean head-over-feet direction
lies more than ``MAX_TILT_DEG`` from every axis (a figure lying down throughout) cannot tell,
and an explicit ``up`` is then required. An explicit ``up`` that the motion contradicts is an
error naming both.

A quadruped rigged with a person's names is refused rather than stood up on its hind legs: its
trunk runs across its legs at rest and over the motion (``trunk_leg_angle``).

Unit: the skeleton's standing height (head over feet, high over the motion) in file units,
against a person's (about 1.7 m): metres, decimetres, centimetres, millimetres
or inches, whichever puts the height nearest. Canonical poses do not depend on the unit (the
retargeting uses directions); the import report names it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from pose2clip.formats.canonical import Z_UP_TO_Y_UP
from pose2clip.formats.errors import PoseDataError
from pose2clip.sources.joint_maps import BODY_JOINTS
from pose2clip.sources.retarget import resolve_joints
from pose2clip.sources.rig_recognition import recognise

MAX_TILT_DEG = 50.0
MIN_TRUNK_LEG_DEG = 120.0  # trunk to legs (trunk_leg_angle) below this: not a figure standing on its legs
AXES = {"x": (0, 1.0), "y": (1, 1.0), "z": (2, 1.0), "-x": (0, -1.0), "-y": (1, -1.0), "-z": (2, -1.0)}
UNITS = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "inch": 0.0254}
PERSON_HEIGHT = 1.7  # metres
_TOPS = ("head", "neck", "spine3", "spine2")
_FEET = ("left_ankle", "right_ankle", "left_foot", "right_foot")


def to_y_up(axis: str) -> Rotation:
    """The rotation taking a world whose up axis is ``axis`` to the y-up world."""
    if axis == "z":
        return Z_UP_TO_Y_UP
    k, sign = AXES[axis]
    up = np.zeros(3)
    up[k] = sign
    if axis == "-y":
        return Rotation.from_euler("z", 180, degrees=True)
    rotation, _ = Rotation.align_vectors([[0.0, 1.0, 0.0]], [up])
    return rotation


def _top_and_feet(index: dict[int, int]) -> tuple[int | None, list[int]]:
    top = next((index[BODY_JOINTS.index(n)] for n in _TOPS if BODY_JOINTS.index(n) in index), None)
    feet = [index[BODY_JOINTS.index(n)] for n in _FEET if BODY_JOINTS.index(n) in index]
    return top, feet


def head_over_feet(positions: np.ndarray, index: dict[int, int]) -> np.ndarray | None:
    """Per-frame vectors (T, 3) from the feet's midpoint to the head; None without both mapped."""
    top, feet = _top_and_feet(index)
    if top is None or not feet:
        return None
    return positions[:, top] - positions[:, feet].mean(axis=1)


def trunk_leg_angle(positions: np.ndarray, index: dict[int, int]) -> float | None:
    """The median over the motion of the angle (degrees) between the trunk (pelvis to the top mapped trunk
    joint) and the legs (hips to ankles, both sides averaged); None without them mapped.

    A person's trunk rises from the legs: about 180 standing and walking, 135 seated; a quadruped's
    spine runs across its legs (90).
    """
    top, _ = _top_and_feet(index)
    legs = [(BODY_JOINTS.index(f"{side}_hip"), BODY_JOINTS.index(f"{side}_ankle")) for side in ("left", "right")]
    if top is None or 0 not in index or any(h not in index or a not in index for h, a in legs):
        return None
    trunk = positions[:, top] - positions[:, index[0]]
    down = sum(positions[:, index[a]] - positions[:, index[h]] for h, a in legs)
    cos = np.sum(trunk * down, -1) / np.maximum(np.linalg.norm(trunk, axis=-1) * np.linalg.norm(down, axis=-1), 1e-12)
    return float(np.degrees(np.arccos(np.median(np.clip(cos, -1, 1)))))


def _refuse_a_quadruped(motion, index: dict[int, int]) -> None:
    """PoseDataError on field ``up`` when the trunk runs across the legs both at rest and over the motion.

    A quadruped's rig named as a person's (ganimator's elephant, rigged with 3ds Max Biped names)
    would otherwise be stood up on its hind legs by the head-over-feet up axis. A person's rest pose has the trunk
    rising from the legs (T- or A-pose: about 180 degrees) or, in rigs whose bones all lie along one
    axis (Bandai Namco, LAFAN1), along them (about 0); a person sitting with the legs forward
    does so only in the motion.
    """
    rest = trunk_leg_angle(motion.rest[None], index)
    moving = trunk_leg_angle(motion.positions, index)
    if rest is None or moving is None:
        return
    if all(180 - MIN_TRUNK_LEG_DEG < angle < MIN_TRUNK_LEG_DEG for angle in (rest, moving)):
        raise PoseDataError(
            motion.file, "up", "a figure whose trunk rises from its legs at rest or in the motion "
            "(or options = { up = ... } to import it as it is)",
            f"the trunk {rest:.0f} degrees from the legs at rest and a median {moving:.0f} in the motion "
            "(a quadruped named as a person? standing its head over its feet would rear it up)",
        )


def detect_up(positions: np.ndarray, index: dict[int, int]) -> tuple[str | None, float]:
    """The up axis of a motion in its file's world and the angle (degrees) of the mean head-over-feet direction from it.

    Returns (None, angle) when no axis is within ``MAX_TILT_DEG`` or the joints are not mapped.
    """
    vectors = head_over_feet(positions, index)
    if vectors is None:
        return None, float("nan")
    norms = np.linalg.norm(vectors, axis=-1, keepdims=True)
    mean = (vectors / np.maximum(norms, 1e-12)).mean(axis=0)
    if np.linalg.norm(mean) < 1e-6:
        return None, 90.0
    mean /= np.linalg.norm(mean)
    k = int(np.argmax(np.abs(mean)))
    axis = ("-" if mean[k] < 0 else "") + "xyz"[k]
    angle = float(np.degrees(np.arccos(np.clip(abs(mean[k]), -1, 1))))
    return (axis if angle <= MAX_TILT_DEG else None), angle


def resolve_up(path: str, positions: np.ndarray, index: dict[int, int], declared: str | None) -> tuple[str, str]:
    """The up axis to use and how it was found ("detected", "declared", "assumed"); PoseDataError on a contradiction.

    ``declared`` is the loader's ``up`` option (None or "auto": detect).
    """
    if declared not in (None, "auto") and declared not in AXES:
        raise PoseDataError(path, "up", f"one of {sorted(AXES)} or 'auto'", repr(declared))
    detected, angle = detect_up(positions, index)
    if head_over_feet(positions[:1], index) is None:  # the map names no head or no feet: nothing to check
        if declared in (None, "auto"):
            return "y", "assumed (the map names no head or feet)"
        return declared, "declared"
    if declared in (None, "auto"):
        if detected is None:
            raise PoseDataError(
                path, "up", "a motion whose head stands over its feet along one axis (or options = { up = \"y\" })",
                f"a mean head-over-feet direction {angle:.0f} degrees from the nearest axis",
            )
        return detected, "detected"
    if detected is not None and detected != declared:
        raise PoseDataError(
            path, "up", f"the declared up axis {declared!r}",
            f"a motion whose head stands over its feet along {detected!r} ({angle:.0f} degrees off)",
        )
    return declared, "declared"


def detect_unit(positions: np.ndarray, index: dict[int, int], up: str) -> tuple[str, float]:
    """The length unit of the file (a key of ``UNITS``) and the standing height in file units.

    The height is the 90th percentile over the motion of the head's height over the feet (the
    rest pose is no guide: some rigs' rest poses do not stand).
    """
    k, sign = AXES[up]
    vectors = head_over_feet(positions, index)
    height = 0.0 if vectors is None else float(np.percentile(sign * vectors[:, k], 90))
    if height <= 0:
        return "unknown", height
    # the head joint sits below the top of the head: about 0.9 of the height
    metres = {unit: height * scale / 0.9 for unit, scale in UNITS.items()}
    unit = min(metres, key=lambda u: abs(np.log(metres[u] / PERSON_HEIGHT)))
    return unit, height


def orient(motion, index: dict[int, int], up: str | None, length_scale: float | None) -> tuple:
    """A ``SkeletonMotion`` in file units and axes turned y-up and into metres, and the report of both.

    Args:
        motion: the file's forward kinematics in its own units and axes.
        index: the source joint of each mapped SMPL joint (to find head and feet; when the map
            names neither, the skeleton's recognised ones are used).
        up: the declared up axis, or None / "auto" to find it (``resolve_up``).
        length_scale: metres per file unit, or None to take the unit found (``detect_unit``).
    """
    if head_over_feet(motion.positions[:1], index) is None:  # a partial map: find head and feet from the shape
        try:
            index = resolve_joints(motion, recognise(motion)[0])
        except PoseDataError:
            pass
    if up in (None, "auto"):
        _refuse_a_quadruped(motion, index)
    axis, how = resolve_up(motion.file, motion.positions, index, up)
    unit, height = detect_unit(motion.positions, index, axis)
    scale = length_scale if length_scale is not None else UNITS.get(unit, 1.0)
    motion = replace(motion, rest=motion.rest * scale, positions=motion.positions * scale)
    if axis != "y":
        motion = motion.rotated(to_y_up(axis))
    report = {"up": axis, "up_from": how, "unit": unit, "height_in_file_units": round(height, 3),
              "metres_per_unit": scale}
    return motion, report
