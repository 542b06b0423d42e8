"""BVH files: parsing, forward kinematics, retargeting onto SMPL and clear errors for bad files."""

import gzip

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import mocap_rigs as rigs
from pose2clip.sources.bvh import bvh_forward_kinematics, choose_joint_map, load_bvh, parse_bvh, read_bvh
from pose2clip.formats.errors import PoseDataError
from pose2clip.sources.joint_maps import load_joint_map
from pose2clip.sources.retarget import retarget
from pose2clip.skeleton import forward_kinematics, joint_index
from pose2clip.sources.registry import get_loader

# A Mixamo-named skeleton in centimetres, y-up, facing +z, its left at +x, arms straight out
# (SMPL's rest pose has them lower: the retargeting must correct for that).
SKELETON = rigs.SKELETON  # name, parent, offset (cm)
ROOT_CHANNELS = "Xposition Yposition Zposition Zrotation Xrotation Yrotation"
JOINT_CHANNELS = "Zrotation Xrotation Yrotation"


def hierarchy_text(prefix: str = "", skeleton=SKELETON) -> str:
    """The HIERARCHY section of a skeleton, End Sites at the leaves."""
    def block(name: str, depth: int) -> list[str]:
        pad = "  " * depth
        _, parent, offset = next(j for j in skeleton if j[0] == name)
        kind = "ROOT" if parent is None else "JOINT"
        channels = f"6 {ROOT_CHANNELS}" if parent is None else f"3 {JOINT_CHANNELS}"
        lines = [f"{pad}{kind} {prefix}{name}", f"{pad}{{", f"{pad}  OFFSET {offset[0]:.4f} {offset[1]:.4f} {offset[2]:.4f}",
                 f"{pad}  CHANNELS {channels}"]
        children = [j[0] for j in skeleton if j[1] == name]
        for child in children:
            lines += block(child, depth + 1)
        if not children:
            lines += [f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0.0 5.0 0.0", f"{pad}  }}"]
        return lines + [f"{pad}}}"]
    return "\n".join(["HIERARCHY", *block("Hips", 0)]) + "\n"


def depth_first(skeleton, name="Hips"):
    """The joints in the order the HIERARCHY lists them (the order of the channel values)."""
    joint = next(j for j in skeleton if j[0] == name)
    return [joint] + [j for child in skeleton if child[1] == name for j in depth_first(skeleton, child[0])]


def bvh_text(frames: list[dict[str, tuple[float, ...]]], prefix: str = "", skeleton=SKELETON) -> str:
    """A complete BVH file at 30 fps; each frame maps joint names to channel values (default zeros)."""
    lines = [hierarchy_text(prefix, skeleton) + "MOTION", f"Frames: {len(frames)}", "Frame Time: 0.033333"]
    order = depth_first(skeleton)
    for frame in frames:
        values = []
        for name, parent, _ in order:
            default = (0, 95, 0, 0, 0, 0) if parent is None else (0, 0, 0)
            values += [f"{v:.5f}" for v in frame.get(name, default)]
        lines.append(" ".join(values))
    return "\n".join(lines) + "\n"


def raised_right_arm_frames():
    # Frame 0: the rest pose. Frame 1: the body turned 30 degrees, the right arm turned -90
    # degrees about z (from pointing at -x to pointing up), the left arm untouched.
    return [{}, {"Hips": (5, 95, -3, 0, 0, 30), "RightArm": (-90, 0, 0)}]


def joints_of(seq):
    pos, _ = forward_kinematics(seq.root_orient, seq.body_pose, seq.transl)
    return pos


def test_raised_right_arm_ends_above_the_head(tmp_path):
    path = tmp_path / "raise.bvh"
    path.write_text(bvh_text(raised_right_arm_frames()))
    [seq] = load_bvh(path)
    assert (seq.source, seq.sequence, seq.fps, len(seq)) == ("bvh", "raise", 30.0, 2)
    assert choose_joint_map(bvh_forward_kinematics(read_bvh(path))).name == "mixamo"
    pos = joints_of(seq)
    wrist, head = pos[:, joint_index("right_wrist")], pos[:, joint_index("head")]
    assert wrist[0, 1] < head[0, 1]
    assert wrist[1, 1] > head[1, 1] + 0.1
    # The left arm is unchanged: same local rotations, same place relative to the pelvis.
    left = [joint_index(n) for n in ("left_collar", "left_shoulder", "left_elbow", "left_wrist")]
    assert np.allclose(seq.body_pose[0, [j - 1 for j in left]], seq.body_pose[1, [j - 1 for j in left]], atol=1e-5)
    relative = pos[:, left] - pos[:, :1]
    assert np.allclose(relative[0], relative[1], atol=1e-4)


def test_rest_pose_correction_levels_the_arms(tmp_path):
    # SMPL's rest arms hang about 15 degrees; the BVH's rest arms are horizontal, and so must
    # be the retargeted ones.
    path = tmp_path / "tpose.bvh"
    path.write_text(bvh_text([{}]))
    pos = joints_of(load_bvh(path)[0])[0]
    for side in ("left", "right"):
        shoulder, wrist = pos[joint_index(f"{side}_shoulder")], pos[joint_index(f"{side}_wrist")]
        assert abs(wrist[1] - shoulder[1]) < 0.01
        assert abs(wrist[0] - shoulder[0]) > 0.4


def test_forward_kinematics_follows_channel_order():
    # Zrotation 90 then Xrotation 90 (intrinsic, as listed): Rz(90) @ Rx(90).
    text = bvh_text([{"LeftArm": (90, 90, 0)}])
    motion = bvh_forward_kinematics(parse_bvh(text, "x.bvh"), length_scale=0.01)
    arm = motion.names.index("LeftArm")
    expected = Rotation.from_euler("ZX", [90, 90], degrees=True).as_matrix()
    assert np.allclose(motion.rotations[0, arm], expected)
    fore = motion.names.index("LeftForeArm")
    assert np.allclose(motion.positions[0, fore] - motion.positions[0, arm], expected @ [0.26, 0, 0])
    assert np.allclose(motion.positions[0, 0], [0, 0.95, 0])
    assert "LeftHand_end" in motion.names


def test_namespaced_names_gzip_and_z_up(tmp_path):
    frames = raised_right_arm_frames()
    path = tmp_path / "raise.bvh.gz"
    path.write_bytes(gzip.compress(bvh_text(frames, prefix="mixamorig:").encode()))
    [seq] = load_bvh(path, joint_map="mixamo")
    assert seq.sequence == "raise"
    plain = tmp_path / "plain.bvh"
    plain.write_text(bvh_text(frames))
    assert np.allclose(seq.body_pose, load_bvh(plain)[0].body_pose, atol=1e-5)
    # A y-up file declared z-up would lie down: the motion contradicts it, and the error names both.
    with pytest.raises(PoseDataError, match="'z'.*'y'") as info:
        load_bvh(plain, up="z")
    assert info.value.field == "up"


def test_z_up_file(tmp_path):
    # The same skeleton and motion written z-up (y-up (x, y, z) is z-up (x, -z, y)).
    z_up = [(n, p, (o[0], -o[2], o[1])) for n, p, o in SKELETON]
    frames = [{"Hips": (0, 0, 95, 0, 0, 0)}, {"Hips": (5, 3, 95, 30, 0, 0), "RightArm": (0, 0, 90)}]
    path = tmp_path / "z.bvh"
    path.write_text(bvh_text(frames, skeleton=z_up))
    y_path = tmp_path / "y.bvh"
    y_path.write_text(bvh_text(raised_right_arm_frames()))
    [z_seq], [y_seq] = load_bvh(path, up="z"), load_bvh(y_path)
    assert np.allclose(z_seq.body_pose, y_seq.body_pose, atol=1e-5)
    assert np.allclose(z_seq.root_orient, y_seq.root_orient, atol=1e-5)


def test_unmapped_joints_fold_into_the_mapped_one_above(tmp_path):
    # An extra joint halfway down the left upper arm, bent 60 degrees: SMPL's upper arm must
    # still point from the source's shoulder to its elbow (the bend is folded into it).
    skeleton = [j for j in SKELETON if j[0] != "LeftForeArm"]
    skeleton += [("LeftArmMid", "LeftArm", (13, 0, 0)), ("LeftForeArm", "LeftArmMid", (13, 0, 0))]
    skeleton = [(n, "LeftForeArm" if n == "LeftHand" else p, o) for n, p, o in skeleton]
    frames = [{"LeftArmMid": (60, 0, 0), "LeftArm": (0, 0, 20)}]
    path = tmp_path / "bent.bvh"
    path.write_text(bvh_text(frames, skeleton=skeleton))
    motion = bvh_forward_kinematics(parse_bvh(path.read_text(), str(path)))
    shoulder, elbow = (motion.positions[0, motion.names.index(n)] for n in ("LeftArm", "LeftForeArm"))
    root_orient, body_pose, transl = retarget(motion, load_joint_map("mixamo"))  # the source's world
    pos, _ = forward_kinematics(root_orient, body_pose, transl)
    smpl = pos[0, joint_index("left_elbow")] - pos[0, joint_index("left_shoulder")]
    cos = smpl @ (elbow - shoulder) / np.linalg.norm(smpl) / np.linalg.norm(elbow - shoulder)
    assert np.degrees(np.arccos(min(cos, 1.0))) < 0.01
    assert choose_joint_map(motion).name == "mixamo"


def test_user_map_file(tmp_path):
    path = tmp_path / "raise.bvh"
    path.write_text(bvh_text(raised_right_arm_frames()))
    user_map = tmp_path / "mine.toml"
    user_map.write_text('name = "mine"\nformat = "bvh"\n[joints]\npelvis = "Hips"\nleft_hip = "LeftUpLeg"\n')
    [seq] = load_bvh(path, joint_map=user_map)
    # Joints the map leaves out keep their rest rotation relative to their parent (so the user
    # map was used: the shipped mixamo map would raise this arm).
    assert np.allclose(seq.body_pose[:, joint_index("right_shoulder") - 1], 0, atol=1e-6)


def replace_line(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new, 1)


def good_text() -> str:
    return bvh_text(raised_right_arm_frames())


BAD_FILES = {
    "no MOTION": (lambda t: t[: t.index("MOTION")], "MOTION"),
    "short frame line": (lambda t: t.rstrip("\n").rsplit(" ", 1)[0] + "\n", "MOTION frame 1"),
    "NaN value": (lambda t: t.rstrip("\n").rsplit(" ", 1)[0] + " nan\n", "MOTION frame 1"),
    "zero frame time": (lambda t: replace_line(t, "Frame Time: 0.033333", "Frame Time: 0"), "MOTION.Frame Time"),
    "no frame time": (lambda t: replace_line(t, "Frame Time: 0.033333\n", ""), "MOTION.Frame Time"),
    "empty motion": (lambda t: t[: t.index("Frames:")] + "Frames: 0\nFrame Time: 0.033333\n", "MOTION.Frames"),
    "bad channel": (lambda t: replace_line(t, "CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation"), "HIERARCHY.LeftUpLeg.CHANNELS"),
    "wrong channel count": (lambda t: replace_line(t, "CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 4 Zrotation Xrotation Yrotation"), "HIERARCHY.LeftUpLeg.CHANNELS"),
    "bad offset": (lambda t: replace_line(t, "OFFSET 9.0000 -7.0000", "OFFSET 9.0000 inf"), "HIERARCHY.LeftUpLeg.OFFSET"),
    "unclosed brace": (lambda t: t[: t.rindex("}")] + t[t.rindex("}") + 1 :], "HIERARCHY.Hips"),
    "no hierarchy": (lambda t: t[t.index("MOTION") :], "HIERARCHY"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_files_name_the_file_and_field(tmp_path, case):
    damage, field = BAD_FILES[case]
    path = tmp_path / "bad.bvh"
    path.write_text(damage(good_text()))
    with pytest.raises(PoseDataError) as info:
        load_bvh(path)
    assert info.value.path == str(path)
    assert info.value.field == field


def test_corrupt_gzip_and_missing_joints(tmp_path):
    path = tmp_path / "cut.bvh.gz"
    path.write_bytes(gzip.compress(good_text().encode())[:200])
    with pytest.raises(PoseDataError, match="cut.bvh.gz.*gzip"):
        load_bvh(path)
    # A map naming a joint that the file lacks: the error names the joint.
    no_toes = good_text().replace("LeftToeBase", "LeftToe")
    path = tmp_path / "no_toes.bvh"
    path.write_text(no_toes)
    with pytest.raises(PoseDataError, match="LeftToeBase") as info:
        load_bvh(path, joint_map="mixamo")
    assert info.value.field == "joint 'LeftToeBase'"
    [seq] = load_bvh(path)  # no shipped map fits: the skeleton is recognised from its shape
    report = seq.import_report
    assert report["joint_map_from"].startswith("recognised") and report["joints"]["left_foot"] == "LeftToe"
    assert report["shipped_maps_lacking"]["mixamo"] == ["LeftToeBase"]
    three = "\n".join(["HIERARCHY", "ROOT A", "{", "OFFSET 0 0 0", "CHANNELS 3 Xrotation Yrotation Zrotation",
                        "JOINT B", "{", "OFFSET 0 1 0", "CHANNELS 3 Xrotation Yrotation Zrotation", "End Site",
                        "{", "OFFSET 0 1 0", "}", "}", "}", "MOTION", "Frames: 1", "Frame Time: 0.1", "0 0 0 0 0 0"])
    path.write_text(three + "\n")
    with pytest.raises(PoseDataError, match="humanoid") as info:
        load_bvh(path)  # not a humanoid: refused, naming how to pass a map
    assert info.value.field == "joint names" and "options = { joint_map" in info.value.expected


def test_registered_as_the_bvh_source():
    assert get_loader("bvh") is load_bvh


def test_step_keeps_original_frame_indices(tmp_path):
    path = tmp_path / "raise.bvh"
    path.write_text(bvh_text(raised_right_arm_frames() * 3))
    [every], [second] = load_bvh(path), load_bvh(path, step=2)
    assert second.frame.tolist() == [0, 2, 4]
    assert np.allclose(second.body_pose, every.body_pose[::2])
    with pytest.raises(ValueError, match="step"):
        load_bvh(path, step=0)


# A HumanIK / MotionBuilder-style rig: four spine joints, the clavicles branch off Spine1
# (below Spine2, which the map takes for SMPL's spine3, and far below the neck).
LOW_CLAVICLE_SKELETON = [
    (name, "Spine1" if name in ("LeftShoulder", "RightShoulder") else parent,
     (offset[0], 22, 0) if name in ("LeftShoulder", "RightShoulder") else offset)
    for name, parent, offset in SKELETON
]


def test_clavicles_branching_off_the_spine_below_the_neck_retarget(tmp_path):
    path = tmp_path / "humanik.bvh"
    path.write_text(bvh_text(raised_right_arm_frames(), prefix="mixamorig:", skeleton=LOW_CLAVICLE_SKELETON))
    [seq] = load_bvh(path, joint_map="mixamo")
    pos = joints_of(seq)
    wrist, head = pos[:, joint_index("right_wrist")], pos[:, joint_index("head")]
    assert wrist[0, 1] < head[0, 1] and wrist[1, 1] > head[1, 1] + 0.1  # the raised arm ends over the head
    reference = tmp_path / "mixamo.bvh"
    reference.write_text(bvh_text(raised_right_arm_frames(), prefix="mixamorig:"))
    [standard] = load_bvh(reference, joint_map="mixamo")
    # Same bone directions: the same SMPL pose as the standard rig, whatever the branch point.
    assert np.abs(joints_of(standard) - pos).max() < 0.02


def test_a_map_that_puts_a_joint_above_its_parent_is_still_refused(tmp_path):
    from dataclasses import replace

    path = tmp_path / "raise.bvh"
    path.write_text(bvh_text(raised_right_arm_frames()))
    base = load_joint_map("mixamo")
    swapped = replace(base, joints=dict(base.joints, left_knee="LeftUpLeg", left_hip="LeftLeg"))
    with pytest.raises(PoseDataError) as err:
        retarget(bvh_forward_kinematics(read_bvh(path)), swapped)
    assert err.value.field == "joints.left_knee" and "nor above it" in err.value.expected
