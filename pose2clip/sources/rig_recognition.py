"""Recognising a humanoid rig without a hand-written map: from its topology and geometry.

Names differ in every convention (Mixamo ``LeftUpLeg``, CMU ``lfemur``, Bandai Namco
``UpperLeg_L``, 3ds Max Biped ``Bip01 L Thigh``, MakeHuman ``thigh.L``, DAZ ``lThighBend``,
Xsens ``RightUpperLeg``, Rokoko, Perception Neuron, Unreal ``thigh_l``, Unity humanoids,
namespaces and prefixes); the body's shape does not. The recogniser works on the skeleton's tree
and its bone lengths (the median over the motion of each joint's distance to its parent, right
whatever the bone-axis convention):

1. **Pelvis**: the joint nearest the root where two limbs of equal reach (the legs) leave
   beside a third, longer branch (the spine) that holds a second such pair (the arms; a chest is
   no pelvis). A near ancestor named ``pelvis``/``hips`` is preferred (3ds Max Biped hangs the
   thighs off ``Bip01 Spine``); legs that hang off a short hub beside the spine (old MakeHuman:
   ``Root > Hips > legs``, ``Root > Spine1``) are found too, and SMPL's pelvis follows the hub.
2. **Arms**: in the spine branch, the pair of sibling subtrees of equal reach (at least half a
   leg's); **head**: the end of the longest path from the pelvis outside the arms.
3. **Chains**: the limbs start past joints that sit together on the midline (``_apart``); along
   each leg (hip to toe) and arm (collar to wrist: the first joint where the fingers branch) the
   joints are chosen whose share of the chain's length is nearest SMPL's (``LEG``, ``ARM``);
   spine3 is where the collars leave, the neck the joint above it, spine1 and spine2 by share
   (``SPINE_TO_NECK``; ``SPINE`` when no neck joint lies there); twist joints in between are
   passed over. End Sites and joints named ``*_end``, ``*Nub``, ``*Top``, ``*Tip`` are never mapped.
4. **Left and right** from the motion: the legs' and arms' sides follow
   ``(up x forward) . (a - b)``, with up from pelvis to head and forward from ankle to toe
   where the toe leaves the shin's line, else the knees' bend (``plausibility.legs_forward``);
   from the names only when the motion shows neither.

What was recognised and how goes into the import report; the joints' names are read against
name tables of the common conventions (``ROLE_WORDS``) and how far they agree is reported
(``names``: agree / silent / disagree), a cross-check that never overrides the shape.
"""

from __future__ import annotations

import os
import re

import numpy as np

from pose2clip.formats.errors import PoseDataError
from pose2clip.sources import plausibility
from pose2clip.sources.joint_maps import JointMap, available_maps, check_map_format, load_joint_map
from pose2clip.sources.retarget import SkeletonMotion, missing_joints, resolve_joints

# SMPL's shares of chain length (measured on the neutral body's rest joints).
LEG = {"left_knee": 0.41, "left_ankle": 0.85, "left_foot": 1.0}
LEG_WITHOUT_TOE = {"left_knee": 0.49, "left_ankle": 1.0}
TOE_SHARE = 0.25  # a leg chain whose last bone is longer than this share of it ends at the ankle (no toe joint)
ARM = {"left_shoulder": 0.20, "left_elbow": 0.61}  # from the collar
ARM_WITHOUT_COLLAR = {"left_shoulder": 0.0, "left_elbow": 0.51}
SPINE = {"spine1": 0.18, "spine2": 0.385, "spine3": 0.48, "neck": 0.744}
SPINE_TO_NECK = {name: share / SPINE["neck"] for name, share in SPINE.items() if name != "neck"}
MIN_NECK_SHARE = 0.6  # the joint above the collars' is the neck when this far up the pelvis-to-head chain
SKIP_COST = 0.25  # share of a chain: leaving a target unmapped costs this much
HUB_SHARE = 0.1  # a joint this short (share of the body) between the pelvis and the legs is a hub
APART_SHARE = 0.02  # two limbs' joints nearer than this share of a limb's reach sit together
SIDEWAYS_COS = 0.5  # a collar's bone goes within 60 degrees of the line across the shoulders
END_NAME = re.compile(r"(_end$|end$|nub$|top$|tip$|_end_|site$)", re.IGNORECASE)
PELVIS_NAME = re.compile(r"(pelvis|hips?$)", re.IGNORECASE)
HEAD_NAME = re.compile(r"head$", re.IGNORECASE)


class Skeleton:
    """A skeleton's tree with its bone lengths (median over the motion)."""

    def __init__(self, motion) -> None:
        self.motion = motion
        self.names = motion.names
        self.parents = motion.parents
        n = len(self.names)
        self.children: list[list[int]] = [[] for _ in range(n)]
        for i, p in enumerate(self.parents):
            if p >= 0:
                self.children[p].append(i)
        pos = motion.positions
        self.length = np.zeros(n)
        for i, p in enumerate(self.parents):
            if p >= 0:
                self.length[i] = float(np.median(np.linalg.norm(pos[:, i] - pos[:, p], axis=-1)))
        self.reach = np.zeros(n)  # longest path length below each joint
        for i in reversed(range(n)):
            for c in self.children[i]:
                self.reach[i] = max(self.reach[i], self.length[c] + self.reach[c])
        self.size = max(float(self.reach[0]), 1e-9)

    def is_end(self, i: int) -> bool:
        """An End Site or a joint named as an end whose children are ends too (never mapped)."""
        return bool(END_NAME.search(self.short(i))) and all(self.is_end(c) for c in self.children[i])

    def short(self, i: int) -> str:
        """The name without a namespace or path (``mixamorig:Hips`` -> ``Hips``)."""
        return re.split(r"[:|]", self.names[i])[-1]

    def descendants(self, i: int) -> set[int]:
        out, stack = set(), [i]
        while stack:
            j = stack.pop()
            out.add(j)
            stack.extend(self.children[j])
        return out

    def depth(self, i: int) -> int:
        """How many joints lie above ``i``."""
        return 0 if self.parents[i] < 0 else 1 + self.depth(self.parents[i])

    def branch_reach(self, c: int) -> float:
        return self.length[c] + self.reach[c]

    def path_down(self, start: int, stop_at_branch: bool = False) -> list[int]:
        """From ``start`` along the child of largest reach to a leaf, or (``stop_at_branch``) to the hand.

        The hand is the first joint where two branches of some length leave, each short beside the way
        come so far, or three or more (fingers), all but the longest short; twist and helper joints
        (no reach) do not count.
        """
        path = [start]
        while True:
            real = [c for c in self.children[path[-1]] if not self.is_end(c)]
            if not real:
                return path
            if stop_at_branch and len(path) > 1:
                come = sum(self.length[j] for j in path[1:])
                reaches = sorted((self.branch_reach(c) for c in self.children[path[-1]]  # end joints count here
                                  if self.branch_reach(c) > 0.02 * self.size), reverse=True)
                # two branches both short beside the way come, or three or more (fingers) of which all but the
                # longest (a thumb that starts back at the wrist) are
                if len(reaches) >= 2 and reaches[0 if len(reaches) == 2 else 1] < 0.5 * come:
                    return path
            path.append(max(real, key=self.branch_reach))

    def path_between(self, top: int, bottom: int) -> list[int]:
        path = [bottom]
        while path[-1] != top:
            path.append(self.parents[path[-1]])
        return path[::-1]

    def shares(self, path: list[int]) -> np.ndarray:
        """Each joint's share of the path's length (0 at its start, 1 at its end)."""
        cumulative = np.cumsum([0.0] + [self.length[j] for j in path[1:]])
        return cumulative / max(cumulative[-1], 1e-9)


def _pair(skeleton: Skeleton, parent: int, minimum: float) -> tuple[int, int] | None:
    """The two children of ``parent`` whose branches have the most nearly equal reach (each >= minimum)."""
    kids = [c for c in skeleton.children[parent] if skeleton.branch_reach(c) >= minimum]
    best, score = None, 0.0
    for i, a in enumerate(kids):
        for b in kids[i + 1:]:
            ra, rb = skeleton.branch_reach(a), skeleton.branch_reach(b)
            ratio = min(ra, rb) / max(ra, rb)
            if ratio > 0.8 and ratio * min(ra, rb) > score:
                best, score = (a, b), ratio * min(ra, rb)
    return best


def _apart(skeleton: Skeleton, pair: tuple[int, int], limb: str) -> tuple[int, int]:
    """Where two limbs start: the first joints down them that no longer sit together (legs) or whose bones go
    sideways (arms).

    CMU's ``LHipJoint`` and ``RHipJoint`` lie on the root, old MakeHuman rigs' ``__UpLeg_L``/``__UpLeg_R`` on
    the midline: the hips are the joints below them. A collar starts on the midline (CMU's ``lclavicle``) and
    goes sideways; MakeHuman's ``__Clavicle_L`` sits there too but its bone goes down and back to
    ``Clavicle_L``, the collar.
    """
    pos = skeleton.motion.positions
    a, b = pair
    reach = min(skeleton.branch_reach(a), skeleton.branch_reach(b))
    while (np.median(np.linalg.norm(pos[:, a] - pos[:, b], axis=-1)) < APART_SHARE * reach
           and skeleton.children[a] and skeleton.children[b]):
        ca, cb = (max(skeleton.children[j], key=skeleton.branch_reach) for j in (a, b))
        if limb == "arm":
            across = pos[:, ca] - pos[:, cb]
            bone = pos[:, ca] - pos[:, a]
            sideways = np.abs(np.sum(across * bone, -1)) / np.maximum(
                np.linalg.norm(across, axis=-1) * np.linalg.norm(bone, axis=-1), 1e-12)
            if np.median(sideways) > SIDEWAYS_COS:
                break
        a, b = ca, cb
    return a, b


def _ordered_match(shares: np.ndarray, targets: dict[str, float], first: int = 1) -> dict[str, int]:
    """Positions in a path (index >= first, increasing) for each target share; least total distance, skips allowed."""
    names, goals = list(targets), list(targets.values())
    n, m = len(shares), len(goals)
    cost = np.full((m + 1, n + 1), np.inf)
    cost[0, first:] = 0.0
    choice = {}
    for i in range(1, m + 1):
        for j in range(first, n + 1):
            skip = cost[i - 1, j] + SKIP_COST  # target i-1 unmapped; positions used so far < j
            take = np.inf
            if j > first and np.isfinite(cost[i - 1, j - 1]):
                take = cost[i - 1, j - 1] + abs(shares[j - 1] - goals[i - 1])
            carry = cost[i, j - 1] if j > first else np.inf
            best = min(skip, take, carry)
            cost[i, j] = best
            choice[i, j] = "skip" if best == skip else "take" if best == take else "carry"
    out, i, j = {}, m, n
    while i > 0:
        step = choice[i, j]
        if step == "take":
            out[names[i - 1]] = j - 1
            i, j = i - 1, j - 1
        elif step == "skip":
            i -= 1
        else:
            j -= 1
    return out


def _side_sign(motion, a: int, b: int, pelvis: int, top: int, ahead: np.ndarray) -> float:
    """Mean over frames of (up x forward) . (a - b): positive when ``a`` is on the body's left."""
    pos = motion.positions
    up = pos[:, top] - pos[:, pelvis]
    return float(np.mean(np.sum(np.cross(up, ahead) * (pos[:, a] - pos[:, b]), axis=-1)))


def recognise(motion, fmt: str = "bvh") -> tuple[JointMap, dict]:
    """A joint map for a humanoid skeleton found from its topology and geometry, and how it was found.

    Raises PoseDataError on field ``joint names`` when the skeleton has no two legs and two arms
    off a spine.
    """
    sk = Skeleton(motion)
    where = motion.file

    def refuse(why: str) -> PoseDataError:
        return PoseDataError(
            where, "joint names",
            "a humanoid skeleton (two legs and a spine off a pelvis, two arms off the spine, a head), or a map of "
            "your own: options = { joint_map = \"my_rig.toml\" } in a manifest, joint_map= in Python",
            why + f"; the file has {list(motion.names)}",
        )

    pelvis, legs, hub = None, None, None
    for i in sorted(range(len(sk.names)), key=sk.depth):  # the first fit nearest the root
        pair = _pair(sk, i, 0.2 * sk.size)
        if not pair:
            continue
        top, others = i, [c for c in sk.children[i] if c not in pair and sk.branch_reach(c) > 0.3 * sk.size]
        p = sk.parents[i]
        if not others and p >= 0 and sk.length[i] < HUB_SHARE * sk.size:
            # the legs hang off a short "hips" joint whose sibling is the spine (old MakeHuman: Root > Hips, Spine1)
            top, others = p, [c for c in sk.children[p] if c != i and sk.branch_reach(c) > 0.3 * sk.size]
        reach = min(map(sk.branch_reach, pair))
        arms_above = any(_pair(sk, j, 0.5 * reach) for c in others for j in sk.descendants(c))
        if others and arms_above:  # a pair with no arm pair above it is the arms (or a tail and wings)
            pelvis, legs, hub = top, pair, (i if top != i else None)
            break
    if pelvis is None:
        raise refuse("no joint where two legs and a spine branch, with two arms further up the spine")
    spine_root = max((c for c in sk.children[pelvis] if c not in legs and c != hub), key=sk.branch_reach)
    named = [a for a in (sk.parents[pelvis], sk.parents[sk.parents[pelvis]] if sk.parents[pelvis] >= 0 else -1)
             if a >= 0 and PELVIS_NAME.search(sk.short(a))]
    driver = named[0] if named and not PELVIS_NAME.search(sk.short(pelvis)) else pelvis
    if hub is not None:  # the joint the legs hang off turns the hips: SMPL's pelvis follows it
        driver = hub
    leg_reach = min(sk.branch_reach(c) for c in legs)
    arms, arm_parent = None, None
    for j in sorted(sk.descendants(spine_root)):
        pair = _pair(sk, j, 0.5 * leg_reach)
        if pair and (arms is None or min(map(sk.branch_reach, pair)) > min(map(sk.branch_reach, arms))):
            arms, arm_parent = pair, j
    if arms is None:
        raise refuse("no two arms off the spine")
    arm_joints = sk.descendants(arms[0]) | sk.descendants(arms[1])
    rest = [j for j in sk.descendants(spine_root) if j not in arm_joints and not sk.is_end(j)]
    heads = [j for j in rest if HEAD_NAME.search(sk.short(j))]
    if heads:
        head = min(heads, key=lambda j: len(sk.path_between(pelvis, j)))
    else:
        head = max(rest, key=lambda j: sum(sk.length[k] for k in sk.path_between(spine_root, j)))
    spine_path = sk.path_between(pelvis if hub is not None else driver, head)
    if arm_parent not in spine_path:
        raise refuse("the arms do not leave the pelvis-to-head chain")

    joints: dict[str, int] = {"pelvis": driver, "head": head}
    pos = motion.positions
    shares = sk.shares(spine_path)
    # SMPL's collars and neck both leave spine3: spine3 is where the collars leave (the joint they hang off,
    # or, as in ASF where a joint is its bone's start, the sibling that starts where they do), the neck above
    spine3 = spine_path.index(arm_parent)
    if spine3 + 1 < len(spine_path) and all(
            np.median(np.linalg.norm(pos[:, a] - pos[:, spine_path[spine3 + 1]], axis=-1)) < APART_SHARE * leg_reach
            for a in arms):
        spine3 += 1
    neck = spine3 + 1
    if neck + 1 < len(spine_path) and shares[neck] >= MIN_NECK_SHARE:
        joints |= {"neck": spine_path[neck], "spine3": spine_path[spine3]}
        found = _ordered_match(shares[:spine3] / shares[neck], {k: SPINE_TO_NECK[k] for k in ("spine1", "spine2")})
    else:
        found = _ordered_match(shares[:-1], SPINE)
    joints |= {name: spine_path[k] for name, k in found.items()}
    chains = {}
    for limb, targets, roots in (("leg", LEG, legs), ("arm", ARM, arms)):
        for root, start in zip(roots, _apart(sk, roots, limb)):
            path = sk.path_down(start, stop_at_branch=limb == "arm")
            if limb == "arm" and len(path) < 4:  # no clavicle: the branch starts at the upper arm
                chains[root] = (path, _ordered_match(sk.shares(path)[:-1], ARM_WITHOUT_COLLAR, first=0))
            elif limb == "leg" and sk.length[path[-1]] > TOE_SHARE * sum(sk.length[j] for j in path[1:]):
                chains[root] = (path, _ordered_match(sk.shares(path), LEG_WITHOUT_TOE))  # the chain ends at the ankle
            else:
                chains[root] = (path, _ordered_match(sk.shares(path), targets))
    leg_joints = []  # (hip, knee, ankle, toe or None) per leg
    for root in legs:
        path, found = chains[root]
        if "left_knee" in found and "left_ankle" in found:
            leg_joints.append((path[0], path[found["left_knee"]], path[found["left_ankle"]],
                               path[found["left_foot"]] if "left_foot" in found else None))
    ahead = plausibility.legs_forward(pos, leg_joints) if len(leg_joints) == 2 else None
    if ahead is None:
        ahead = np.zeros((len(motion), 3))
    top = joints.get("neck", head)
    sides = "motion"
    order = {}
    for limb, pair in (("leg", legs), ("arm", arms)):
        # the hips, and the shoulders (collars may start at one point, as CMU's do)
        first = tuple(chains[root][0][min(1 if limb == "arm" else 0, len(chains[root][0]) - 1)] for root in pair)
        sign = _side_sign(motion, first[0], first[1], pelvis, top, ahead)
        if np.linalg.norm(ahead, axis=-1).mean() < 0.02 * sk.size:  # no forward shown (no toes, knees never bent)
            said = [name_says(sk.names[chains[root][0][0]])[0] for root in pair]
            if set(said) != {"left", "right"}:
                raise refuse(f"no way to tell left from right: the motion shows no forward direction and the "
                             f"{limb} names {[sk.names[chains[root][0][0]] for root in pair]} do not say")
            sides = "names"
            sign = 1.0 if said[0] == "left" else -1.0
        order[limb] = pair if sign > 0 else pair[::-1]
    for limb in ("leg", "arm"):
        for side, root in zip(("left", "right"), order[limb]):
            path, found = chains[root]
            if limb == "leg":
                joints[f"{side}_hip"] = path[0]
            else:
                if len(path) >= 4:
                    joints[f"{side}_collar"] = path[0]
                joints[f"{side}_wrist"] = path[-1]
            for name, k in found.items():
                joints[name.replace("left", side)] = path[k]
    unique = {}
    for smpl, j in joints.items():
        if j in unique.values():
            continue
        unique[smpl] = j
    jmap = JointMap(
        name="recognised", format=fmt, joints={k: motion.names[v] for k, v in unique.items()},
        path=f"{where} (recognised)", description="found from the skeleton's topology and geometry",
    )
    how = {"joint_map_from": "recognised from the skeleton's topology and bone lengths", "sides_from": sides,
           "joints": dict(jmap.joints), "names": name_check(jmap.joints)}
    return jmap, how


def find_joint_map(motion: SkeletonMotion, fmt: str = "bvh") -> tuple[JointMap, dict]:
    """A map for a file given none, and how it was found (for the import report).

    A shipped map whose joint names the file all has comes first (its rigs import exactly as it
    says); otherwise the skeleton's topology and bone lengths decide (``rig_recognition``).
    """
    tried = {}
    for name in available_maps(fmt):
        jmap = load_joint_map(name)
        tried[name] = missing_joints(motion, jmap)
        if not tried[name]:
            resolve_joints(motion, jmap)
            return jmap, {"joint_map_from": f"shipped map {name!r} (every joint it names is in the file)"}
    jmap, how = recognise(motion, fmt)
    return jmap, how | {"shipped_maps_lacking": tried}


# Name tables of the common conventions (Mixamo, CMU, MotionBuilder/HumanIK, Bandai Namco,
# LAFAN1, MakeHuman, DAZ, 3ds Max Biped, Rokoko, Xsens MVN, Perception Neuron, Unreal, Unity,
# SFU): what a joint's name says it is, read after splitting it into words (``LeftUpLeg`` ->
# left up leg, ``UpperLeg_L`` -> upper leg l, ``Bip01 L Thigh``, ``thigh.L``, ``lThighBend``,
# ``lfemur``). The recogniser decides from the shape; the names cross-check it in the report.
ROLE_WORDS: dict[str, str] = {
    "pelvis": r"hips?|pelvis|root|bip\d*pelvis",
    "hip": r"upleg|upperleg|legupper|thigh(bend)?|femur",
    "knee": r"leg|lowleg|lowerleg|leglower|shin|calf|knee|tibia|crus",
    "ankle": r"foot|ankle",
    "foot": r"toes?(base|0)?|ball",
    "collar": r"shoulder|clavicle|collar|clav|scapula",
    "shoulder": r"arm|uparm|upperarm|armupper|humerus|shldr(bend)?",
    "elbow": r"forearm(bend)?|lowarm|lowerarm|armlower|elbow|radius",
    "wrist": r"hand|wrist",
    "spine": r"spine\d*|chest\d*|upperchest|torso|abdomen(lower|upper)?|(lower|upper)?back|thorax|waist|"
             r"l[1-5]|t\d+|chestlower|chestupper",
    "neck": r"neck\d*|lowerneck|upperneck|necklower|neckupper",
    "head": r"head",
}
_SMPL_ROLE = {"pelvis": "pelvis", "spine1": "spine", "spine2": "spine", "spine3": "spine", "neck": "neck",
              "head": "head"}


# Words two conventions give two roles: a sided "hip" (Biovision: the thigh's joint; "Hips" alone: the
# pelvis) and "shoulder" (Mixamo: the collar; Biovision and SFU: the upper arm's joint).
_EITHER = {("pelvis", "hip"), ("collar", "shoulder")}


def _words(name: str) -> list[str]:
    name = re.split(r"[:|]", name)[-1]
    name = re.sub(r"([a-z0-9])([A-Z])", r"\1 \2", name)
    return [w for w in re.split(r"[\s_.\-]+", name.lower()) if w and not re.fullmatch(r"bip\d*|mixamorig|def|org", w)]


def name_says(name: str) -> tuple[str | None, str | None]:
    """(side, role) that a joint's name states: side "left"/"right"/None, role a key of ROLE_WORDS or None."""
    words = _words(name)
    side = next(({"l": "left", "left": "left", "r": "right", "right": "right"}[w] for w in words
                 if w in ("l", "left", "r", "right")), None)
    rest = "".join(w for w in words if w not in ("l", "left", "r", "right"))
    if side is None and rest[:1] in ("l", "r"):  # CMU's lfemur, DAZ's lthighbend
        for role, pattern in ROLE_WORDS.items():
            if re.fullmatch(pattern, rest[1:]):
                return ("left" if rest[0] == "l" else "right"), role
    role = next((r for r, pattern in ROLE_WORDS.items() if re.fullmatch(pattern, rest)), None)
    return side, role


def name_check(joints: dict[str, str]) -> dict:
    """How the names of a map's joints agree with what they were taken for: counts and the disagreements."""
    agree, silent, disagree = 0, 0, {}
    for smpl, name in joints.items():
        side, role = name_says(name)
        want_side, _, part = smpl.partition("_") if "_" in smpl else (None, "", smpl)
        want_role = _SMPL_ROLE.get(smpl, part)
        if (role, want_role) in _EITHER and side is not None:
            role = want_role  # Biovision's LeftHip is the thigh's joint, its LeftShoulder the upper arm's
        if role is None and side is None:
            silent += 1
        elif (role not in (None, want_role)) or (side not in (None, want_side)):
            disagree[smpl] = name
        else:
            agree += 1
    return {"agree": agree, "silent": silent, "disagree": disagree}


def select_joint_map(motion: SkeletonMotion, joint_map: str | os.PathLike | JointMap | None,
                     fmt: str) -> tuple[JointMap, dict]:
    """The map a loader uses and how it was chosen: the given one (a name, file or ``JointMap``), else
    :func:`find_joint_map`'s; a map made for another format than ``fmt`` is refused."""
    if joint_map is None:
        jmap, found = find_joint_map(motion, fmt)
    else:
        jmap = joint_map if isinstance(joint_map, JointMap) else load_joint_map(joint_map)
        found = {"joint_map_from": f"given: {jmap.name!r} ({jmap.path})"}
    check_map_format(jmap, fmt)
    return jmap, found
