"""Rest corrections from the skeleton's geometry, whatever its bone-axis convention.

A source rest pose (every rotation channel zero) need not stand like SMPL's: CMU and Mixamo
rigs stand in a T-pose in the world's axes, but the Bandai Namco Research rigs lay every bone
along its joint's local +X, and other rigs point bones along +Y or stand Z-up. The least
rotation from SMPL's rest bone onto the source's (``retarget``'s declared-rest correction) is
right only when the two rest frames agree up to a swing.

Here each SMPL joint's correction ``D`` (its frame in the frame of its source driver) is also
found from the geometry: a weighted best fit (Kabsch, ``Rotation.align_vectors``) of vectors
SMPL's rest pose shows in the joint's frame onto the same vectors of the source, averaged over
the motion in the driver's frame:

- the pelvis: the two hips, spine1 and the hip line;
- spine joints and the neck: the bone to the aimed child and the shoulder line (spine1 also
  the hip line);
- collars: the bone and the trunk's up (spine1 to spine3);
- hips and knees: the bone and the knee's bend normal (thigh x shin), shoulders and elbows:
  the elbow's (upper arm x forearm; in the forearm's frame its mean, pronation included),
  ankles: the shin x foot normal; SMPL's normals as the CMU take shows them (``KNEE_NORMAL``...).

Leaves (feet, head, wrists) have no SMPL child to aim at: see ``leaf_from_motion``.

Bend normals are averaged over frames (a straight limb shows none); a vector whose average is
too short to trust is dropped. The declared-rest correction is kept where the geometry agrees
with it (within ``AGREE_DEG``), so rigs that already stand like SMPL import exactly as before;
elsewhere the geometry's correction is used and the joint is named in the import report.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from pose2clip.sources.joint_maps import BODY_JOINTS

AGREE_DEG = 30.0  # geometry and declared rest closer than this: the declared rest is kept
LEAF_AGREE_DEG = 60.0  # for leaves, whose geometry is only the mean pose (a short clip may hold the head turned)
MIN_SHARE = 0.15  # an averaged unit vector shorter than this is not trusted (e.g. a limb never bent)
AIM_WEIGHT = 10.0  # the bone to the aimed child (it is laid exactly along the source anyway)

J = {name: i for i, name in enumerate(BODY_JOINTS)}

# SMPL bend normals (child bone x grandchild bone, in SMPL's rest frame) of the hinges, as the
# CMU take shows them through its declared rest (a T-pose like SMPL's): the knee bends about +x;
# the elbow about an axis 30 degrees forward of the vertical (the T-posed humerus is turned
# inwards); the ankle about -x tilted 23 degrees. Left and right are mirror images.
KNEE_NORMAL = {"left": np.array([1.0, 0.0, 0.0]), "right": np.array([1.0, 0.0, 0.0])}
ELBOW_NORMAL = {"left": np.array([0.0, -0.866, 0.5]), "right": np.array([0.0, 0.866, -0.5])}
ANKLE_NORMAL = {"left": np.array([-0.91, -0.39, 0.15]), "right": np.array([-0.91, 0.39, -0.15])}


def _segments(joint: str) -> list[tuple[tuple[str, str], float]]:
    """Secondary segment vectors ``(to, from)`` of a trunk joint's frame, with weights."""
    shoulders = [(("left_shoulder", "right_shoulder"), 1.0), (("left_collar", "right_collar"), 1.0)]
    if joint == "spine1":
        return [(("left_hip", "right_hip"), 0.5)] + shoulders
    if joint in ("spine2", "spine3", "neck"):
        return shoulders
    if joint in ("left_collar", "right_collar"):
        return [(("spine3", "spine1"), 1.0), (("neck", "spine2"), 1.0)]
    return []


def _hinge(joint: str) -> tuple[tuple[str, str, str], np.ndarray] | None:
    """The (upper, middle, lower) joints of the bend that fixes a limb joint's twist, and SMPL's normal."""
    side, _, part = joint.partition("_")
    if part in ("hip", "knee"):
        return (f"{side}_hip", f"{side}_knee", f"{side}_ankle"), KNEE_NORMAL[side]
    if part in ("shoulder", "elbow"):
        return (f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist"), ELBOW_NORMAL[side]
    if part == "ankle":
        return (f"{side}_knee", f"{side}_ankle", f"{side}_foot"), ANKLE_NORMAL[side]
    return None


def _in_driver_frame(rotations: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Per-frame world vectors (T, 3) seen in the driver's frame (T, 3, 3)."""
    return np.einsum("tji,tj->ti", rotations, vectors)


def _unit_mean(vectors: np.ndarray) -> np.ndarray:
    """Mean of the per-frame unit vectors (its length says how consistent they are)."""
    norms = np.linalg.norm(vectors, axis=-1, keepdims=True)
    ok = norms[:, 0] > 1e-9
    if not ok.any():
        return np.zeros(3)
    return (vectors[ok] / norms[ok]).sum(axis=0) / len(vectors)


def _fit(smpl: list[np.ndarray], source: list[np.ndarray], weights: list[float]) -> np.ndarray | None:
    """The rotation D with D @ smpl_k ~ source_k (weighted), or None with fewer than two usable vectors."""
    pairs = [(a, b, w) for a, b, w in zip(smpl, source, weights)
             if np.linalg.norm(a) > 1e-9 and np.linalg.norm(b) > MIN_SHARE]
    if len(pairs) < 2:
        return None
    a = np.array([p[0] / np.linalg.norm(p[0]) for p in pairs])
    b = np.array([p[1] / np.linalg.norm(p[1]) for p in pairs])
    w = np.array([p[2] * min(1.0, np.linalg.norm(p[1])) for p in pairs])
    if np.linalg.norm(np.cross(b[:1], b[1:]), axis=-1).max() < 1e-3:
        return None  # all source vectors parallel: the twist is not determined
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        rotation, _ = Rotation.align_vectors(b, a, weights=w)
    return rotation.as_matrix()


def pelvis_from_motion(motion, index: dict[int, int], offsets: np.ndarray) -> np.ndarray | None:
    """The pelvis correction fitted to the hips, spine1 and hip line, seen from the source's pelvis joint.

    The vectors are averaged over the motion in the pelvis joint's frame: for a rig whose hips
    hang rigidly off it they are its rest offsets; rigs that carry position channels on every
    joint (the Bandai Namco rigs) place them by those.
    """
    s = index[0]
    drv = motion.rotations[:, s]
    pos = motion.positions

    def seen(a: int, b: int) -> np.ndarray:
        return _unit_mean(_in_driver_frame(drv, pos[:, a] - pos[:, b]))

    smpl, source, weights = [], [], []
    for name in ("left_hip", "right_hip", "spine1"):
        if J[name] in index:
            smpl.append(offsets[J[name]])
            source.append(seen(index[J[name]], s))
            weights.append(1.0)
    if J["left_hip"] in index and J["right_hip"] in index:
        smpl.append(offsets[J["left_hip"]] - offsets[J["right_hip"]])
        source.append(seen(index[J["left_hip"]], index[J["right_hip"]]))
        weights.append(2.0)
    return _fit(smpl, source, weights)


def limb_from_motion(
    motion, index: dict[int, int], rest: np.ndarray, joint: int, aim: int, driver: int
) -> np.ndarray | None:
    """The correction of a joint fitted to its bone and its frame's secondary vector, over the motion."""
    name = BODY_JOINTS[joint]
    drv = motion.rotations[:, driver]
    pos = motion.positions

    def source_segment(to: str, frm: str) -> np.ndarray | None:
        if J[to] not in index or J[frm] not in index:
            return None
        return _unit_mean(_in_driver_frame(drv, pos[:, index[J[to]]] - pos[:, index[J[frm]]]))

    smpl = [rest[aim] - rest[joint]]
    source = [source_segment(BODY_JOINTS[aim], name)]
    weights = [AIM_WEIGHT]
    for (to, frm), weight in _segments(name):
        vector = source_segment(to, frm)
        if vector is not None:
            smpl.append(rest[J[to]] - rest[J[frm]])
            source.append(vector)
            weights.append(weight)
            break  # the first available secondary vector
    hinge = _hinge(name)
    if hinge is not None and all(J[n] in index for n in hinge[0]):
        upper, middle, lower = (pos[:, index[J[n]]] for n in hinge[0])
        normal = np.cross(middle - upper, lower - middle)
        lengths = np.linalg.norm(middle - upper, axis=-1) * np.linalg.norm(lower - middle, axis=-1)
        unit = _in_driver_frame(drv, normal / np.maximum(lengths, 1e-12)[:, None])
        smpl.append(hinge[1])
        source.append(unit.mean(axis=0))  # |mean| is the mean sine of the bend
        weights.append(1.0)
    if source[0] is None or np.linalg.norm(source[0]) < 0.5:
        return None
    kept = [(a, b, w) for a, b, w in zip(smpl, source, weights) if b is not None]
    return _fit(*map(list, zip(*kept)))


def leaf_from_motion(motion, leaf: int, driver: int, parent_correction: np.ndarray) -> np.ndarray:
    """The correction of a leaf (feet, head, wrists) whose source frame is not its parent's at rest.

    ``M``, the mean rotation of the leaf's source joint relative to its parent's driver over the
    motion, is taken for the leaf's rest: ``D = M^T D_parent``, so that SMPL's leaf turns as the
    source's turns away from its mean (its mean local rotation is then none).
    """
    relative = np.swapaxes(motion.rotations[:, driver], -1, -2) @ motion.rotations[:, leaf]
    mean = Rotation.from_matrix(relative).mean().as_matrix()
    return mean.T @ parent_correction


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle between two rotation matrices, in degrees."""
    return float(np.degrees(Rotation.from_matrix(a.T @ b).magnitude()))
