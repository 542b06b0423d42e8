"""BVH files written the way real rigs are, for the import tests, with their own forward kinematics.

One person's motion (a T-pose skeleton in centimetres, y-up, facing +z, its left at +x, posed by
local rotations) is written out under other rigs' conventions without changing where any
joint goes:

- ``bind``: each joint's frame at rest, ``A_j`` (the rig's bone-axis convention). ``"tpose"``:
  identity (Mixamo, CMU); ``"plus_x"``: every joint's +X along its bone with a twist about it
  (the Bandai Namco Research rigs); ``"plus_y"``: +Y along the bone.
- ``world``: the turn from y-up to the file's world (z-up for Blender or MakeHuman exports).
- ``scale``: file units per centimetre (0.1 for decimetres, 10 for millimetres).
- ``names``: the joint names of the rig's convention (a dict from the generic names used here).

A file's offsets are ``M A_p^T o_c`` and its channels ``(W_p)^T W_j`` with ``W_j = M R_j A_j M^T``
(so a T-pose rig written z-up has a z-up rest pose, as Blender's exports do);
``source_positions`` is the file's forward kinematics computed here, apart from the project.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

# generic name, parent, T-pose offset (cm)
SKELETON = [
    ("Hips", None, (0, 0, 0)),
    ("LeftUpLeg", "Hips", (9, -7, 0)), ("LeftLeg", "LeftUpLeg", (0, -42, 0)),
    ("LeftFoot", "LeftLeg", (0, -40, 0)), ("LeftToeBase", "LeftFoot", (0, -6, 12)),
    ("RightUpLeg", "Hips", (-9, -7, 0)), ("RightLeg", "RightUpLeg", (0, -42, 0)),
    ("RightFoot", "RightLeg", (0, -40, 0)), ("RightToeBase", "RightFoot", (0, -6, 12)),
    ("Spine", "Hips", (0, 10, 0)), ("Spine1", "Spine", (0, 12, 0)), ("Spine2", "Spine1", (0, 12, 0)),
    ("Neck", "Spine2", (0, 15, 0)), ("Head", "Neck", (0, 10, 0)),
    ("LeftShoulder", "Spine2", (4, 10, 0)), ("LeftArm", "LeftShoulder", (12, 0, 0)),
    ("LeftForeArm", "LeftArm", (26, 0, 0)), ("LeftHand", "LeftForeArm", (25, 0, 0)),
    ("RightShoulder", "Spine2", (-4, 10, 0)), ("RightArm", "RightShoulder", (-12, 0, 0)),
    ("RightForeArm", "RightArm", (-26, 0, 0)), ("RightHand", "RightForeArm", (-25, 0, 0)),
]
NAMES = [j[0] for j in SKELETON]
PARENT = {n: p for n, p, _ in SKELETON}
OFFSET = {n: np.array(o, float) for n, _, o in SKELETON}
END_SITE = {"LeftToeBase": (0, 0, 5), "RightToeBase": (0, 0, 5), "Head": (0, 12, 0),
            "LeftHand": (10, 0, 0), "RightHand": (-10, 0, 0)}
# The generic joint that drives each SMPL joint here (the mixamo map).
SMPL_OF = {
    "pelvis": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "spine1": "Spine",
    "left_knee": "LeftLeg", "right_knee": "RightLeg", "spine2": "Spine1", "left_ankle": "LeftFoot",
    "right_ankle": "RightFoot", "spine3": "Spine2", "left_foot": "LeftToeBase", "right_foot": "RightToeBase",
    "neck": "Neck", "left_collar": "LeftShoulder", "right_collar": "RightShoulder", "head": "Head",
    "left_shoulder": "LeftArm", "right_shoulder": "RightArm", "left_elbow": "LeftForeArm",
    "right_elbow": "RightForeArm", "left_wrist": "LeftHand", "right_wrist": "RightHand",
}
# A person's elbow and ankle axes in this T-pose (bending by a positive angle flexes them).
ELBOW_AXIS = {"left": np.array([0.0, -0.866, 0.5]), "right": np.array([0.0, 0.866, -0.5])}
ANKLE_AXIS = {"left": np.array([-0.91, -0.39, 0.15]), "right": np.array([-0.91, 0.39, -0.15])}
Y_UP_TO_Z_UP = Rotation.from_euler("x", 90, degrees=True).as_matrix()  # (x, y, z) -> (x, -z, y)


def walking_motion(frames: int = 24) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Root positions (T, 3) in cm and local rotations (T, 3, 3) per joint of a walk-like motion.

    Knees and elbows bend the way a person's do (knees backward about +x, elbows forward),
    the hips swing, the trunk turns, the whole body walks and turns about the vertical.
    """
    t = np.linspace(0, 2 * np.pi, frames, endpoint=False)
    s = np.sin(t)
    local = {n: np.tile(np.eye(3), (frames, 1, 1)) for n in NAMES}

    def about(axis: np.ndarray, degrees: np.ndarray) -> np.ndarray:
        return Rotation.from_rotvec(np.radians(degrees)[:, None] * axis).as_matrix()

    def rot(axis: str, degrees: np.ndarray) -> np.ndarray:
        return Rotation.from_euler(axis, np.broadcast_to(degrees, (frames,))[:, None], degrees=True).as_matrix()

    local["Hips"] = rot("y", 40 * s)
    local["LeftUpLeg"] = rot("x", -25 * s)
    local["RightUpLeg"] = rot("x", 25 * s)
    local["LeftLeg"] = rot("x", 35 + 25 * s)
    local["RightLeg"] = rot("x", 35 - 25 * s)
    local["LeftFoot"] = about(ANKLE_AXIS["left"], -10 * s)
    local["RightFoot"] = about(ANKLE_AXIS["right"], 10 * s)
    local["Spine1"] = rot("y", -10 * s)
    local["Neck"] = rot("x", 10 + 5 * s)
    local["LeftArm"] = rot("z", -60 + 10 * s) @ rot("y", -15 * s)
    local["RightArm"] = rot("z", 60 - 10 * s) @ rot("y", 15 * s)
    local["LeftForeArm"] = about(ELBOW_AXIS["left"], 40 + 20 * s)
    local["RightForeArm"] = about(ELBOW_AXIS["right"], 40 - 20 * s)
    root = np.stack([20 * s, 95 + 2 * np.cos(2 * t), 40 * t], axis=1)
    return root, local


def world_pose(root: np.ndarray, local: dict[str, np.ndarray], extra=(), omit=()) -> tuple[dict, dict]:
    """World rotations and positions (cm, y-up) of the T-pose rig posed by local rotations.

    ``extra``: joints ``(name, parent, offset)`` added to the skeleton (fingers, props, twist
    joints); they keep their rest rotation.
    """
    names, parent, offset = extended(extra, omit)
    rotations, positions = {}, {}
    for n in names:
        p = parent[n]
        if p is None:
            rotations[n], positions[n] = local[n], root
        else:
            rotations[n] = rotations[p] @ local.get(n, np.eye(3)[None])
            positions[n] = positions[p] + rotations[p] @ offset[n]
    return rotations, positions


def extended(extra=(), omit=()) -> tuple[list[str], dict, dict]:
    """The skeleton's names (parents first), parents and offsets with extra joints added.

    An extra entry naming an existing joint moves it under another parent (3ds Max Biped hangs
    the thighs off ``Bip01 Spine``). ``omit``: joints left out (a joint that never turns, its children
    moved by ``extra``; a toe the rig has none of).
    """
    parent = {n: p for n, p in (dict(PARENT) | {e[0]: e[1] for e in extra}).items() if n not in omit}
    offset = dict(OFFSET) | {e[0]: np.array(e[2], float) for e in extra}
    return depth_first(parent=parent), parent, offset


def bind_frames(kind: str, seed: int = 0) -> dict[str, np.ndarray]:
    """Each joint's rest frame A_j under a rig convention (see the module docstring)."""
    if kind == "tpose":
        return {n: np.eye(3) for n in NAMES}
    axis = {"plus_x": np.array([1.0, 0, 0]), "plus_y": np.array([0, 1.0, 0])}[kind]
    rng = np.random.default_rng(seed)
    frames = {}
    for n in NAMES:
        children = [c for c in NAMES if PARENT[c] == n]
        main = next((c for c in children if c in ("Spine", "Neck", "LeftLeg", "RightLeg", "LeftFoot", "RightFoot",
                                                   "LeftToeBase", "RightToeBase", "Spine1", "Spine2", "Head",
                                                   "LeftArm", "RightArm", "LeftForeArm", "RightForeArm",
                                                   "LeftHand", "RightHand")), None)
        direction = OFFSET[main] if main else np.array(END_SITE.get(n, (0, 1, 0)), float)
        swing, _ = Rotation.align_vectors([direction], [axis])
        twist = Rotation.from_rotvec(axis * rng.uniform(-np.pi, np.pi))
        frames[n] = (swing * twist).as_matrix()
    return frames


def rig_text(root, local, bind="tpose", world=np.eye(3), scale=1.0, names=None, keyword_case=str,
             frames_declared=None, seed=0, six_channels=False, top_root=None, extra=(), order="ZXY", omit=(),
             ends=None) -> str:
    """The BVH text of the motion under a rig convention (see the module docstring).

    ``six_channels``: every joint carries position channels (holding its offset), as the Bandai
    Namco rigs do (``"zeros"``: holding zeros, as MakeHuman's exports do); ``top_root``: the name
    of an extra root joint above the hips (``joint_Root``);
    ``order``: the rotation channels' order (``"YXZ"``: Perception Neuron); ``omit`` (see ``extended``);
    ``ends``: End Site offsets (cm, T-pose) of joints that end a chain.
    """
    end_sites = END_SITE | (ends or {})
    names = names or {}
    a = bind_frames(bind, seed)
    all_names, parent, offsets = extended(extra, omit)
    for e in extra:
        if e[0] not in a:
            a[e[0]] = a[e[1]]
    rotations, positions = world_pose(root, local, extra, omit)
    w = {n: world @ rotations[n] @ a[n] @ world.T for n in all_names}
    lines = [keyword_case("HIERARCHY")]

    rotation_channels = " ".join(f"{axis}rotation" for axis in order)
    six = f"6 Xposition Yposition Zposition {rotation_channels}"

    def offset_of(n: str) -> np.ndarray:
        p = parent[n]
        return np.zeros(3) if p is None else world @ a[p].T @ offsets[n] * scale

    def block(n: str, depth: int) -> None:
        pad = "  " * depth
        p = parent[n]
        offset = offset_of(n)
        kind = keyword_case("ROOT") if p is None and top_root is None else keyword_case("JOINT")
        channels = six if p is None or six_channels else f"3 {rotation_channels}"
        lines.extend([f"{pad}{kind} {names.get(n, n)}", f"{pad}{{",
                      f"{pad}  {keyword_case('OFFSET')} {offset[0]:.6f} {offset[1]:.6f} {offset[2]:.6f}",
                      f"{pad}  {keyword_case('CHANNELS')} {channels}"])
        children = [c for c in all_names if parent[c] == n]
        for c in children:
            block(c, depth + 1)
        if not children:
            end = world @ a[n].T @ np.array(end_sites.get(n, (0, 5, 0)), float) * scale
            lines.extend([f"{pad}  {keyword_case('End Site')}", f"{pad}  {{",
                          f"{pad}    {keyword_case('OFFSET')} {end[0]:.6f} {end[1]:.6f} {end[2]:.6f}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    if top_root:
        lines.extend([f"{keyword_case('ROOT')} {top_root}", "{", f"  {keyword_case('OFFSET')} 0 0 0",
                      f"  {keyword_case('CHANNELS')} {six}"])
        block("Hips", 1)
        lines.append("}")
    else:
        block("Hips", 0)
    count = len(root) if frames_declared is None else frames_declared
    lines += [keyword_case("MOTION"), f"{keyword_case('Frames')}: {count}", f"{keyword_case('Frame Time')}: 0.033333"]
    listed = depth_first(parent=parent)
    for k in range(len(root)):
        values = [0.0] * 6 if top_root else []
        for n in listed:
            p = parent[n]
            rel = w[n][k] if p is None else w[p][k].T @ w[n][k]
            if p is None:
                values += list(world @ positions[n][k] * scale)
            elif six_channels == "zeros":  # MakeHuman's exporter: changes to the OFFSET, none
                values += [0.0, 0.0, 0.0]
            elif six_channels:
                values += list(offset_of(n))
            with warnings.catch_warnings():  # gimbal lock: any split of the angles is the same rotation
                warnings.simplefilter("ignore", UserWarning)
                values += list(Rotation.from_matrix(rel).as_euler(order, degrees=True))
        lines.append(" ".join(f"{v:.6f}" for v in values))
    return "\n".join(lines) + "\n"


def depth_first(name: str = "Hips", parent: dict | None = None) -> list[str]:
    """The joints in the order the HIERARCHY lists them."""
    parent = PARENT if parent is None else parent
    return [name] + [j for c in parent if parent[c] == name for j in depth_first(c, parent)]


def source_positions(root, local, world=np.eye(3)) -> dict[str, np.ndarray]:
    """Each joint's position (T, 3) in the file's world, in cm (the file's own FK, computed here)."""
    _, positions = world_pose(root, local)
    return {n: positions[n] @ world.T for n in NAMES}


def smpl_bone_error_deg(seq, positions: dict[str, np.ndarray], world=np.eye(3), lines: bool = False) -> float:
    """Mean angle (degrees) between SMPL's bones and the source's, after the heading canonicalisation removed.

    Both are compared in the y-up world; the heading is found per frame as the turn about the
    vertical that best aligns the two sets of bone vectors. ``lines``: the hip and shoulder lines
    (right to left) are compared too (a pelvis or chest turned about the spine shows there).
    """
    from pose2clip.skeleton import SMPL_JOINT_NAMES, SMPL_PARENTS, forward_kinematics

    smpl, _ = forward_kinematics(seq.root_orient, seq.body_pose, seq.transl)
    to_y = world.T
    src = {n: p[seq.frame] @ to_y.T for n, p in positions.items()}
    bones = [(SMPL_JOINT_NAMES[SMPL_PARENTS[c]], SMPL_JOINT_NAMES[c]) for c in range(1, 22)]
    bones = [(p, c) for p, c in bones if np.linalg.norm(OFFSET[SMPL_OF[c]]) > 0 and
             not (PARENT[SMPL_OF[c]] != SMPL_OF[p])]  # one-bone links: the same segment in both skeletons
    if lines:
        bones += [("right_hip", "left_hip"), ("right_shoulder", "left_shoulder")]
    a = np.stack([smpl[:, SMPL_JOINT_NAMES.index(c)] - smpl[:, SMPL_JOINT_NAMES.index(p)] for p, c in bones], 1)
    b = np.stack([src[SMPL_OF[c]] - src[SMPL_OF[p]] for p, c in bones], 1)
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    # yaw aligning b onto a: maximise sum a . Ry b over the xz plane
    num = np.sum(a[..., 0] * b[..., 2] - a[..., 2] * b[..., 0], axis=1)
    den = np.sum(a[..., 0] * b[..., 0] + a[..., 2] * b[..., 2], axis=1)
    yaw = np.arctan2(num, den)
    turned = np.einsum("tij,tbj->tbi", Rotation.from_euler("y", yaw[:, None]).as_matrix(), b)
    cos = np.clip(np.sum(a * turned, -1), -1, 1)
    return float(np.degrees(np.arccos(cos)).mean())
