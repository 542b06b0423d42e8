"""Retargeting a posed mocap skeleton (BVH, ASF/AMC) onto SMPL's 22 body joints.

The loaders run their file's own forward kinematics and hand over a ``SkeletonMotion``: joint
names, parents, rest positions and, per frame, every joint's world position and world rotation
(y-up, metres). A joint map (``pose2clip.sources.joint_maps``) names the source joint that drives
each SMPL joint. Per SMPL joint j (docs/mocap.md gives the argument):

- the pelvis: its world rotation is the source root's, ``R_root(t) @ D``, with D the turn
  about the vertical between the two skeletons' rest hip lines (both rest poses stand upright
  in a y-up world; they may face different ways).
- where the skeleton's geometry disagrees with that declared rest (rigs whose rest pose does
  not stand like SMPL's: bones along +X or +Y), D is fitted to the geometry instead
  (``rest_geometry``; the plan marks the joint ``from_geometry``).
- a joint with a mapped child c whose bone has non-zero length in both skeletons (the first
  such child: spine3 aims at the neck, its collars follow): a constant rest correction ``D``
  is the least rotation taking SMPL's rest bone j->c onto the source's rest bone; the world
  rotation ``R_driver(t) @ D`` (the driver is the source joint just above c's joint, so its
  twist is kept) is then swung by the least rotation that lays SMPL's bone exactly along the
  source's posed segment j->c. Unmapped source joints between j and c are thereby folded
  into j.
- a joint without such a child (feet, head, wrists): ``R_source_j(t) @ D`` with D of its
  parent, so it turns as its source joint turns relative to its parent.
- an SMPL joint the map omits keeps its rest rotation relative to its parent.

SMPL local rotations are then ``R_parent^T R_j``. Source joints below a mapped leaf (fingers,
toes' ends, End Sites) are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from pose2clip.formats.canonical import PoseSequence, canonicalize
from pose2clip.formats.errors import PoseDataError
from pose2clip.rotations import rotation_between
from pose2clip.skeleton import SMPL_PARENTS, rest_joints, rest_offsets
from pose2clip.sources import plausibility
from pose2clip.sources.joint_maps import BODY_JOINTS, JointMap
from pose2clip.sources.rest_geometry import (
    AGREE_DEG,
    LEAF_AGREE_DEG,
    angle_deg,
    leaf_from_motion,
    limb_from_motion,
    pelvis_from_motion,
)

MIN_BONE = 1e-6  # metres; shorter source or SMPL bones cannot be aimed


@dataclass
class SkeletonMotion:
    """A source skeleton posed by its file's own forward kinematics (y-up, metres).

    ``parents[i] < i`` for every joint but the root (``-1``); ``rest (J, 3)`` holds the joint
    positions when every world rotation is the identity (the skeleton's declared rest pose);
    ``positions (T, J, 3)`` and ``rotations (T, J, 3, 3)`` are in the world.
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    rest: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    fps: float
    file: str

    def __len__(self) -> int:
        return len(self.positions)

    def every(self, step: int) -> "SkeletonMotion":
        """Every ``step``-th frame, starting with the first."""
        if not isinstance(step, int) or step < 1:
            raise ValueError(f"step must be a positive integer, got {step!r}")
        return replace(self, positions=self.positions[::step], rotations=self.rotations[::step])

    def rotated(self, rotation: Rotation) -> "SkeletonMotion":
        """The same motion in coordinates turned by ``rotation`` (e.g. z-up to y-up).

        Points turn by ``m`` and rotations change basis, ``m R m^T``, so the rest pose (all
        rotations identity) turns with the world and stays consistent with the positions.
        """
        m = rotation.as_matrix()
        return replace(
            self,
            rest=self.rest @ m.T,
            positions=self.positions @ m.T,
            rotations=m @ self.rotations @ m.T,
        )


@dataclass(frozen=True)
class JointPlan:
    """How one SMPL body joint is driven (see the module docstring)."""

    smpl: int
    source: int | None  # mapped source joint; None: keeps its rest rotation to its parent
    aim: int | None  # SMPL child whose bone is laid along the source's segment
    aim_source: int | None  # that child's source joint
    driver: int | None  # source joint whose world rotation is used
    correction: np.ndarray  # (3, 3) rest correction D
    from_geometry: bool = False  # D fitted to the skeleton's geometry (the declared rest pose disagreed)


def resolve_joints(motion: SkeletonMotion, joint_map: JointMap) -> dict[int, int]:
    """Source joint index per mapped SMPL joint; PoseDataError naming a joint the file lacks.

    A name matches exactly or after a namespace prefix (``mixamorig:Hips`` matches ``Hips``).
    Each mapped joint must lie below the source joint of its nearest mapped SMPL ancestor.
    """
    lookup = {name: i for i, name in enumerate(motion.names)}
    lookup |= {name.rsplit(":", 1)[-1]: i for i, name in enumerate(motion.names) if ":" in name}
    index: dict[int, int] = {}
    for j, smpl in enumerate(BODY_JOINTS):
        source = joint_map.joints.get(smpl)
        if source is None:
            continue
        if source not in lookup:
            missing = missing_joints(motion, joint_map)
            raise PoseDataError(
                motion.file, f"joint {source!r}",
                f"the joint that map {joint_map.name!r} ({joint_map.path}) names for SMPL {smpl!r}",
                f"no such joint (the map's joints {missing} are all missing); the file has {list(motion.names)}",
            )
        index[j] = lookup[source]
        ancestor = _mapped_ancestor(j, index)
        if ancestor is not None and _at_or_above(motion, index[j], index[ancestor]):
            raise PoseDataError(
                joint_map.path, f"joints.{smpl}",
                f"a joint that is not {motion.names[index[ancestor]]!r} (SMPL {BODY_JOINTS[ancestor]!r}) nor above it "
                f"in {motion.file}",
                repr(source),
            )
    return index


def missing_joints(motion: SkeletonMotion, joint_map: JointMap) -> list[str]:
    """The source joints a map names that the file lacks (all of them, in SMPL order)."""
    names = set(motion.names) | {name.rsplit(":", 1)[-1] for name in motion.names}
    return [source for source in joint_map.joints.values() if source not in names]


def _mapped_ancestor(j: int, index: dict[int, int]) -> int | None:
    p = SMPL_PARENTS[j]
    while p >= 0 and p not in index:
        p = SMPL_PARENTS[p]
    return p if p >= 0 else None


def _at_or_above(motion: SkeletonMotion, joint: int, ancestor: int) -> bool:
    """Whether ``joint`` is ``ancestor`` or one of its ancestors in the source skeleton.

    That is the one placement a map cannot mean: a joint may otherwise start anywhere,
    below its SMPL parent's joint or on a branch that leaves the spine lower down (many rigs
    hang the clavicles off a lower spine joint than the neck: MotionBuilder/HumanIK, Rokoko,
    game rigs), since each SMPL joint is aimed along its own bone's direction.
    """
    node = ancestor
    while node >= 0:
        if node == joint:
            return True
        node = motion.parents[node]
    return False


def plan_retarget(motion: SkeletonMotion, joint_map: JointMap, rest: np.ndarray | None = None) -> list[JointPlan]:
    """Decide, per SMPL body joint, its source joint, aim child, driver and rest correction."""
    index = resolve_joints(motion, joint_map)
    smpl_rest = rest_joints() if rest is None else rest
    offsets = rest_offsets(smpl_rest)
    plans: list[JointPlan] = []
    for j in range(len(BODY_JOINTS)):
        if j not in index:
            p = SMPL_PARENTS[j]
            plans.append(JointPlan(j, None, None, None, None, plans[p].correction))
            continue
        s = index[j]
        if j == 0:
            declared = _pelvis_turn(motion, index, offsets)
            fitted = pelvis_from_motion(motion, index, offsets)
            if fitted is not None and angle_deg(declared, fitted) > AGREE_DEG:
                plans.append(JointPlan(0, s, None, None, s, fitted, from_geometry=True))
            else:
                plans.append(JointPlan(0, s, None, None, s, declared))
            continue
        aims = [
            c for c in range(j + 1, len(BODY_JOINTS))
            if SMPL_PARENTS[c] == j and c in index
            and np.linalg.norm(offsets[c]) > MIN_BONE
            and np.linalg.norm(motion.rest[index[c]] - motion.rest[s]) > MIN_BONE
        ]
        if aims:
            c = aims[0]  # spine3 aims at the neck; its collars follow
            driver = motion.parents[index[c]]
            correction = rotation_between(offsets[c], motion.rest[index[c]] - motion.rest[s])
            fitted = limb_from_motion(motion, index, smpl_rest, j, c, driver)
            geometric = fitted is not None and angle_deg(correction, fitted) > AGREE_DEG
            plans.append(JointPlan(j, s, c, index[c], driver, fitted if geometric else correction, geometric))
        else:
            parent = plans[SMPL_PARENTS[j]]
            fitted = None if parent.driver is None else leaf_from_motion(motion, s, parent.driver, parent.correction)
            geometric = fitted is not None and angle_deg(parent.correction, fitted) > LEAF_AGREE_DEG
            plans.append(JointPlan(j, s, None, None, s, fitted if geometric else parent.correction, geometric))
    return plans


def _pelvis_turn(motion: SkeletonMotion, index: dict[int, int], offsets: np.ndarray) -> np.ndarray:
    """Rest correction of the pelvis: the turn about the vertical between the two hip lines.

    Both rest poses stand upright in a y-up world (loaders convert their up axis first), so
    only the heading of the source's rest pose may differ from SMPL's (facing +z).
    """
    left, right = BODY_JOINTS.index("left_hip"), BODY_JOINTS.index("right_hip")
    if left not in index or right not in index:
        return np.eye(3)
    smpl = offsets[left] - offsets[right]
    source = motion.rest[index[left]] - motion.rest[index[right]]
    if np.hypot(source[0], source[2]) < MIN_BONE:
        return np.eye(3)
    turn = np.arctan2(source[2], source[0]) - np.arctan2(smpl[2], smpl[0])
    return Rotation.from_euler("y", -turn).as_matrix()


def body_scale(motion: SkeletonMotion, plans: list[JointPlan], rest: np.ndarray | None = None) -> float:
    """Least-squares factor taking the source's aimed bone lengths to SMPL's (source to SMPL size)."""
    offsets = rest_offsets(rest_joints() if rest is None else rest)
    smpl_len, source_len = [], []
    for p in plans:
        if p.aim is not None:
            smpl_len.append(np.linalg.norm(offsets[p.aim]))
            source_len.append(np.linalg.norm(motion.rest[p.aim_source] - motion.rest[p.source]))
    if not source_len:
        return 1.0
    smpl_len, source_len = np.array(smpl_len), np.array(source_len)
    return float(smpl_len @ source_len / (source_len @ source_len))


def world_rotations(motion: SkeletonMotion, plans: list[JointPlan], rest: np.ndarray | None = None) -> np.ndarray:
    """World rotations (T, 22, 3, 3) of the SMPL body joints following the source motion."""
    offsets = rest_offsets(rest_joints() if rest is None else rest)
    out = np.empty((len(motion), len(BODY_JOINTS), 3, 3))
    for plan in plans:
        if plan.source is None:
            out[:, plan.smpl] = out[:, SMPL_PARENTS[plan.smpl]]
            continue
        turned = motion.rotations[:, plan.driver] @ plan.correction
        if plan.aim is not None:
            predicted = turned @ offsets[plan.aim]
            actual = motion.positions[:, plan.aim_source] - motion.positions[:, plan.source]
            turned = rotation_between(predicted, actual) @ turned
        out[:, plan.smpl] = turned
    return out


def retarget(
    motion: SkeletonMotion, joint_map: JointMap, rest: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SMPL parameters following a source motion, in the source's (y-up) world.

    Returns ``root_orient (T, 3)``, ``body_pose (T, 21, 3)`` axis-angle and ``transl (T, 3)``;
    the translation puts the pelvis where the source's is, scaled to the SMPL body's size
    (``body_scale``).
    """
    rest = rest_joints() if rest is None else rest
    return _solve(motion, plan_retarget(motion, joint_map, rest), rest)


def _solve(motion: SkeletonMotion, plans: list[JointPlan], rest: np.ndarray) -> tuple[np.ndarray, ...]:
    world = world_rotations(motion, plans, rest)
    parents = np.array(SMPL_PARENTS[1 : len(BODY_JOINTS)])
    local = np.swapaxes(world[:, parents], -1, -2) @ world[:, 1:]
    t = len(motion)
    root_orient = Rotation.from_matrix(world[:, 0]).as_rotvec()
    body_pose = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_rotvec().reshape(t, -1, 3)
    transl = body_scale(motion, plans, rest) * motion.positions[:, plans[0].source] - rest[0]
    return root_orient, body_pose, transl


def retarget_sequence(
    motion: SkeletonMotion, joint_map: JointMap, source: str, sequence: str, frame: np.ndarray | None = None,
    keep_implausible: bool = False, report: dict | None = None,
) -> PoseSequence:
    """Retarget onto SMPL, pass the plausibility gate, canonicalise: the canonical sequence a loader returns.

    The sequence's ``import_report`` holds ``report`` (what the loader found: map, up axis, unit,
    text notes) plus the joints whose rest correction came from the geometry and the gate's
    measures (``pose2clip.sources.plausibility``). A sequence that fails the gate raises
    PoseDataError on field ``plausibility`` naming the failed tests, unless ``keep_implausible``.
    """
    rest = rest_joints()
    plans = plan_retarget(motion, joint_map, rest)
    root_orient, body_pose, transl = _solve(motion, plans, rest)
    index = {p.smpl: p.source for p in plans if p.source is not None}
    gate = plausibility.check(motion.positions, index, root_orient, body_pose, transl)
    report = dict(report or {}) | {
        "joint_map": joint_map.name,
        "rest_from_geometry": [BODY_JOINTS[p.smpl] for p in plans if p.from_geometry],
        "plausibility": gate,
        "plausible": not gate["problems"],
    }
    if gate["problems"] and not keep_implausible:
        raise PoseDataError(
            motion.file, "plausibility",
            "an SMPL sequence that follows the file's own joints (bone directions, upright, left and right; "
            "options = { keep_implausible = true } keeps it)",
            f"with map {joint_map.name!r}: " + "; ".join(gate["problems"]),
        )
    seq = PoseSequence(
        root_orient=root_orient, body_pose=body_pose, transl=transl, source=source,
        sequence=sequence, fps=motion.fps, frame=frame, file=motion.file, import_report=report,
    )
    seq.validate()
    return canonicalize(seq, up="y")


def agreement_bound(motion: SkeletonMotion, plans: list[JointPlan], rest: np.ndarray | None = None) -> np.ndarray:
    """Upper bound (T, 22) in metres on how far each retargeted SMPL joint lies from its source joint.

    Both skeletons are compared with their pelvises at one point and the source scaled by
    ``body_scale`` (s). Walking down SMPL's tree, each bone p->c adds
    - for an aimed bone (laid exactly along the source's segment): the length difference
      ``| |o_c| - s |P_c(t) - P_p(t)| |``;
    - for any other bone: ``|D_p o_c - s d_c| + 2 s |d_c| sin(theta(t) / 2)``, the rest-pose
      offset difference in the driver's frame plus what the source bone's own turn relative to
      the driver (angle theta) can add; ``d_c`` is the source's rest offset.
    This holds when every link is one source bone, so that the swing fix of an aimed bone does
    not turn the bones hanging off its joint (true for the CMU skeleton).
    """
    if any(p.source is None for p in plans):
        raise ValueError("agreement_bound needs a map that drives all 22 SMPL body joints")
    offsets = rest_offsets(rest_joints() if rest is None else rest)
    scale = body_scale(motion, plans, rest)
    bound = np.zeros((len(motion), len(BODY_JOINTS)))
    for child in range(1, len(BODY_JOINTS)):
        parent = plans[SMPL_PARENTS[child]]
        source = plans[child].source
        if parent.aim == child:
            segment = np.linalg.norm(motion.positions[:, source] - motion.positions[:, parent.source], axis=-1)
            link = np.abs(np.linalg.norm(offsets[child]) - scale * segment)
        else:
            rest_offset = motion.rest[source] - motion.rest[parent.source]
            driver = motion.rotations[:, parent.driver]
            relative = np.swapaxes(driver, -1, -2) @ motion.rotations[:, motion.parents[source]]
            theta = np.linalg.norm(Rotation.from_matrix(relative).as_rotvec(), axis=-1)
            link = np.linalg.norm(parent.correction @ offsets[child] - scale * rest_offset)
            link = link + 2 * scale * np.linalg.norm(rest_offset) * np.sin(theta / 2)
        bound[:, child] = bound[:, SMPL_PARENTS[child]] + link
    return bound
