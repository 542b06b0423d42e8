"""The evaluation set: key poses (angles, canonical form, geometry by SMPL FK, contact sheet), the
POSES and TEXTS files (round trips, one clear error per bad file) and the shipped set's build."""

from __future__ import annotations

import io
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from pose2clip.eval import evalset
from pose2clip.eval.evalset import (
    EVAL_TEXTS,
    build_eval_set,
    load_eval_poses,
    load_texts,
    shipped_eval_set,
    spread_frames,
    write_eval_poses,
    write_texts,
)
from pose2clip.formats.canonical import root_height, surface_min_height
from pose2clip.formats.errors import PoseDataError
from pose2clip.formats.posefile import load_pose_file, save_pose_file
from pose2clip.render import key_pose_sheet
from pose2clip.rotations import axis_angle_to_matrix, euler_to_matrix
from pose2clip.skeleton import SMPL_JOINT_NAMES, forward_kinematics, joint_index
from pose2clip.sources import key_poses
from pose2clip.sources.key_poses import KEY_POSE_NAMES, KEY_POSES, KeyPose, key_pose, key_pose_angles
from pose2clip.testing.generator import JOINT_LIMITS_DEG, random_poses

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "datasets" / "eval"


# ---------------------------------------------------------------- key poses


@pytest.fixture(scope="module")
def joints() -> dict[str, dict[str, np.ndarray]]:
    """SMPL joint positions (metres, y up, facing +z) of every key pose, by pose and joint name."""
    out = {}
    for name in KEY_POSE_NAMES:
        seq = key_pose(name)
        pos, _ = forward_kinematics(seq.root_orient, seq.body_pose, seq.transl)
        out[name] = {j: pos[0, i] for i, j in enumerate(SMPL_JOINT_NAMES)}
    return out


def test_key_poses_are_one_canonical_frame_each():
    assert len(KEY_POSE_NAMES) >= 13 and len(set(KEY_POSE_NAMES)) == len(KEY_POSE_NAMES)
    for name in KEY_POSE_NAMES:
        seq = key_pose(name)
        seq.validate()
        assert len(seq) == 1 and seq.sequence == f"key/{name}" and seq.source == "key"
        assert seq.transl[0, 0] == 0 and seq.transl[0, 2] == 0
        ground = surface_min_height(seq.root_orient, seq.body_pose)[0] + seq.transl[0, 1]
        assert abs(ground) < 1e-4, (name, ground)  # the lowest body point on the ground
        forward = axis_angle_to_matrix(seq.root_orient[0].astype(np.float64))[:, 2]
        assert abs(forward[0]) < 1e-5 and forward[2] > 0, name  # heading removed: faces +z
        assert KEY_POSES[name].meaning and not KEY_POSES[name].meaning.endswith(".")


def test_key_pose_angles_lie_within_the_joint_limits_and_are_what_the_pose_says():
    for name, pose in KEY_POSES.items():
        root, body = key_pose_angles(pose)
        matrices = axis_angle_to_matrix(body[0])
        assert np.allclose(axis_angle_to_matrix(root[0]), euler_to_matrix(np.radians(pose.pelvis), "xyz"))
        for joint, angles in pose.joints.items():
            assert np.allclose(matrices[joint_index(joint) - 1], euler_to_matrix(np.radians(angles), "xyz")), joint
            for value, (low, high) in zip(angles, JOINT_LIMITS_DEG[joint]):
                assert low <= value <= high, (name, joint, angles)
        untouched = [j - 1 for j in range(1, 22) if SMPL_JOINT_NAMES[j] not in pose.joints]
        assert np.allclose(body[0, untouched], 0)


def test_unknown_key_pose_names_the_choices_and_a_non_body_joint_is_refused():
    with pytest.raises(KeyError, match="unknown key pose 'salute'; expected one of t_pose, a_pose"):
        key_pose("salute")
    with pytest.raises(ValueError, match="'left_hand' is not an SMPL body joint"):
        key_pose_angles(KeyPose("bad", "a hand joint", {"left_hand": (0.0, 0.0, 10.0)}))
    with pytest.raises(ValueError, match="side must be 'left' or 'right'"):
        key_poses.side("middle", {})


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """Degrees between two vectors."""
    return float(np.degrees(np.arccos(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b))))


def _knee_bend(j: dict[str, np.ndarray], s: str) -> float:
    """Knee flexion in degrees: 0 with the leg straight, 90 with the shin square to the thigh."""
    return _angle(j[f"{s}_knee"] - j[f"{s}_hip"], j[f"{s}_ankle"] - j[f"{s}_knee"])


STANDING_PELVIS = 0.95  # m: the pelvis height of the T-pose (neutral body, feet on the ground)
ON_GROUND = 0.06  # m: a foot joint at most this high stands on the ground (its rest height is 0.02)

# Each check is a sentence of the pose's meaning in joint positions; the test below runs every
# check on every key pose and asserts which poses pass, so each check is seen to fail as well.
CHECKS = {
    # both wrists at least 20 cm above the head joint
    "wrists above the head": lambda j: min(j["left_wrist"][1], j["right_wrist"][1]) > j["head"][1] + 0.2,
    "one wrist above the head, the other below the shoulders": lambda j: (
        max(j["left_wrist"][1], j["right_wrist"][1]) > j["head"][1] + 0.2
        and min(j["left_wrist"][1], j["right_wrist"][1]) < j["left_shoulder"][1] - 0.3),
    # hurrah: above the head and at least 70 cm apart (arms_raised: 32 cm)
    "wrists high and wide (a V)": lambda j: (
        min(j["left_wrist"][1], j["right_wrist"][1]) > j["head"][1] + 0.2
        and j["left_wrist"][0] - j["right_wrist"][0] > 0.7),
    # T-pose: within 10 cm of shoulder height, more than 1.2 m apart
    "wrists at shoulder height, far apart": lambda j: (
        max(abs(j["left_wrist"][1] - j["left_shoulder"][1]), abs(j["right_wrist"][1] - j["right_shoulder"][1])) < 0.1
        and j["left_wrist"][0] - j["right_wrist"][0] > 1.2),
    # A-pose: shoulder to wrist 45 +- 10 degrees below horizontal, in the body's plane
    "arms 45 degrees down, sideways": lambda j: all(
        35 < _angle(j[f"{s}_wrist"] - j[f"{s}_shoulder"], [sx, 0, 0]) < 55
        and abs(j[f"{s}_wrist"][2] - j[f"{s}_shoulder"][2]) < 0.1 and j[f"{s}_wrist"][1] < j[f"{s}_shoulder"][1]
        for s, sx in (("left", 1), ("right", -1))),
    # arms by the sides: wrists below the pelvis, within 25 cm of the body's axis
    "wrists hanging by the sides": lambda j: all(
        j[f"{s}_wrist"][1] < j["pelvis"][1] and abs(j[f"{s}_wrist"][0]) < 0.25 for s in ("left", "right")),
    # wave: right wrist 15 cm above its elbow and within 15 cm of head height; elbow out to the side
    "right hand up by the head, elbow out": lambda j: (
        j["right_wrist"][1] > j["right_elbow"][1] + 0.15 and abs(j["right_wrist"][1] - j["head"][1]) < 0.15
        and j["right_elbow"][0] < -0.3),
    # reach forward: both wrists 40 cm in front of their shoulders, within 12 cm of their height
    "wrists forward at shoulder height": lambda j: all(
        j[f"{s}_wrist"][2] > j[f"{s}_shoulder"][2] + 0.4 and abs(j[f"{s}_wrist"][1] - j[f"{s}_shoulder"][1]) < 0.12
        for s in ("left", "right")),
    # arms crossed: each wrist past the mid-plane (x = 0) on the other side, in front of the
    # chest (10 cm in front of the pelvis), between the pelvis and the neck
    "wrists crossed in front of the chest": lambda j: (
        j["left_wrist"][0] < 0 < j["right_wrist"][0]
        and all(j[f"{s}_wrist"][2] > j["pelvis"][2] + 0.1 and j["pelvis"][1] < j[f"{s}_wrist"][1] < j["neck"][1]
                for s in ("left", "right"))),
    # hands on hips: wrists within 12 cm of pelvis height, 10 to 25 cm out from the axis on their
    # own side, elbows at least 8 cm further out
    "hands on the hips, elbows out": lambda j: all(
        abs(j[f"{s}_wrist"][1] - j["pelvis"][1]) < 0.12 and 0.1 < sx * j[f"{s}_wrist"][0] < 0.25
        and sx * j[f"{s}_elbow"][0] > sx * j[f"{s}_wrist"][0] + 0.08 for s, sx in (("left", 1), ("right", -1))),
    # bow at a right angle: the neck as far in front of the pelvis as the torso is long (+-10%)
    # and within 10 cm of pelvis height (the torso within about 12 degrees of horizontal), legs
    # upright (ankles within 15 cm of under the hips), both feet on the ground
    "torso horizontal on upright legs": lambda j: (
        abs(np.hypot(*(j["neck"] - j["pelvis"])[[0, 2]]) / TORSO - 1) < 0.1
        and abs(j["neck"][1] - j["pelvis"][1]) < 0.1
        and all(abs(j[f"{s}_ankle"][2] - j[f"{s}_hip"][2]) < 0.15 and j[f"{s}_foot"][1] < ON_GROUND
                for s in ("left", "right"))),
    # squat: the pelvis below 75% of its standing height, both knees bent 90 +- 15 degrees, feet down
    "squatting": lambda j: (
        j["pelvis"][1] < 0.75 * STANDING_PELVIS
        and all(75 < _knee_bend(j, s) < 105 and j[f"{s}_foot"][1] < ON_GROUND for s in ("left", "right"))),
    # one leg raised: the right foot 30 cm above the ground, the left on it, the right knee within
    # 10 cm of its hip's height
    "right knee up, standing on the left leg": lambda j: (
        j["right_foot"][1] > 0.3 and j["left_foot"][1] < ON_GROUND
        and abs(j["right_knee"][1] - j["right_hip"][1]) < 0.1),
    # kick: the right ankle 50 cm in front of the pelvis and 40 cm up, its knee straight (< 15
    # degrees), the left foot on the ground
    "right leg kicked forward": lambda j: (
        j["right_ankle"][2] > j["pelvis"][2] + 0.5 and j["right_ankle"][1] > 0.4 and _knee_bend(j, "right") < 15
        and j["left_foot"][1] < ON_GROUND),
    # lunge: pelvis below 75% of standing; the right foot 30 cm ahead of the pelvis, on the ground,
    # its knee at 90 +- 15; the left knee below 25 cm and its foot 40 cm behind the pelvis
    "lunging on the right leg": lambda j: (
        j["pelvis"][1] < 0.75 * STANDING_PELVIS and j["right_ankle"][2] > j["pelvis"][2] + 0.3
        and j["right_foot"][1] < ON_GROUND and 75 < _knee_bend(j, "right") < 105
        and j["left_knee"][1] < 0.25 and j["left_ankle"][2] < j["pelvis"][2] - 0.4),
    # sitting on the ground: the pelvis below 35 cm, both ankles 60 cm in front of it and below
    # 25 cm, the head above 80 cm
    "sitting, legs out in front": lambda j: (
        j["pelvis"][1] < 0.35 and j["head"][1] > 0.8
        and all(j[f"{s}_ankle"][2] > j["pelvis"][2] + 0.6 and j[f"{s}_ankle"][1] < 0.25 for s in ("left", "right"))),
    # every pose with both feet on the ground and the pelvis at standing height (+-5 cm)
    "standing on both feet": lambda j: (
        abs(j["pelvis"][1] - STANDING_PELVIS) < 0.05
        and all(j[f"{s}_foot"][1] < ON_GROUND for s in ("left", "right"))),
}
TORSO = float(np.linalg.norm(forward_kinematics(np.zeros((1, 3)), np.zeros((1, 21, 3)))[0][0, 12]
                             - forward_kinematics(np.zeros((1, 3)), np.zeros((1, 21, 3)))[0][0, 0]))
"""Pelvis to neck in the rest pose, m."""

ARM_POSES = {"t_pose", "a_pose", "stand", "arms_raised", "right_arm_raised", "hurrah", "wave", "reach_forward",
             "arms_crossed", "hands_on_hips"}
EXPECTED = {
    "wrists above the head": {"arms_raised", "hurrah"},
    "one wrist above the head, the other below the shoulders": {"right_arm_raised"},
    "wrists high and wide (a V)": {"hurrah"},
    "wrists at shoulder height, far apart": {"t_pose"},
    "arms 45 degrees down, sideways": {"a_pose", "knee_up", "kick"},
    "wrists hanging by the sides": {"stand", "sit_on_ground"},
    "right hand up by the head, elbow out": {"wave"},
    "wrists forward at shoulder height": {"reach_forward"},
    "wrists crossed in front of the chest": {"arms_crossed"},
    "hands on the hips, elbows out": {"hands_on_hips", "lunge"},
    "torso horizontal on upright legs": {"bow"},
    "squatting": {"squat"},
    "right knee up, standing on the left leg": {"knee_up"},
    "right leg kicked forward": {"kick"},
    "lunging on the right leg": {"lunge"},
    "sitting, legs out in front": {"sit_on_ground"},
    "standing on both feet": ARM_POSES,
}


def test_each_key_pose_has_the_geometry_its_name_says_and_no_other_pose_has_it(joints):
    assert set(CHECKS) == set(EXPECTED)
    for check, holds in CHECKS.items():
        passing = {name for name in KEY_POSE_NAMES if holds(joints[name])}
        assert passing == EXPECTED[check], check
    assert set().union(*EXPECTED.values()) == set(KEY_POSE_NAMES)  # every pose has a check of its own


def test_the_bow_is_a_right_angle_within_the_stated_tolerance(joints):
    j = joints["bow"]
    torso = j["neck"] - j["pelvis"]
    pitch = _angle(torso, [0, 1, 0])
    assert 85 < pitch < 95, pitch  # the torso's angle from vertical
    assert np.hypot(torso[0], torso[2]) == pytest.approx(TORSO, rel=0.1)
    assert abs(torso[1]) < 0.05
    assert j["neck"][2] > j["pelvis"][2]  # forward, not backward


def test_the_contact_sheet_shows_each_pose_in_its_cell():
    sheet = key_pose_sheet.key_pose_sheet(("t_pose", "bow", "squat"), columns=2, view_size=64)
    tile_w = round(64 * 0.8)
    assert sheet.size == (2 * 2 * tile_w, 2 * (64 + 14))
    pixels = np.asarray(sheet)
    cells = [pixels[14:78, :2 * tile_w], pixels[14:78, 2 * tile_w:], pixels[92:156, :2 * tile_w]]
    background = pixels[20, 2]
    for cell in cells:
        assert (np.abs(cell.astype(int) - background).sum(-1) > 40).mean() > 0.02  # a body is drawn
    assert (pixels[92:156, 2 * tile_w:] == 255).all()  # the fourth cell stays empty
    assert not np.array_equal(cells[0], cells[1])


@pytest.mark.heavy
def test_the_docs_contact_sheet_is_small_and_what_the_command_makes_now(tmp_path):
    from PIL import Image

    shipped = ROOT / "docs" / "img" / "key_poses.png"
    assert shipped.stat().st_size < 150 * 1024
    out = io.StringIO()
    with redirect_stdout(out):
        key_pose_sheet.main([str(tmp_path / "sheet.png")])
    assert out.getvalue().startswith(f"wrote {tmp_path / 'sheet.png'}")
    with Image.open(shipped) as a, Image.open(tmp_path / "sheet.png") as b:
        old, new = np.asarray(a.convert("RGB"), np.int16), np.asarray(b.convert("RGB"), np.int16)
    assert old.shape == new.shape
    assert (np.abs(old - new).max(-1) > 8).mean() < 1e-3  # the picture shows the key poses as they are


# ---------------------------------------------------------------- POSES files


def _one_frame_sequences(n: int):
    motion = random_poses(n, seed=3)
    return [motion.take(np.array([i])) for i in range(n)]


def test_eval_poses_round_trip_with_their_ids(tmp_path):
    seqs = _one_frame_sequences(3)
    ids = ["key/a", "cmu/test@0007", "other:pose+1"]
    path = write_eval_poses(tmp_path / "p.npz", ids, seqs)
    poses = load_eval_poses(path)
    assert poses.ids == ids and len(poses) == 3 and poses.path == path
    for name in ("root_orient", "body_pose", "hand_pose", "transl", "betas"):
        assert np.array_equal(poses.poses[name], np.concatenate([getattr(s, name) for s in seqs])), name
    assert poses.poses["body_pose"].shape == (3, 21, 3) and poses.poses["betas"].shape == (3, 10)
    assert np.allclose(poses.poses["root_height"], root_height(poses.poses["transl"]))


def test_a_pose_file_with_a_longer_sequence_or_a_repeated_id_is_refused(tmp_path):
    seqs = _one_frame_sequences(2)
    long = save_pose_file(tmp_path / "long.npz", [seqs[0], random_poses(2, seed=1, name="walk")])
    with pytest.raises(PoseDataError, match=r"long.npz: field 'sequence_index': expected one frame per pose "
                                            r"\(sequence\), found 2 frames in sequence 1 \('walk'\)"):
        load_eval_poses(long)
    twice = save_pose_file(tmp_path / "twice.npz", [seqs[0], seqs[1]])  # both named random_poses
    with pytest.raises(PoseDataError, match=r"twice.npz: field 'sequence_names': expected unique ids, found "
                                            r"'random_poses' in sequence 1, already in sequence 0"):
        load_eval_poses(twice)
    with pytest.raises(PoseDataError, match=r"field 'sequence_names': expected an id of at most 64 .* found "
                                            r"'a pose' in sequence 1"):
        write_eval_poses(tmp_path / "p.npz", ["ok", "a pose"], seqs)
    with pytest.raises(PoseDataError, match="found 2 frames in sequence 0"):
        write_eval_poses(tmp_path / "p.npz", ["walk"], [random_poses(2, seed=1)])
    with pytest.raises(ValueError, match="1 ids for 2 sequences"):
        write_eval_poses(tmp_path / "p.npz", ["a"], seqs)
    with pytest.raises(PoseDataError, match="nope.npz"):
        load_eval_poses(tmp_path / "nope.npz")
    assert not (tmp_path / "p.npz").exists()


# ---------------------------------------------------------------- TEXTS files


def test_texts_round_trip_with_commas_and_quotes(tmp_path):
    ids, texts, groups = ["a", "b.2"], ['a person saying "hi", loudly', "a person sitting"], ["paper", "mine"]
    path = write_texts(tmp_path / "t.csv", ids, texts, groups)
    assert path.read_text().splitlines()[0] == "text_id,text,group"
    loaded = load_texts(path)
    assert (loaded.ids, loaded.texts, loaded.groups, len(loaded)) == (ids, texts, groups, 2)


def _texts_file(tmp_path: Path, content: str | bytes) -> Path:
    path = tmp_path / "texts.csv"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


def test_texts_files_tolerate_a_bom_blank_lines_and_spaces_around_cells(tmp_path):
    path = _texts_file(tmp_path, "\ufefftext_id, text, group\n\nsit , a person sitting ,challenge\n\n")
    loaded = load_texts(path)
    assert (loaded.ids, loaded.texts, loaded.groups) == (["sit"], ["a person sitting"], ["challenge"])


@pytest.mark.parametrize(("content", "message"), [
    ("", "field 'header': expected text_id,text,group, found an empty file"),
    ("sit,a person sitting,challenge\n", "field 'header': expected text_id,text,group, found "
                                         "'sit,a person sitting,challenge' on line 1"),
    ("text_id,text,group\n", "field 'rows': expected at least one text, found none"),
    ("text_id,text,group\nsit,a person sitting,challenge\nsit,a person sitting down,challenge\n",
     "field 'text_id': expected unique ids, found 'sit' on line 3, already on line 2"),
    ("text_id,text,group\nsit,a person sitting,challenge\nbow, ,paper\n",
     "field 'text': expected a non-empty text, found '' on line 3"),
    ("text_id,text,group\nsit,a person sitting\n", "field 'row': expected 3 fields .*, found 2 on line 2"),
    ("text_id,text,group\nsit down,a person sitting,challenge\n",
     "field 'text_id': expected an id of .*, found 'sit down' on line 2"),
    ("text_id,text,group\nsit,a person sitting,\n", "field 'group': expected an id of .*, found '' on line 2"),
    ('text_id,text,group\nsit,"a person\nsitting",challenge\n',
     "field 'text': expected one line, no spaces around it, found 'a person\\\\nsitting' on line 3"),
    ('text_id,text,group\nsit,"a person sitting,challenge\n', "field 'row': expected well-formed CSV"),
    (b"text_id,text,group\nsit,a person \xff,challenge\n", r"row 2: field 'text': expected UTF-8 text"),
    ("text_id,text,group\nsit,\u200b,challenge\n", "field 'text': expected a text with a visible character"),
    ("text_id,text,group\nsit,a person\tsitting,challenge\n", "field 'text': expected a text without control"),
])
def test_a_bad_texts_file_is_refused_naming_the_field_and_the_line(tmp_path, content, message):
    path = _texts_file(tmp_path, content)
    with pytest.raises(PoseDataError, match=message) as error:
        load_texts(path)
    assert str(error.value).startswith(str(path))


def test_writing_bad_texts_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(PoseDataError, match="found 'a' on line 3, already on line 2"):
        write_texts(tmp_path / "t.csv", ["a", "a"], ["one", "two"], ["g", "g"])
    with pytest.raises(PoseDataError, match="expected one line, no spaces around it, found ' one' on line 2"):
        write_texts(tmp_path / "t.csv", ["a"], [" one"], ["g"])
    with pytest.raises(ValueError, match="2 ids, 1 texts and 2 groups"):
        write_texts(tmp_path / "t.csv", ["a", "b"], ["one"], ["g", "g"])
    with pytest.raises(PoseDataError, match="field 'file': expected a texts CSV file, found no such file"):
        load_texts(tmp_path / "t.csv")


# ---------------------------------------------------------------- the shipped set


def test_spread_frames_takes_the_middle_frame_of_equal_parts():
    assert spread_frames(10, 2).tolist() == [2, 7]
    assert spread_frames(2751, 24)[:3].tolist() == [57, 171, 286] and spread_frames(2751, 24)[-1] == 2693
    assert spread_frames(3, 5).tolist() == [0, 1, 2]
    with pytest.raises(ValueError):
        spread_frames(0, 3)


def test_the_shipped_set_holds_the_key_poses_cmu_frames_and_texts():
    poses_path, texts_path = shipped_eval_set(ROOT)
    assert poses_path == SHIPPED / "poses.npz" and texts_path == SHIPPED / "texts.csv"
    poses, texts = load_eval_poses(poses_path), load_texts(texts_path)
    keys = [f"key/{name}" for name in KEY_POSE_NAMES]
    assert poses.ids[: len(keys)] == keys
    cmu = poses.ids[len(keys):]
    assert cmu == [f"cmu/test@{f:04d}" for f in spread_frames(2751, 24)]
    [take] = load_pose_file(ROOT / "datasets" / "sample" / "cmu_test.npz")
    rows = spread_frames(len(take), 24)
    assert np.array_equal(poses.poses["body_pose"][len(keys):], take.body_pose[rows])
    assert np.array_equal(poses.poses["body_pose"][0], key_pose(KEY_POSE_NAMES[0]).body_pose[0])
    assert len(texts) == len(EVAL_TEXTS) and texts.groups.count("paper") >= 5
    assert {"raise_both_arms", "bow", "jump_rope", "walk_sipping_water", "swim", "throw_ball", "hurrah",
            "jump_in_place"} <= set(texts.ids)
    for text in texts.texts:  # the phrasing convention: "a person" + an -ing phrase, no full stop
        assert text.startswith("a person ") and text.split()[2].endswith("ing") and not text.endswith("."), text
    assert sum(p.stat().st_size for p in SHIPPED.iterdir()) < 200 * 1024


def test_the_build_reproduces_the_shipped_files_byte_for_byte(tmp_path):
    out = io.StringIO()
    with redirect_stdout(out):
        evalset.main(["-o", str(tmp_path / "a")])
    assert "(40 poses" in out.getvalue() and "23 texts: 6 paper, 17 challenge" in out.getvalue()
    again = build_eval_set(tmp_path / "b", ROOT / "datasets" / "sample" / "cmu_test.npz")
    for name in ("poses.npz", "texts.csv"):
        shipped = (SHIPPED / name).read_bytes()
        assert (tmp_path / "a" / name).read_bytes() == shipped == again[name.split(".")[0]].read_bytes(), name


def test_the_shipped_set_is_found_from_outside_the_checkout(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert shipped_eval_set()[0] == SHIPPED / "poses.npz"  # through the package's own checkout
    monkeypatch.setattr(evalset, "__file__", str(tmp_path / "site-packages" / "pose2clip" / "eval" / "evalset.py"))
    with pytest.raises(FileNotFoundError, match="evaluation set datasets/eval/poses.npz was not found .* "
                                                "not the wheel: run from the checkout or pass POSES and TEXTS"):
        shipped_eval_set()
