"""The plausibility gate: is a retargeted SMPL sequence what its source file shows?

Computed on the SMPL result (its forward kinematics, in the source's y-up world, before
canonicalisation) against the source's own joint positions (the file's forward kinematics):

- **bone directions**: for every SMPL bone whose two ends are mapped (and of non-zero length in
  both skeletons), the angle between SMPL's bone and the source's segment between the mapped
  joints, per frame; the bones from the pelvis to the hips and from spine3 to the collars are
  replaced by the hip line and the shoulder line (where a rig puts those joints is its own
  geometry: level with the root in the classic Biovision rig, 60 degrees off SMPL's, before
  it in CMU's); the trunk (pelvis to the top mapped trunk joint) is added. Aimed bones are laid
  exactly along the source; the others (pelvis to spine1, the two lines, the trunk) carry the
  skeletons' rest-geometry difference, a few degrees in rigs that import right, far more when
  the pelvis or chest is turned wrong. Every bone's mean must stay within ``MAX_BONE_DEG`` and,
  with a full map, the mean within ``MAX_MEAN_BONE_DEG``; pelvis to spine1 is mostly where the
  rig puts its root below the lumbar joint (``REST_BONES``: out of the mean, a limit of its own).
- **upright**: in the frames where the source's trunk (pelvis to the top mapped trunk joint)
  is within 25 degrees of vertical, SMPL's must be within 45 (the margin: rigs put the root
  joint in other places on the trunk, 14 degrees off SMPL's in an old MakeHuman rig).
- **twist**: bone directions cannot show a limb turned about its own axis (a forearm rolled, a
  thigh turned in); a hinge can: per hip, knee, shoulder and elbow, SMPL's knee or elbow bend axis
  (its world rotation applied to ``rest_geometry``'s normals) must lie within ``MAX_TWIST_DEG`` of
  the normal of the bend the file shows, in the frames where the limb is bent (``hinge_twists``).
  Hands and feet have no such hinge: their twist is not checked. The head's turn is checked
  against anatomy instead: its forward must stay within ``MAX_HEAD_TURN_DEG`` of the pelvis's
  (median over the frames), which a head turned about its own axis by more than about 60 degrees
  beyond a person's turn exceeds.
- **left is left**: from the source alone, the joints the map calls left must lie on the body's
  left: ``(up x forward) . (left - right) > 0`` on average over the motion, forward from the
  feet (ankle to toe, where the toe leaves the shin's line) or else the knees' bend, for the hips
  and for the shoulders. A map with left and right swapped fails here (the bones' directions can
  still agree: the body then faces backwards with its knees bent the wrong way).

``check`` returns the measures and the failed tests' reasons; the loaders refuse a sequence that
fails (``keep_implausible=True`` keeps it, and the build report counts it).
"""

from __future__ import annotations

import numpy as np

from pose2clip.skeleton import SMPL_PARENTS, forward_kinematics, rest_joints, rest_offsets
from pose2clip.sources.joint_maps import BODY_JOINTS
from pose2clip.sources.rest_geometry import ELBOW_NORMAL, KNEE_NORMAL

MAX_MEAN_BONE_DEG = 10.0  # mean over bones and frames, once MIN_BONES_FOR_MEAN bones are checked
MIN_BONES_FOR_MEAN = 8  # with fewer (a partial map) the rest-geometry difference of one bone would decide
MAX_BONE_DEG = 40.0  # mean over frames of the worst bone or line (CMU pelvis->spine1: 25.4, its rest geometry)
# Bones whose direction is mostly the rig's own geometry: where the root joint sits below the first spine joint
# (CMU: 25 degrees from SMPL's, old MakeHuman rigs: 53, their root sits behind and below the lumbar joint); kept
# out of the mean, with a limit of their own that a pelvis turned a quarter turn still exceeds.
REST_BONES = {"pelvis->spine1": 70.0}
MIN_UPRIGHT_SHARE = 0.9
UPRIGHT_DEG = 45.0
UPRIGHT_MARGIN_DEG = 20.0  # the source counts as upright within UPRIGHT_DEG less this (rigs' trunks differ)
MIN_FOOT_TURN_DEG = 35.0  # a toe joint nearer the shin's line than this shows no forward
# A hip, knee, shoulder or elbow turned about its bone from the file's bend (hinge_twists): right imports of
# 37 real files measured 0.9-32 degrees (SMPL's elbow axis is 30 degrees off a T-posed Mixamo rig's).
MAX_TWIST_DEG = 60.0
MAX_HEAD_TURN_DEG = 110.0  # median over frames; right imports of the real files: at most 54 (looking down included)
MIN_BEND_DEG = 20.0  # a limb bent less than this shows no hinge axis
MIN_BENT_FRAMES = 3
MIN_SEGMENT = 0.02  # share of the source's body size below which a segment has no direction
J = {name: i for i, name in enumerate(BODY_JOINTS)}
# Bones whose direction says where a rig puts its hip and collar joints (level with the root in
# the classic Biovision rig, before it in CMU's) rather than how the body is posed: the hip and
# shoulder lines are checked instead.
BRANCHES = {J["left_hip"], J["right_hip"], J["left_collar"], J["right_collar"]}


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, -1) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _trunk_top(index: dict[int, int]) -> int | None:
    return next((J[n] for n in ("neck", "spine3", "head", "spine2") if J[n] in index), None)


def hinge_twists(positions: np.ndarray, index: dict[int, int], smpl_rotations: np.ndarray) -> dict[str, float]:
    """Per limb joint (hips, knees, shoulders, elbows), how far SMPL's hinge axis is turned about the bone from the bend
    the file shows: the median angle (degrees) between the joint's world rotation applied to SMPL's bend normal
    (``rest_geometry.KNEE_NORMAL``, ``ELBOW_NORMAL``) and the normal of the source's bend (upper x lower segment),
    over the frames where the limb is bent by ``MIN_BEND_DEG`` or more; joints of limbs never bent are left out.

    Bone directions cannot show a limb turned about its own axis (a forearm rolled, a thigh turned in); the
    hinge can: a knee or elbow bends about one axis of its frame.
    """
    out = {}
    for side in ("left", "right"):
        for (upper, middle, lower), normal in (((f"{side}_hip", f"{side}_knee", f"{side}_ankle"), KNEE_NORMAL[side]),
                                               ((f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist"),
                                                ELBOW_NORMAL[side])):
            if any(J[n] not in index for n in (upper, middle, lower)):
                continue
            a = positions[:, index[J[middle]]] - positions[:, index[J[upper]]]
            b = positions[:, index[J[lower]]] - positions[:, index[J[middle]]]
            bend = np.cross(a, b)
            sine = np.linalg.norm(bend, axis=-1) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1),
                                                              1e-12)
            bent = sine > np.sin(np.radians(MIN_BEND_DEG))
            if bent.sum() < MIN_BENT_FRAMES:
                continue
            for joint in (upper, middle):
                axis = smpl_rotations[bent, J[joint]] @ normal
                out[joint] = round(float(np.median(_angles(axis, bend[bent]))), 2)  # a knee locked back flips
    return out


def legs_forward(positions: np.ndarray, legs: list[tuple[int, int, int, int | None]]) -> np.ndarray | None:
    """Per-frame vectors (T, 3) pointing the body's way from its legs ``(hip, knee, ankle, toe or None)``.

    Ankle to toe where every leg has a toe joint that leaves the shin's line (some rigs' last leg
    joint, a "fore foot", hangs straight below the ankle: its small sideways part says nothing);
    else the knees' bend: a bent knee points forward of the hip-to-ankle line (a straight one adds
    nothing). None without legs.
    """
    if not legs:
        return None

    def angle(a: np.ndarray, b: np.ndarray) -> float:
        return float(_angles(a, b).mean())

    if all(toe is not None and angle(positions[:, toe] - positions[:, ankle],
                                     positions[:, ankle] - positions[:, knee]) > MIN_FOOT_TURN_DEG
           for _, knee, ankle, toe in legs):
        return sum(positions[:, toe] - positions[:, ankle] for _, _, ankle, toe in legs)
    return sum(positions[:, knee] - (positions[:, hip] + positions[:, ankle]) / 2 for hip, knee, ankle, _ in legs)


def forward(positions: np.ndarray, index: dict[int, int]) -> np.ndarray | None:
    """Per-frame vectors (T, 3) pointing the body's way (``legs_forward`` of the mapped legs); None unmapped."""
    legs = [{part: J[f"{side}_{part}"] for part in ("hip", "knee", "ankle", "foot")} for side in ("left", "right")]
    if not all(leg[k] in index for leg in legs for k in ("hip", "knee", "ankle")):
        if all(leg["ankle"] in index and leg["foot"] in index for leg in legs):  # feet without knees
            return sum(positions[:, index[leg["foot"]]] - positions[:, index[leg["ankle"]]] for leg in legs)
        return None
    return legs_forward(positions, [(index[leg["hip"]], index[leg["knee"]], index[leg["ankle"]],
                                     index.get(leg["foot"])) for leg in legs])


def left_right(positions: np.ndarray, index: dict[int, int]) -> dict[str, str]:
    """Per pair ("hips", "shoulders"): "ok", "swapped", or "unchecked" (joints not mapped)."""
    top = _trunk_top(index)
    ahead = forward(positions, index)
    if ahead is not None and top is not None:
        trunk = np.linalg.norm(positions[:, index[top]] - positions[:, index[0]], axis=-1).mean()
        if np.linalg.norm(ahead, axis=-1).mean() < 0.05 * trunk:
            ahead = None  # straight legs and no toes: the motion shows no forward direction
    out = {}
    pairs = {"hips": ("left_hip", "right_hip"), "shoulders": ("left_shoulder", "right_shoulder")}
    for pair, (left, right) in pairs.items():
        if top is None or ahead is None or any(J[n] not in index for n in ("pelvis", left, right)):
            out[pair] = "unchecked"
            continue
        up = positions[:, index[top]] - positions[:, index[0]]
        side = np.sum(np.cross(up, ahead) * (positions[:, index[J[left]]] - positions[:, index[J[right]]]), -1)
        out[pair] = "ok" if side.mean() > 0 else "swapped"
    return out


def check(positions: np.ndarray, index: dict[int, int], root_orient: np.ndarray, body_pose: np.ndarray,
          transl: np.ndarray) -> dict:
    """The gate's measures and ``problems`` (empty when the sequence passes).

    Args:
        positions: the source's joint positions (T, J, 3) in the y-up world the SMPL result is in.
        index: the source joint of each mapped SMPL joint.
        root_orient, body_pose, transl: the retargeted SMPL sequence in the same world.
    """
    smpl, smpl_rotations = forward_kinematics(root_orient, body_pose, transl)
    offsets = rest_offsets(rest_joints())
    size = np.linalg.norm(positions[:, list(index.values())].std(axis=1), axis=-1).mean() + 1e-12
    pairs = [(SMPL_PARENTS[c], c) for c in range(1, len(BODY_JOINTS)) if c not in BRANCHES]
    pairs += [(J[f"right_{part}"], J[f"left_{part}"]) for part in ("hip", "shoulder")]
    top = _trunk_top(index)
    if top is not None and top != J["spine1"]:
        pairs.append((J["pelvis"], top))  # the trunk: where the root sits on it barely turns it
    errors = {}
    for p, c in pairs:
        if c not in index or p not in index or np.linalg.norm(offsets[c]) < 1e-6:
            continue
        segment = positions[:, index[c]] - positions[:, index[p]]
        if np.median(np.linalg.norm(segment, axis=-1)) < MIN_SEGMENT * size:
            continue
        errors[f"{BODY_JOINTS[p]}->{BODY_JOINTS[c]}"] = float(_angles(smpl[:, c] - smpl[:, p], segment).mean())
    report: dict = {"bones_checked": len(errors)}
    problems = []
    if errors:
        counted = {bone: e for bone, e in errors.items() if bone not in REST_BONES}
        worst = max(counted or errors, key=errors.get)
        report |= {"mean_bone_error_deg": round(float(np.mean(list((counted or errors).values()))), 2),
                   "worst_bone": worst, "worst_bone_error_deg": round(errors[worst], 2)}
        if len(errors) >= MIN_BONES_FOR_MEAN and report["mean_bone_error_deg"] > MAX_MEAN_BONE_DEG:
            problems.append(f"SMPL's bones are a mean {report['mean_bone_error_deg']:.1f} degrees off the file's "
                            f"(at most {MAX_MEAN_BONE_DEG:g} allowed)")
        for bone, error in errors.items():
            limit = REST_BONES.get(bone, MAX_BONE_DEG)
            if error > limit:
                problems.append(f"bone {bone} is a mean {error:.1f} degrees off the file's (at most {limit:g} allowed)")
    top = _trunk_top(index)
    if top is not None:
        vertical = np.array([0.0, 1.0, 0.0])
        source_upright = (_angles(positions[:, index[top]] - positions[:, index[0]], vertical)
                          < UPRIGHT_DEG - UPRIGHT_MARGIN_DEG)
        smpl_upright = _angles(smpl[:, top] - smpl[:, 0], vertical) < UPRIGHT_DEG
        share = float(smpl_upright[source_upright].mean()) if source_upright.any() else 1.0
        report["upright_share"] = round(share, 4)
        report["source_upright_share"] = round(float(source_upright.mean()), 4)
        if share < MIN_UPRIGHT_SHARE:
            problems.append(f"SMPL stands upright in {share:.0%} of the frames where the file's figure does")
    twists = hinge_twists(positions, index, smpl_rotations)
    report["hinge_twist_deg"] = twists
    for joint, twist in twists.items():
        if twist > MAX_TWIST_DEG:
            problems.append(f"SMPL's {joint.replace('_', ' ')} is turned {twist:.0f} degrees about its bone "
                            f"from the bend the file shows (at most {MAX_TWIST_DEG:g} allowed)")
    if J["head"] in index:  # the head's turn is no bone direction: a neck turns it at most about a right angle
        forward = np.array([0.0, 0.0, 1.0])
        turn = float(np.median(_angles(smpl_rotations[:, J["head"]] @ forward, smpl_rotations[:, 0] @ forward)))
        report["head_turn_deg"] = round(turn, 2)
        if turn > MAX_HEAD_TURN_DEG:
            problems.append(f"SMPL's head faces a median {turn:.0f} degrees away from its pelvis "
                            f"(at most {MAX_HEAD_TURN_DEG:g} allowed: a head turned about its own axis)")
    sides = left_right(positions, index)
    report["left_right"] = sides
    for pair, verdict in sides.items():
        if verdict == "swapped":
            joint = pair.removesuffix("s")
            problems.append(f"the joint mapped to SMPL's left {joint} lies on the body's right (left and right swapped)")
    report["problems"] = problems
    return report
