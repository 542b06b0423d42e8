"""The AMASS loader on real-format .npz files written by the tests, good and bad."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pose2clip.sources.amass import load_amass, read_amass
from pose2clip.formats.errors import PoseDataError
from pose2clip.testing.generator import random_motion, write_amass_npz, write_amass_shape
from pose2clip.sources.registry import load


@pytest.fixture(scope="module")
def motion():
    return random_motion(40, seed=7, fps=120.0)


def _same_pose(a, b):
    root = (Rotation.from_rotvec(a.root_orient).inv() * Rotation.from_rotvec(b.root_orient)).magnitude()
    return root.max() < 1e-4 and np.allclose(a.body_pose, b.body_pose, atol=1e-5) and np.allclose(
        a.transl, b.transl, atol=1e-4
    )


@pytest.mark.parametrize("variant", ["smplh", "smplx"])
def test_loads_both_releases_back_to_the_canonical_motion(tmp_path, motion, variant):
    path = write_amass_npz(tmp_path / "01_01_poses.npz", motion, variant, seed=3)
    (seq,) = load("amass", path)
    assert _same_pose(seq, motion)
    assert seq.fps == 120.0 and seq.source == "amass" and seq.sequence == "01_01_poses"
    assert seq.file == str(path) and np.array_equal(seq.frame, np.arange(40))


def test_hands_are_read_from_their_columns(tmp_path, motion):
    hands = np.linspace(-0.3, 0.3, motion.hand_pose.size).reshape(motion.hand_pose.shape)  # every value distinct
    m = motion.take(np.arange(len(motion)))
    m.hand_pose = hands
    for variant in ("smplh", "smplx"):
        (seq,) = load_amass(write_amass_npz(tmp_path / f"{variant}.npz", m, variant))
        assert np.allclose(seq.hand_pose, hands, atol=1e-6)


def test_smplx_split_keys_without_poses(tmp_path, motion):
    path = write_amass_npz(tmp_path / "x.npz", motion, "smplx")
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files if k != "poses"}
    np.savez(tmp_path / "split.npz", **arrays)
    (seq,) = load_amass(tmp_path / "split.npz")
    assert _same_pose(seq, motion)


def test_shape_only_file_holds_no_sequence(tmp_path):
    assert load_amass(write_amass_shape(tmp_path / "shape.npz")) == []
    assert read_amass(tmp_path / "shape.npz") is None


def test_step_keeps_source_frame_indices(tmp_path, motion):
    (seq,) = load_amass(write_amass_npz(tmp_path / "a.npz", motion), step=5)
    assert np.array_equal(seq.frame, np.arange(0, 40, 5))
    assert np.allclose(seq.body_pose, motion.body_pose[::5], atol=1e-6)


def _rewrite(tmp_path, motion, variant="smplh", drop=(), **changes):
    path = write_amass_npz(tmp_path / "src.npz", motion, variant)
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files if k not in drop}
    arrays.update(changes)
    out = tmp_path / "bad.npz"
    np.savez(out, **arrays)
    return out


def _fails(path, field, expected_text, **options):
    with pytest.raises(PoseDataError) as info:
        load_amass(path, **options)
    err = info.value
    assert err.path == str(path) and err.field == field, str(err)
    assert expected_text in str(err)
    return err


def test_missing_frame_rate_is_an_error_unless_assumed(tmp_path, motion):
    path = _rewrite(tmp_path, motion, drop=("mocap_framerate",))
    _fails(path, "mocap_framerate", "frame rate")
    assert load_amass(path, fps=60.0)[0].fps == 60.0


@pytest.mark.parametrize("rate", [0.0, -30.0, np.nan, np.inf])
def test_bad_frame_rate_values(tmp_path, motion, rate):
    _fails(_rewrite(tmp_path, motion, mocap_framerate=np.array(rate)), "mocap_framerate", "positive")


def test_smplx_frame_rate_key_is_checked(tmp_path, motion):
    _fails(_rewrite(tmp_path, motion, "smplx", mocap_frame_rate=np.array(0.0)), "mocap_frame_rate", "positive")


def test_missing_trans(tmp_path, motion):
    _fails(_rewrite(tmp_path, motion, drop=("trans",)), "trans", "no such key")


def test_no_motion_and_no_shape(tmp_path, motion):
    _fails(_rewrite(tmp_path, motion, drop=("poses", "betas")), "poses", "a motion key")


@pytest.mark.parametrize(
    "key,value,field",
    [
        ("poses", np.zeros((40, 72)), "poses"),
        ("poses", np.zeros(156), "poses"),
        ("trans", np.zeros((39, 3)), "trans"),
        ("trans", np.zeros((40, 2)), "trans"),
        ("betas", np.zeros((3, 4, 5)), "betas"),
    ],
)
def test_wrong_shapes(tmp_path, motion, key, value, field):
    _fails(_rewrite(tmp_path, motion, **{key: value}), field, "shape")


def test_wrong_shape_of_split_smplx_key(tmp_path, motion):
    path = _rewrite(tmp_path, motion, "smplx", drop=("poses",), pose_body=np.zeros((40, 60)))
    _fails(path, "pose_body", "shape (40, 63)")


def test_empty_sequence(tmp_path, motion):
    _fails(_rewrite(tmp_path, motion, poses=np.zeros((0, 156)), trans=np.zeros((0, 3))), "poses", "at least one frame")


@pytest.mark.parametrize("column,field", [(10, "body_pose"), (1, "root_orient"), (100, "hand_pose")])
def test_nan_in_poses_names_field_and_frame(tmp_path, motion, column, field):
    with np.load(write_amass_npz(tmp_path / "src.npz", motion)) as f:
        poses = f["poses"].copy()
    poses[17, column] = np.nan
    err = _fails(_rewrite(tmp_path, motion, poses=poses), field, "finite")
    assert "frame 17" in err.found


def test_inf_in_trans(tmp_path, motion):
    with np.load(write_amass_npz(tmp_path / "src.npz", motion)) as f:
        trans = f["trans"].copy()
    trans[3, 2] = np.inf
    _fails(_rewrite(tmp_path, motion, trans=trans), "transl", "finite")


def test_truncated_file(tmp_path, motion):
    path = write_amass_npz(tmp_path / "a.npz", motion)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    _fails(path, "file", "AMASS .npz")


def test_corrupt_member_of_a_compressed_archive(tmp_path, motion):
    src = write_amass_npz(tmp_path / "a.npz", motion)
    with np.load(src) as f:
        arrays = {k: f[k] for k in f.files}
    path = tmp_path / "c.npz"
    np.savez_compressed(path, **arrays)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = bytes(64)
    path.write_bytes(bytes(data))
    with pytest.raises(PoseDataError) as info:
        load_amass(path)
    # the damaged member is named, and the damage is reported as such (not as, say, a bad shape)
    assert info.value.path == str(path) and info.value.field == "poses", str(info.value)
    assert "unreadable or truncated" in info.value.found


def test_not_an_archive_and_missing_file(tmp_path):
    garbage = tmp_path / "g.npz"
    garbage.write_bytes(b"this is not a zip archive")
    assert "not a zip archive" in _fails(garbage, "file", "AMASS").found
    empty = tmp_path / "e.npz"
    empty.write_bytes(b"")
    assert "empty" in _fails(empty, "file", "AMASS").found
    assert "no such file" in _fails(tmp_path / "absent.npz", "file", "AMASS").found


def test_pickled_object_array_is_not_loaded(tmp_path, motion):
    path = _rewrite(tmp_path, motion, poses=np.array([{"a": 1}], dtype=object))
    assert "pickled" in _fails(path, "poses", "numeric").found


def test_text_array_in_a_numeric_field(tmp_path, motion):
    _fails(_rewrite(tmp_path, motion, trans=np.array(["a", "b"])), "trans", "numeric")


class _CreatesAFile:
    """Pickles as a call to ``open(path, "w")``: unpickling it would create the file."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _stageii_release_file(path, motion, marker):
    """An SMPL-X ``*_stageii.npz`` laid out as the AMASS release is: every key it carries, object members too."""
    write_amass_npz(path, motion, "smplx", seed=5)
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    n = len(motion)
    arrays |= {
        "gender": np.array("neutral"), "surface_model_type": np.array("smplx"), "num_betas": np.array(16),
        "mocap_time_length": np.array(n / 120.0), "markers_latent": np.zeros((53, 3)),
        "latent_labels": np.array([f"M{i}" for i in range(53)]),
        "markers_latent_vids": np.array({"M0": 1234, "M1": 5678}, dtype=object),  # MoSh++ writes a dict
        "markers": np.zeros((n, 53, 3)), "labels": np.array([f"M{i}" for i in range(53)]),
        "markers_obs": np.zeros((n, 53, 3)), "labels_obs": np.array([f"M{i}" for i in range(53)]),
        "markers_sim": np.zeros((n, 53, 3)), "marker_meta": np.array({"marker_vids": {}}, dtype=object),
        "num_markers": np.array(53), "pose_jaw": np.zeros((n, 3)), "pose_eye": np.zeros((n, 6)),
        "hostile": np.array([_CreatesAFile(marker)], dtype=object),
    }
    np.savez(path, **arrays)
    assert not marker.exists()  # writing did not create it
    return path


def test_a_release_layout_smplx_file_loads_without_unpickling_any_member(tmp_path, motion):
    marker = tmp_path / "created_by_unpickling"
    path = _stageii_release_file(tmp_path / "01_01_stageii.npz", motion, marker)
    (seq,) = load_amass(path)
    assert _same_pose(seq, motion) and seq.fps == 120.0
    assert not marker.exists()
    from pose2clip.dataset.build import FRAME_COUNTERS

    assert FRAME_COUNTERS["amass"](path) is not None and not marker.exists()  # the scan reads it the same way


def test_a_motion_file_without_poses_is_an_error_not_shape_only(tmp_path, motion):
    path = _rewrite(tmp_path, motion, drop=("poses",))  # trans, betas and the frame rate stay
    with pytest.raises(PoseDataError) as err:
        read_amass(path)
    assert err.value.field == "poses" and "poses are missing" in err.value.found and "trans" in err.value.found


@pytest.mark.parametrize("shape", [(63,), (3, 63)])
def test_smplx_pose_only_files_stand_upright(tmp_path, shape):
    # MoSh++ support files: pose_body alone (one pose, or a few), no root_orient, no trans.
    body = np.random.default_rng(0).normal(0, 0.3, shape).astype(np.float32)
    path = tmp_path / "pose_only.npz"
    np.savez(path, pose_body=body, betas=np.zeros(16))
    [seq] = load_amass(path)
    n = 1 if len(shape) == 1 else shape[0]
    assert len(seq) == n and seq.fps == 30.0
    assert np.allclose(seq.body_pose.reshape(n, 63), body.reshape(n, 63), atol=1e-6)  # the body pose untouched
    from pose2clip.skeleton import forward_kinematics

    pos, _ = forward_kinematics(seq.root_orient, seq.body_pose, seq.transl)
    assert (pos[:, 15, 1] > pos[:, 0, 1] + 0.3).all()  # head over pelvis in the canonical y-up world
    assert load_amass(path, fps=60.0)[0].fps == 60.0
    np.savez(path, pose_body=np.zeros((2, 60)))
    with pytest.raises(PoseDataError, match="pose-only") as info:
        load_amass(path)
    assert info.value.field == "pose_body"
