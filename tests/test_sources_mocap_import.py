"""Importing a user's mocap: every rig convention imported right, or refused with a reason.

Files are written by ``mocap_rigs`` as the real rigs are (T-pose, +X bones as in the Bandai Namco
rigs with position channels on every joint and a ``joint_Root``, +Y bones, Z-up, decimetres and
millimetres), all holding one person's walk; each import is checked against the file's own
forward kinematics computed in the test.
"""

import codecs
import gzip
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import mocap_rigs as rigs
from pose2clip.formats.errors import PoseDataError
from pose2clip.skeleton import forward_kinematics
from pose2clip.sources import plausibility
from pose2clip.sources.asf_amc import load_amc
from pose2clip.sources.bvh import bvh_forward_kinematics, load_bvh, read_bvh
from pose2clip.sources.joint_maps import load_joint_map
from pose2clip.sources.retarget import resolve_joints, retarget

SAMPLE = Path(__file__).resolve().parents[1] / "datasets" / "sample"
ROOT, LOCAL = rigs.walking_motion()
BANDAI_NAMES = {
    "Hips": "Hips", "Spine": "Spine", "Spine1": "Chest", "Spine2": "Chest2", "Neck": "Neck", "Head": "Head",
    "LeftShoulder": "Shoulder_L", "LeftArm": "UpperArm_L", "LeftForeArm": "LowerArm_L", "LeftHand": "Hand_L",
    "RightShoulder": "Shoulder_R", "RightArm": "UpperArm_R", "RightForeArm": "LowerArm_R", "RightHand": "Hand_R",
    "LeftUpLeg": "UpperLeg_L", "LeftLeg": "LowerLeg_L", "LeftFoot": "Foot_L", "LeftToeBase": "Toes_L",
    "RightUpLeg": "UpperLeg_R", "RightLeg": "LowerLeg_R", "RightFoot": "Foot_R", "RightToeBase": "Toes_R",
}
RIGS = {
    "plus_x": dict(bind="plus_x"),
    "plus_y": dict(bind="plus_y", seed=1),
    "z_up": dict(world=rigs.Y_UP_TO_Z_UP),
    "z_up_millimetres_plus_x": dict(bind="plus_x", world=rigs.Y_UP_TO_Z_UP, scale=10.0, seed=2),
    "decimetres": dict(scale=0.1),
    "bandai_layout": dict(bind="plus_x", six_channels=True, top_root="joint_Root", names=BANDAI_NAMES, seed=3),
}
UNITS = {"z_up_millimetres_plus_x": "mm", "decimetres": "dm"}


def write_map(path: Path, names: dict[str, str], swap: bool = False) -> Path:
    """A user's TOML map from SMPL joints to the rig's names (left and right swapped when asked)."""
    flip = {"left": "right", "right": "left"}
    lines = ['name = "mine"', 'format = "bvh"', "[joints]"]
    for smpl, generic in rigs.SMPL_OF.items():
        side, _, rest = smpl.partition("_")
        key = f"{flip[side]}_{rest}" if swap and side in flip else smpl
        lines.append(f'{key} = "{names.get(generic, generic)}"')
    path.write_text("\n".join(lines) + "\n")
    return path


def load(tmp_path: Path, name: str, **kw):
    path = tmp_path / f"{name}.bvh"
    path.write_text(rigs.rig_text(ROOT, LOCAL, **kw))
    joint_map = write_map(tmp_path / f"{name}.toml", kw["names"]) if "names" in kw else None
    return load_bvh(path, joint_map=joint_map)[0]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return load(tmp_path_factory.mktemp("tpose"), "tpose")


def test_the_tpose_rig_follows_its_own_forward_kinematics(reference):
    error = rigs.smpl_bone_error_deg(reference, rigs.source_positions(ROOT, LOCAL))
    assert error < 5.0  # the pelvis-to-hip bones differ by the two skeletons' rest geometry
    report = reference.import_report
    assert report["rest_from_geometry"] == [] and report["plausible"]
    assert (report["up"], report["up_from"], report["unit"]) == ("y", "detected", "cm")


@pytest.mark.parametrize("rig", sorted(RIGS))
def test_every_bone_axis_convention_imports_like_the_tpose_rig(tmp_path, reference, rig):
    kw = RIGS[rig]
    seq = load(tmp_path, rig, **kw)
    world = kw.get("world", np.eye(3))
    error = rigs.smpl_bone_error_deg(seq, rigs.source_positions(ROOT, LOCAL, world), world)
    expected = rigs.smpl_bone_error_deg(reference, rigs.source_positions(ROOT, LOCAL))
    assert abs(error - expected) < 0.5, (error, expected)
    joints, _ = forward_kinematics(seq.root_orient, seq.body_pose, seq.transl)
    ref_joints, _ = forward_kinematics(reference.root_orient, reference.body_pose, reference.transl)
    assert np.abs(joints - ref_joints).max() < 0.02
    report = seq.import_report
    assert report["up"] == ("z" if "world" in kw else "y") and report["up_from"] == "detected"
    assert report["unit"] == UNITS.get(rig, "cm")
    assert report["plausible"]
    if kw.get("bind", "tpose") != "tpose":
        assert "pelvis" in report["rest_from_geometry"] or kw["bind"] == "plus_y"
        assert "left_hip" in report["rest_from_geometry"]


def test_the_twist_of_plus_x_limbs_comes_from_the_bend(tmp_path, reference):
    # Local rotations (not only joint positions) match the T-pose rig's: hips, knees, shoulders.
    seq = load(tmp_path, "plus_x", bind="plus_x")
    a = Rotation.from_rotvec(seq.body_pose.reshape(-1, 3))
    b = Rotation.from_rotvec(reference.body_pose.reshape(-1, 3))
    degrees = np.degrees((a.inv() * b).magnitude()).reshape(len(seq), 21).max(axis=0)
    for joint in ("left_hip", "right_hip", "left_knee", "right_knee", "left_shoulder", "right_shoulder"):
        assert degrees[rigs_index(joint)] < 12, (joint, degrees[rigs_index(joint)])


def rigs_index(smpl_joint: str) -> int:
    from pose2clip.skeleton import joint_index

    return joint_index(smpl_joint) - 1  # body_pose leaves out the pelvis


def test_a_declared_up_axis_the_motion_contradicts_is_an_error(tmp_path):
    path = tmp_path / "z.bvh"
    path.write_text(rigs.rig_text(ROOT, LOCAL, world=rigs.Y_UP_TO_Z_UP))
    with pytest.raises(PoseDataError, match=r"'y'.*'z'") as info:
        load_bvh(path, up="y")
    assert info.value.field == "up"
    assert load_bvh(path, up="z")[0].import_report["up_from"] == "declared"


def test_a_map_with_left_and_right_swapped_is_refused_or_kept_and_counted(tmp_path):
    path = tmp_path / "walk.bvh"
    path.write_text(rigs.rig_text(ROOT, LOCAL))
    swapped = write_map(tmp_path / "swapped.toml", {}, swap=True)
    with pytest.raises(PoseDataError, match="left and right swapped") as info:
        load_bvh(path, joint_map=swapped)
    assert info.value.field == "plausibility" and "keep_implausible" in info.value.expected
    [kept] = load_bvh(path, joint_map=swapped, keep_implausible=True)
    gate = kept.import_report["plausibility"]
    assert not kept.import_report["plausible"]
    assert gate["left_right"] == {"hips": "swapped", "shoulders": "swapped"}


def retargeted_walk(tmp_path):
    """The Mixamo-named test walk: its source motion, the SMPL joints' source indices and its SMPL retarget."""
    path = tmp_path / "walk.bvh"
    path.write_text(rigs.rig_text(ROOT, LOCAL))
    motion = bvh_forward_kinematics(read_bvh(path), 0.01)
    jmap = load_joint_map("mixamo")
    return (motion, resolve_joints(motion, jmap), *retarget(motion, jmap))


def test_the_gate_refuses_a_pelvis_rolled_as_in_the_bandai_failure(tmp_path):
    # The old failure: arm and leg bones right in the world, the pelvis rolled about 90 degrees.
    motion, index, root_orient, body_pose, transl = retargeted_walk(tmp_path)
    assert plausibility.check(motion.positions, index, root_orient, body_pose, transl)["problems"] == []
    roll = Rotation.from_euler("z", 90, degrees=True)
    rolled = (roll * Rotation.from_rotvec(root_orient)).as_rotvec()
    body = body_pose.copy()
    for hip in ("left_hip", "right_hip", "spine1"):  # children keep their world direction
        body[:, rigs_index(hip)] = (roll.inv() * Rotation.from_rotvec(body_pose[:, rigs_index(hip)])).as_rotvec()
    problems = plausibility.check(motion.positions, index, rolled, body, transl)["problems"]
    assert any("pelvis->" in p for p in problems), problems


@pytest.mark.parametrize("joint, degrees", [("left_elbow", 90), ("right_hip", -100)])
def test_the_gate_refuses_a_limb_turned_about_its_own_bone(tmp_path, joint, degrees):
    # A forearm rolled or a thigh turned in keeps every bone's direction: only the hinge shows it.
    from pose2clip.skeleton import rest_joints, rest_offsets

    motion, index, root_orient, body_pose, transl = retargeted_walk(tmp_path)
    right = plausibility.check(motion.positions, index, root_orient, body_pose, transl)
    assert right["problems"] == [] and max(right["hinge_twist_deg"].values()) < 35, right["hinge_twist_deg"]
    child = {"left_elbow": "left_wrist", "right_hip": "right_knee"}[joint]
    bone = rest_offsets(rest_joints())[rigs_index(child) + 1]
    twist = Rotation.from_rotvec(np.radians(degrees) * bone / np.linalg.norm(bone))
    body = body_pose.copy()
    body[:, rigs_index(joint)] = (Rotation.from_rotvec(body_pose[:, rigs_index(joint)]) * twist).as_rotvec()
    if joint == "right_hip":  # the knee keeps its world rotation: only the thigh is turned
        knee = rigs_index("right_knee")
        body[:, knee] = (twist.inv() * Rotation.from_rotvec(body_pose[:, knee])).as_rotvec()
    gate = plausibility.check(motion.positions, index, root_orient, body, transl)
    assert gate["mean_bone_error_deg"] == pytest.approx(right["mean_bone_error_deg"], abs=0.01)  # directions agree
    name = joint.replace("_", " ")
    assert any(f"SMPL's {name} is turned" in p for p in gate["problems"]), gate["problems"]
    assert gate["hinge_twist_deg"][joint] == pytest.approx(abs(degrees), abs=20)


def test_the_gate_refuses_a_head_turned_backwards(tmp_path):
    motion, index, root_orient, body_pose, transl = retargeted_walk(tmp_path)
    assert plausibility.check(motion.positions, index, root_orient, body_pose, transl)["head_turn_deg"] < 40
    body = body_pose.copy()
    head = rigs_index("head")
    body[:, head] = (Rotation.from_rotvec(body_pose[:, head]) * Rotation.from_euler("y", 170, degrees=True)).as_rotvec()
    gate = plausibility.check(motion.positions, index, root_orient, body, transl)
    assert any("SMPL's head faces" in p for p in gate["problems"]), gate["problems"]


def test_a_map_for_asf_is_refused_for_bvh(tmp_path):
    path = tmp_path / "walk.bvh"
    path.write_text(rigs.rig_text(ROOT, LOCAL))
    with pytest.raises(PoseDataError, match="for ASF files") as info:
        load_bvh(path, joint_map="cmu_asf")
    assert info.value.field == "format"
    with pytest.raises(PoseDataError, match="for BVH files"):
        load_amc(SAMPLE / "cmu/test.amc.gz", joint_map="mixamo")


def test_every_missing_joint_is_named(tmp_path):
    path = tmp_path / "walk.bvh"
    path.write_text(rigs.rig_text(ROOT, LOCAL, names={"LeftToeBase": "LeftToe", "RightToeBase": "RightToe"}))
    with pytest.raises(PoseDataError) as info:
        load_bvh(path, joint_map="mixamo")
    assert "'LeftToeBase', 'RightToeBase'" in info.value.found


# ---- text and syntax, each compared with the plain file ----------------------------------------

def plain_text() -> str:
    return rigs.rig_text(ROOT[:4], {k: v[:4] for k, v in LOCAL.items()})


TEXT_CASES = {
    "utf8_bom": lambda t: codecs.BOM_UTF8 + t.encode(),
    "utf16_bom": lambda t: t.encode("utf-16"),
    "utf16_no_bom": lambda t: t.encode("utf-16-le"),
    "latin1_name": lambda t: t.replace("LeftHand", "LeftHand\xe9").encode("latin-1"),
    "cp1252_name": lambda t: t.replace("JOINT Head", "JOINT Head\u2019s").encode("cp1252"),
    "cr_only_line_ends": lambda t: t.replace("\n", "\r").encode(),
    "crlf_line_ends": lambda t: t.replace("\n", "\r\n").encode(),
    "lower_case_keywords": lambda t: t.replace("End Site", "End site").replace("HIERARCHY", "hierarchy").replace(
        "CHANNELS", "channels").replace("OFFSET", "Offset").replace("MOTION", "Motion").replace(
        "Frame Time:", "frame time:").replace("Xrotation", "XROTATION").encode(),
    "biped_names_with_spaces": lambda t: t.replace("JOINT LeftUpLeg", "JOINT Bip01 L Thigh").replace(
        "JOINT RightUpLeg", "JOINT Bip01 R Thigh").encode(),
}
RENAMED = {  # the joints a case renames, for the user's map
    "biped_names_with_spaces": {"LeftUpLeg": "Bip01 L Thigh", "RightUpLeg": "Bip01 R Thigh"},
    "latin1_name": {"LeftHand": "LeftHand\xe9"},
    "cp1252_name": {"Head": "Head\u2019s"},
}


@pytest.mark.parametrize("case", sorted(TEXT_CASES))
def test_text_variants_read_as_the_plain_file(tmp_path, case):
    plain = tmp_path / "plain.bvh"
    plain.write_text(plain_text())
    path = tmp_path / f"{case}.bvh"
    path.write_bytes(TEXT_CASES[case](plain_text()))
    if case in RENAMED:
        [seq] = load_bvh(path, joint_map=write_map(tmp_path / "renamed.toml", RENAMED[case]))
        assert set(RENAMED[case].values()) <= set(bvh_forward_kinematics(read_bvh(path)).names)
    else:
        [seq] = load_bvh(path)
    [expected] = load_bvh(plain)
    assert np.allclose(seq.body_pose, expected.body_pose, atol=1e-5)
    notes = " ".join(seq.import_report["notes"])
    if "utf16" in case:
        assert "UTF-16" in notes
    if case in ("latin1_name", "cp1252_name"):
        assert "not UTF-8" in notes


@pytest.mark.parametrize("declared", [3, 5, 6])
def test_a_frame_count_that_disagrees_reads_what_is_there_and_says_so(tmp_path, declared):
    path = tmp_path / "count.bvh.gz"
    text = rigs.rig_text(ROOT[:4], {k: v[:4] for k, v in LOCAL.items()}, frames_declared=declared)
    path.write_bytes(gzip.compress(text.encode()))
    [seq] = load_bvh(path)
    assert len(seq) == 4
    assert seq.import_report["notes"] == [f"the header says {declared} frames, the file holds 4: read 4"]


def test_an_asf_and_amc_with_latin1_bytes_in_comments_read(tmp_path):
    asf = (SAMPLE / "cmu/test.asf").read_bytes()
    (tmp_path / "test.asf").write_bytes(b"# Aufnahme: Bj\xf6rn (HDM05)\n" + asf)
    amc = gzip.decompress((SAMPLE / "cmu/test.amc.gz").read_bytes()).decode()  # CR LF line ends, as released
    three = amc.split("\r\n4\r\n")[0]
    (tmp_path / "test.amc").write_bytes(b"# Gel\xe4nde\r\n" + three.encode() + b"\r\n")
    [seq] = load_amc(tmp_path / "test.amc")
    assert len(seq) == 3
    assert any("not UTF-8" in n for n in seq.import_report["notes"])
    [full] = load_amc(SAMPLE / "cmu/test.amc.gz", step=1)
    assert np.allclose(seq.body_pose, full.body_pose[:3], atol=1e-5)


def test_joint_names_with_spaces_survive_the_map(tmp_path):
    names = {"LeftUpLeg": "Bip01 L Thigh", "RightUpLeg": "Bip01 R Thigh", "Hips": "Bip01 Pelvis"}
    path = tmp_path / "biped.bvh"
    path.write_text(rigs.rig_text(ROOT, LOCAL, names=names))
    motion = bvh_forward_kinematics(read_bvh(path))
    assert motion.names[0] == "Bip01 Pelvis"
    jmap = load_joint_map(write_map(tmp_path / "biped.toml", names))
    assert resolve_joints(motion, replace(jmap))[0] == 0


# ---- rigs recognised without a map ----------------------------------------------------------------

def side_names(pattern: dict[str, str]) -> dict[str, str]:
    """Names of a convention: ``{generic: name}`` with ``{s}``/``{S}``/``{side}`` filled for both sides."""
    out = {}
    for generic, name in pattern.items():
        if "{" not in name:
            out[generic] = name
            continue
        for side, s, big, word in (("Left", "l", "L", "Left"), ("Right", "r", "R", "Right")):
            out[generic.replace("Left", side)] = name.format(s=s, S=big, side=word)
    return out


CONVENTIONS = {
    "biped": ({"Hips": "Bip01 Pelvis", "Spine": "Bip01 Spine", "Spine1": "Bip01 Spine1", "Spine2": "Bip01 Spine2",
               "Neck": "Bip01 Neck", "Head": "Bip01 Head", "LeftUpLeg": "Bip01 {S} Thigh", "LeftLeg": "Bip01 {S} Calf",
               "LeftFoot": "Bip01 {S} Foot", "LeftToeBase": "Bip01 {S} Toe0", "LeftShoulder": "Bip01 {S} Clavicle",
               "LeftArm": "Bip01 {S} UpperArm", "LeftForeArm": "Bip01 {S} Forearm", "LeftHand": "Bip01 {S} Hand"},
              dict(top_root="Bip01", extra=[("LeftUpLeg", "Spine", (9, -17, 0)), ("RightUpLeg", "Spine", (-9, -17, 0))])),
    "unreal": ({"Hips": "pelvis", "Spine": "spine_01", "Spine1": "spine_02", "Spine2": "spine_03", "Neck": "neck_01",
                "Head": "head", "LeftUpLeg": "thigh_{s}", "LeftLeg": "calf_{s}", "LeftFoot": "foot_{s}",
                "LeftToeBase": "ball_{s}", "LeftShoulder": "clavicle_{s}", "LeftArm": "upperarm_{s}",
                "LeftForeArm": "lowerarm_{s}", "LeftHand": "hand_{s}"}, dict(world=rigs.Y_UP_TO_Z_UP)),
    "makehuman": ({"Hips": "hips", "Spine": "spine", "Spine1": "chest", "Spine2": "chest1", "Neck": "neck",
                   "Head": "head", "LeftUpLeg": "thigh.{S}", "LeftLeg": "shin.{S}", "LeftFoot": "foot.{S}",
                   "LeftToeBase": "toe.{S}", "LeftShoulder": "clavicle.{S}", "LeftArm": "upper_arm.{S}",
                   "LeftForeArm": "forearm.{S}", "LeftHand": "hand.{S}"}, dict(world=rigs.Y_UP_TO_Z_UP, scale=0.1)),
    "daz": ({"Hips": "hip", "Spine": "abdomenLower", "Spine1": "abdomenUpper", "Spine2": "chestLower",
             "Neck": "neckLower", "Head": "head", "LeftUpLeg": "{s}ThighBend", "LeftLeg": "{s}Shin",
             "LeftFoot": "{s}Foot", "LeftToeBase": "{s}Toe", "LeftShoulder": "{s}Collar", "LeftArm": "{s}ShldrBend",
             "LeftForeArm": "{s}ForearmBend", "LeftHand": "{s}Hand"}, {}),
    "xsens_mvn": ({"Hips": "Pelvis", "Spine": "L5", "Spine1": "L3", "Spine2": "T8", "Neck": "Neck", "Head": "Head",
                   "LeftUpLeg": "{side}UpperLeg", "LeftLeg": "{side}LowerLeg", "LeftFoot": "{side}Foot",
                   "LeftToeBase": "{side}Toe", "LeftShoulder": "{side}Shoulder", "LeftArm": "{side}UpperArm",
                   "LeftForeArm": "{side}ForeArm", "LeftHand": "{side}Hand"}, dict(scale=10.0)),
    "unity_humanoid": ({"Hips": "Hips", "Spine": "Spine", "Spine1": "Chest", "Spine2": "UpperChest", "Neck": "Neck",
                        "Head": "Head", "LeftUpLeg": "{side}UpperLeg", "LeftLeg": "{side}LowerLeg",
                        "LeftFoot": "{side}Foot", "LeftToeBase": "{side}Toes", "LeftShoulder": "{side}Shoulder",
                        "LeftArm": "{side}UpperArm", "LeftForeArm": "{side}LowerArm", "LeftHand": "{side}Hand"}, {}),
    "rokoko": ({"Hips": "Hips", "Spine": "Spine1", "Spine1": "Spine2", "Spine2": "Spine3", "Neck": "Neck",
                "Head": "Head", "LeftUpLeg": "{side}Thigh", "LeftLeg": "{side}Shin", "LeftFoot": "{side}Foot",
                "LeftToeBase": "{side}Toe", "LeftShoulder": "{side}Shoulder", "LeftArm": "{side}Arm",
                "LeftForeArm": "{side}ForeArm", "LeftHand": "{side}Hand"}, dict(scale=0.01)),
    "bandai_namco": ({k: v for k, v in BANDAI_NAMES.items()},
                     dict(bind="plus_x", six_channels=True, top_root="joint_Root", seed=5)),
    "names_that_say_nothing": ({n: f"j{i:02d}" for i, n in enumerate(rigs.NAMES)},
                               dict(bind="plus_x", world=rigs.Y_UP_TO_Z_UP, scale=10.0, seed=6)),
}
FINGERS = [(f"{side}Hand{finger}{k}", f"{side}Hand" if k == 1 else f"{side}Hand{finger}{k - 1}",
            ((1 if side == "Left" else -1) * (3 if k == 1 else 2.5), 0, (finger - 2.5) * 1.5))
           for side in ("Left", "Right") for finger in range(1, 5) for k in (1, 2, 3)]
EXTRAS = FINGERS + [("HeadTop_End", "Head", (0, 18, 0)), ("LeftToe_End", "LeftToeBase", (0, 0, 6)),
                    ("RightToe_End", "RightToeBase", (0, 0, 6)), ("Prop1", "Hips", (0, 0, 8)),
                    # twist and helper joints beside the limbs (Unreal's *_twist_01_*), a weapon in the right hand
                    ("LeftArmTwist", "LeftArm", (10, 0, 0)), ("LeftForeArmTwist", "LeftForeArm", (12, 0, 0)),
                    ("RightArmTwist", "RightArm", (-10, 0, 0)), ("RightForeArmTwist", "RightForeArm", (-12, 0, 0)),
                    ("LeftUpLegTwist", "LeftUpLeg", (0, -20, 0)), ("RightUpLegTwist", "RightUpLeg", (0, -20, 0)),
                    ("Weapon", "RightHand", (-6, 0, 12))]


@pytest.mark.parametrize("convention", sorted(CONVENTIONS))
def test_rigs_of_every_convention_are_recognised_without_a_map(tmp_path, reference, convention):
    pattern, kw = CONVENTIONS[convention]
    names = side_names(pattern) if convention != "names_that_say_nothing" else pattern
    path = tmp_path / f"{convention}.bvh"
    kw = dict(kw, extra=kw.get("extra", []) + EXTRAS)
    path.write_text(rigs.rig_text(ROOT, LOCAL, names=names, **kw))
    [seq] = load_bvh(path)
    report = seq.import_report
    assert report["joint_map_from"].startswith("recognised") and report["plausible"]
    generic = {v: k for k, v in names.items()}
    assert {smpl: generic.get(joint, joint) for smpl, joint in report["joints"].items()} == rigs.SMPL_OF
    # The name tables agree with every joint of the named conventions, and find nothing in j00...
    said = report["names"]
    assert said["disagree"] == {}
    assert said["silent"] == (22 if convention == "names_that_say_nothing" else 0)
    world = kw.get("world", np.eye(3))
    error = rigs.smpl_bone_error_deg(seq, rigs.source_positions(ROOT, LOCAL, world), world)
    expected = rigs.smpl_bone_error_deg(reference, rigs.source_positions(ROOT, LOCAL))
    assert abs(error - expected) < 0.5, (error, expected)


def test_mixamo_names_keep_the_shipped_map(tmp_path):
    path = tmp_path / "mixamo.bvh"
    path.write_text(rigs.rig_text(ROOT[:4], {k: v[:4] for k, v in LOCAL.items()},
                                  names={n: f"mixamorig:{n}" for n in rigs.NAMES}, extra=EXTRAS))
    [seq] = load_bvh(path)
    assert seq.import_report["joint_map_from"] == "shipped map 'mixamo' (every joint it names is in the file)"


def test_a_partial_map_still_finds_the_up_axis_from_the_shape(tmp_path):
    path = tmp_path / "z.bvh"
    path.write_text(rigs.rig_text(ROOT, LOCAL, world=rigs.Y_UP_TO_Z_UP))
    partial = tmp_path / "partial.toml"
    partial.write_text('format = "bvh"\n[joints]\npelvis = "Hips"\nleft_hip = "LeftUpLeg"\nright_hip = "RightUpLeg"\n')
    [seq] = load_bvh(path, joint_map=partial)
    assert (seq.import_report["up"], seq.import_report["up_from"]) == ("z", "detected")
    joints, _ = forward_kinematics(seq.root_orient, seq.body_pose, seq.transl)
    assert (joints[:, 15, 1] > joints[:, 0, 1] + 0.3).all()  # standing, not lying


def test_binary_bytes_are_refused_naming_the_file(tmp_path):
    path = tmp_path / "binary.bvh"
    path.write_bytes(b"HIERARCHY\x00\x01\x02" * 50 + bytes(range(256)))
    with pytest.raises(PoseDataError) as info:
        load_bvh(path)
    assert info.value.path == str(path) and info.value.field == "file"


def test_left_and_right_from_names_only_when_the_motion_cannot_tell(tmp_path):
    # A still T-pose without toe joints: no forward direction in the motion.
    still = {k: v[:3] * 0 + np.eye(3) for k, v in LOCAL.items()}
    root = ROOT[:3] * 0 + [0, 95, 0]
    text = rigs.rig_text(root, still, names={"LeftToeBase": "LeftToe_End", "RightToeBase": "RightToe_End"})
    path = tmp_path / "still.bvh"
    path.write_text(text.replace("LeftUpLeg", "Thigh_L").replace("RightUpLeg", "Thigh_R"))
    [seq] = load_bvh(path)
    report = seq.import_report
    assert report["sides_from"] == "names" and report["joints"]["left_hip"] == "Thigh_L"
    assert report["plausibility"]["left_right"] == {"hips": "unchecked", "shoulders": "unchecked"}
    path.write_text(text.replace("LeftUpLeg", "ThighA").replace("RightUpLeg", "ThighB").replace(
        "LeftShoulder", "CollarA").replace("RightShoulder", "CollarB").replace("LeftArm", "UpperA").replace(
        "RightArm", "UpperB"))
    with pytest.raises(PoseDataError, match="left from right") as info:
        load_bvh(path)
    assert info.value.field == "joint names"
