"""Rigs laid out as real capture systems and tools write them, imported with no map.

Each file holds the walk of ``mocap_rigs`` under one convention's joint names, rest axes, channel
order, joint count and unit, as public files of that convention show them: Perception Neuron
(Axis Neuron export), LAFAN1, SFU, and the layouts real public files exposed in the checker
(``tools/check_mocap_library.py``): a toe joint hanging straight below the ankle, an old MakeHuman
rig whose legs hang off a ``Hips`` joint beside the spine, and MakeHuman's zeros in position
channels. Every import is compared with the file's own forward kinematics (``mocap_rigs``).
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import mocap_rigs as rigs
from pose2clip.formats.errors import PoseDataError
from pose2clip.sources.bvh import bvh_forward_kinematics, load_bvh, read_bvh

ROOT, LOCAL = rigs.walking_motion()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = tmp_path_factory.mktemp("tpose") / "tpose.bvh"
    path.write_text(rigs.rig_text(ROOT, LOCAL))
    return rigs.smpl_bone_error_deg(load_bvh(path)[0], rigs.source_positions(ROOT, LOCAL))


def imported(tmp_path, name: str, names: dict[str, str] | None = None, **kw):
    path = tmp_path / f"{name}.bvh"
    path.write_text(rigs.rig_text(ROOT, LOCAL, names=names, **kw))
    [seq] = load_bvh(path)
    error = rigs.smpl_bone_error_deg(seq, rigs.source_positions(ROOT, LOCAL, kw.get("world", np.eye(3))),
                                     kw.get("world", np.eye(3)))
    return seq.import_report, error


def sides(pattern: dict[str, str]) -> dict[str, str]:
    """``{generic: name}`` for both sides from ``Left...`` keys and ``{side}``/``{S}`` in the names."""
    out = {}
    for generic, name in pattern.items():
        for side, big in (("Left", "L"), ("Right", "R")):
            out[generic.replace("Left", side)] = name.format(side=side, S=big)
    return out


def finger_chains(side: str) -> list:
    """Perception Neuron's hand: a thumb of three joints, four fingers each off an ``InHand`` joint (cm)."""
    x = 1 if side == "Left" else -1
    out = [(f"{side}HandThumb1", f"{side}Hand", (2.7 * x, 0.2, 3.4)),
           (f"{side}HandThumb2", f"{side}HandThumb1", (4.0 * x, 0, 0)),
           (f"{side}HandThumb3", f"{side}HandThumb2", (2.8 * x, 0, 0))]
    for finger, z in (("Index", 2.1), ("Middle", 0.8), ("Ring", -0.1), ("Pinky", -1.3)):
        out += [(f"{side}InHand{finger}", f"{side}Hand", (3.5 * x, 0.55, z)),
                (f"{side}Hand{finger}1", f"{side}InHand{finger}", (5.6 * x, -0.1, z / 2)),
                (f"{side}Hand{finger}2", f"{side}Hand{finger}1", (3.9 * x, 0, 0)),
                (f"{side}Hand{finger}3", f"{side}Hand{finger}2", (2.2 * x, 0, 0))]
    return out


def test_perception_neuron(tmp_path, reference):
    # Axis Neuron's export: 6 channels on every joint in Y X Z order, Spine..Spine3, no toe joints
    # (an End Site under the foot), InHand joints under the fingers, centimetres, y-up.
    extra = [("Spine3", "Spine2", (0, 7, 0)), ("Neck", "Spine3", (0, 8, 0)),
             ("LeftShoulder", "Spine3", (4, 3, 0)), ("RightShoulder", "Spine3", (-4, 3, 0))]
    extra += finger_chains("Left") + finger_chains("Right")
    report, error = imported(
        tmp_path, "neuron", extra=extra, six_channels=True, order="YXZ", omit=("LeftToeBase", "RightToeBase"),
        ends={"LeftFoot": (0, -8, 19.6), "RightFoot": (0, -8, 19.6)})
    assert report["joint_map_from"].startswith("recognised") and report["plausible"]
    joints = report["joints"]
    assert {k: joints[k] for k in ("pelvis", "head", "neck", "left_hip", "left_knee", "left_ankle", "right_hip",
                                   "left_collar", "left_shoulder", "left_elbow", "left_wrist", "right_wrist")} == {
        "pelvis": "Hips", "head": "Head", "neck": "Neck", "left_hip": "LeftUpLeg", "left_knee": "LeftLeg",
        "left_ankle": "LeftFoot", "right_hip": "RightUpLeg", "left_collar": "LeftShoulder", "left_shoulder": "LeftArm",
        "left_elbow": "LeftForeArm", "left_wrist": "LeftHand", "right_wrist": "RightHand"}
    assert "left_foot" not in joints and report["sides_from"] == "motion"  # no toes: the knees' bend says forward
    assert report["names"]["disagree"] == {} and (report["up"], report["unit"]) == ("y", "cm")
    assert error < reference + 3.0, (error, reference)  # SMPL's toes keep their rest: the foot bone differs


def test_lafan1(tmp_path, reference):
    # Ubisoft LAFAN1: every joint's +X along its bone (the rest pose lies along +X), 6 channels on every
    # joint in Z Y X order, toes named LeftToe, centimetres, y-up.
    names = {"LeftToeBase": "LeftToe", "RightToeBase": "RightToe"}
    report, error = imported(tmp_path, "lafan1", names=names, bind="plus_x", six_channels=True, order="ZYX",
                                seed=11)
    assert report["joint_map_from"].startswith("recognised") and report["plausible"]
    generic = {v: k for k, v in names.items()}
    assert {smpl: generic.get(j, j) for smpl, j in report["joints"].items()} == rigs.SMPL_OF
    assert report["rest_from_geometry"]  # the rest pose does not stand: the geometry decided
    assert abs(error - reference) < 0.5, (error, reference)


def test_sfu(tmp_path, reference):
    # SFU's BVH skeleton (joint order as a public converter's column table lists it): Hips, the legs
    # with toes, Spine, Spine1, Neck, Head, collars, two joints under each hand; 3 rotation channels.
    extra = [("Neck", "Spine1", (0, 27, 0)), ("LeftShoulder", "Spine1", (4, 22, 0)),
             ("RightShoulder", "Spine1", (-4, 22, 0)),
             ("LeftHandThumb", "LeftHand", (3, 0, 3)), ("L_Wrist_End", "LeftHand", (8, 0, 0)),
             ("RightHandThumb", "RightHand", (-3, 0, 3)), ("R_Wrist_End", "RightHand", (-8, 0, 0))]
    report, error = imported(tmp_path, "sfu", extra=extra, omit=("Spine2",), order="ZYX")
    assert report["joint_map_from"].startswith("recognised") and report["plausible"]
    joints = report["joints"]
    assert (joints["pelvis"], joints["spine1"], joints["neck"], joints["head"]) == ("Hips", "Spine", "Neck", "Head")
    assert (joints["left_foot"], joints["left_wrist"], joints["right_collar"]) == ("LeftToeBase", "LeftHand",
                                                                                   "RightShoulder")
    assert error < reference + 3.0, (error, reference)  # SMPL has a spine joint more: one keeps its rest


def test_a_toe_straight_below_the_ankle_does_not_swap_left_and_right(tmp_path):
    # A public Z-up file's "ForeFoot" hangs along the shin: its small sideways part pointed backwards
    # and the legs were taken for each other's; the knees' bend says forward instead.
    extra = [("LeftForeFoot", "LeftFoot", (0, -4, 0.3)), ("RightForeFoot", "RightFoot", (0, -4, 0.3))]
    report, _ = imported(tmp_path, "forefoot", extra=extra, omit=("LeftToeBase", "RightToeBase"),
                                world=rigs.Y_UP_TO_Z_UP)
    assert report["plausible"] and report["names"]["disagree"] == {}
    assert (report["joints"]["left_hip"], report["joints"]["left_foot"]) == ("LeftUpLeg", "LeftForeFoot")
    assert report["plausibility"]["left_right"] == {"hips": "ok", "shoulders": "ok"}


def test_old_makehuman_legs_off_a_hips_joint_beside_the_spine(tmp_path):
    # MakeHuman's older rig: Root > Spine1.. and Root > Hips > __UpLeg_L > UpLeg_L; __Clavicle_L on the
    # midline under the chest, Clavicle_L the collar; z-up, decimetres.
    extra = [("LegHub", "Hips", (0, -2, 0)), ("HelperL", "LegHub", (0, -3, -1)), ("HelperR", "LegHub", (0, -3, -1)),
             ("LeftUpLeg", "HelperL", (9, -2, 1)), ("RightUpLeg", "HelperR", (-9, -2, 1)),
             ("CollarHelperL", "Spine2", (0, 18, 0)), ("CollarHelperR", "Spine2", (0, 18, 0)),
             ("LeftShoulder", "CollarHelperL", (4, -8, 0)), ("RightShoulder", "CollarHelperR", (-4, -8, 0))]
    names = sides({"Hips": "Root", "Spine": "Spine1", "Spine1": "Spine2", "Spine2": "Spine3", "LegHub": "Hips",
                   "HelperLeft": "__UpLeg_{S}", "LeftUpLeg": "UpLeg_{S}", "LeftLeg": "LoLeg_{S}",
                   "LeftFoot": "Foot_{S}", "LeftToeBase": "Toe_{S}", "CollarHelperLeft": "__Clavicle_{S}",
                   "LeftShoulder": "Clavicle_{S}", "LeftArm": "UpArm_{S}", "LeftForeArm": "LoArm_{S}",
                   "LeftHand": "Hand_{S}", "Neck": "Neck", "Head": "Head"})
    names |= {"HelperL": "__UpLeg_L", "HelperR": "__UpLeg_R", "CollarHelperL": "__Clavicle_L",
              "CollarHelperR": "__Clavicle_R"}
    # the Hips joint turns the legs apart from the spine (a public one-frame pose holds it 24 degrees turned)
    local = LOCAL | {"LegHub": Rotation.from_euler("y", 25 + 10 * np.sin(np.linspace(0, 2 * np.pi, len(ROOT)))[:, None],
                                                   degrees=True).as_matrix()}
    path = tmp_path / "makehuman_old.bvh"
    world = rigs.Y_UP_TO_Z_UP
    path.write_text(rigs.rig_text(ROOT, local, names=names, extra=extra, world=world, scale=0.1))
    [seq] = load_bvh(path)
    report = seq.import_report
    assert report["plausible"] and report["names"]["disagree"] == {}
    joints = report["joints"]
    assert (joints["pelvis"], joints["spine1"], joints["left_hip"], joints["left_collar"]) == (
        "Hips", "Spine1", "UpLeg_L", "Clavicle_L")
    _, positions = rigs.world_pose(ROOT, local, extra)
    positions = {n: p @ world.T for n, p in positions.items() if n in rigs.NAMES}
    error = rigs.smpl_bone_error_deg(seq, positions, world, lines=True)
    straight = tmp_path / "tpose.bvh"
    straight.write_text(rigs.rig_text(ROOT, LOCAL))
    expected = rigs.smpl_bone_error_deg(load_bvh(straight)[0], rigs.source_positions(ROOT, LOCAL), lines=True)
    assert abs(error - expected) < 1.0, (error, expected)  # SMPL's pelvis follows the joint that turns the hips


def test_zeros_in_position_channels_below_the_root_add_to_the_offset(tmp_path):
    # MakeHuman's exporter writes 6 channels on most joints with zero positions (Blender reads them as
    # changes to the rest position); taken as positions they would fold every joint onto its parent.
    plain, zeros = tmp_path / "plain.bvh", tmp_path / "zeros.bvh"
    plain.write_text(rigs.rig_text(ROOT[:6], {k: v[:6] for k, v in LOCAL.items()}))
    zeros.write_text(rigs.rig_text(ROOT[:6], {k: v[:6] for k, v in LOCAL.items()}, six_channels="zeros"))
    a, b = (bvh_forward_kinematics(read_bvh(p)) for p in (plain, zeros))
    np.testing.assert_allclose(b.positions, a.positions, atol=1e-6)
    # a rig that writes its offsets there (the Bandai Namco rigs, LAFAN1) keeps them as positions
    offsets = tmp_path / "offsets.bvh"
    offsets.write_text(rigs.rig_text(ROOT[:6], {k: v[:6] for k, v in LOCAL.items()}, six_channels=True))
    np.testing.assert_allclose(bvh_forward_kinematics(read_bvh(offsets)).positions, a.positions, atol=1e-6)


def test_a_quadruped_named_as_a_person_is_refused_not_reared_up(tmp_path):
    # A public elephant rigged with Biped names: the spine runs forward across the legs at rest and in the motion;
    # standing its head over its feet would import it as a person rearing up on its hind legs.
    extra = [("Spine", "Hips", (0, 0, 10)), ("Spine1", "Spine", (0, 0, 12)), ("Spine2", "Spine1", (0, 0, 12)),
             ("Neck", "Spine2", (0, 3, 15)), ("Head", "Neck", (0, 0, 10)),
             ("LeftShoulder", "Spine2", (6, 0, 4)), ("RightShoulder", "Spine2", (-6, 0, 4)),
             ("LeftArm", "LeftShoulder", (2, -8, 0)), ("RightArm", "RightShoulder", (-2, -8, 0)),
             ("LeftForeArm", "LeftArm", (0, -36, 0)), ("RightForeArm", "RightArm", (0, -36, 0)),
             ("LeftHand", "LeftForeArm", (0, -34, 0)), ("RightHand", "RightForeArm", (0, -34, 0))]
    still = {k: v * 0 + np.eye(3) for k, v in LOCAL.items()} | {"Hips": LOCAL["Hips"], "LeftLeg": LOCAL["LeftLeg"]}
    path = tmp_path / "elephant.bvh"
    path.write_text(rigs.rig_text(ROOT, still, names={n: f"mixamorig:{n}" for n in rigs.NAMES}, extra=extra))
    with pytest.raises(PoseDataError, match="quadruped") as info:
        load_bvh(path)
    assert info.value.field == "up" and "options = { up" in info.value.expected
