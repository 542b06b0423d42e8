"""poselib SkeletonMotion files (AMP / ASE / CALM motion libraries): read without unpickling code, onto SMPL."""

from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pose2clip.formats.errors import PoseDataError
from pose2clip.skeleton import SMPL_JOINT_NAMES, forward_kinematics
from pose2clip.sources.poselib import load_poselib, poselib_forward_kinematics
from pose2clip.sources.registry import get_loader

# The AMP humanoid's bodies, parents and local translations (metres, z-up, facing +x, left at +y).
BODIES = [
    ("pelvis", -1, (0, 0, 0)), ("torso", 0, (0, 0, 0.236)), ("head", 1, (0, 0, 0.224)),
    ("right_upper_arm", 1, (-0.024, -0.183, 0.194)), ("right_lower_arm", 3, (0, 0, -0.274)),
    ("right_hand", 4, (0, 0, -0.258)),
    ("left_upper_arm", 1, (-0.024, 0.183, 0.194)), ("left_lower_arm", 6, (0, 0, -0.274)),
    ("left_hand", 7, (0, 0, -0.258)),
    ("right_thigh", 0, (0, -0.085, 0)), ("right_shin", 9, (0, 0, -0.422)), ("right_foot", 10, (0, 0, -0.409)),
    ("left_thigh", 0, (0, 0.085, 0)), ("left_shin", 12, (0, 0, -0.422)), ("left_foot", 13, (0, 0, -0.409)),
]
NAMES = [b[0] for b in BODIES]
SMPL_OF = {"left_hip": "left_thigh", "right_hip": "right_thigh", "left_knee": "left_shin",
           "right_knee": "right_shin", "left_ankle": "left_foot", "right_ankle": "right_foot",
           "left_shoulder": "left_upper_arm", "right_shoulder": "right_upper_arm", "left_elbow": "left_lower_arm",
           "right_elbow": "right_lower_arm", "left_wrist": "left_hand", "right_wrist": "right_hand"}


def tensor(x: np.ndarray) -> dict:
    x = np.asarray(x, np.float32)
    return {"arr": x, "context": {"dtype": x.dtype.name}}


def walk(frames: int = 20) -> np.ndarray:
    """Local rotations (T, 15, 3, 3): knees bend backward, elbows forward, hips swing, the pelvis turns."""
    s = np.sin(np.linspace(0, 2 * np.pi, frames, endpoint=False))
    local = np.tile(np.eye(3), (frames, len(BODIES), 1, 1))

    def about(axis: str, degrees: np.ndarray) -> np.ndarray:
        return Rotation.from_euler(axis, degrees[:, None], degrees=True).as_matrix()

    local[:, 0] = about("z", 30 * s)  # heading about the vertical
    local[:, NAMES.index("left_thigh")] = about("y", -25 * s)  # +y is the body's left: -y pitch swings forward
    local[:, NAMES.index("right_thigh")] = about("y", 25 * s)
    local[:, NAMES.index("left_shin")] = about("y", 35 + 25 * s)  # the shin goes back
    local[:, NAMES.index("right_shin")] = about("y", 35 - 25 * s)
    local[:, NAMES.index("left_upper_arm")] = about("x", -20 + 5 * s)
    local[:, NAMES.index("right_upper_arm")] = about("x", 20 - 5 * s)
    local[:, NAMES.index("left_lower_arm")] = about("y", -(40 + 20 * s))  # the forearm comes forward
    local[:, NAMES.index("right_lower_arm")] = about("y", -(40 - 20 * s))
    return local


def skeleton_motion(local: np.ndarray, root: np.ndarray, fps: int = 30) -> OrderedDict:
    """The OrderedDict poselib's SkeletonMotion.to_file saves (tensor_to_dict entries)."""
    quat = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_quat().reshape(len(local), len(BODIES), 4)  # x y z w
    t = len(local)
    tree = OrderedDict([("node_names", NAMES), ("parent_indices", tensor(np.array([b[1] for b in BODIES]))),
                        ("local_translation", tensor(np.array([b[2] for b in BODIES])))])
    return OrderedDict([
        ("rotation", tensor(quat)), ("root_translation", tensor(root)),
        ("global_velocity", tensor(np.zeros((t, len(BODIES), 3)))),
        ("global_angular_velocity", tensor(np.zeros((t, len(BODIES), 3)))),
        ("skeleton_tree", tree), ("is_local", True), ("fps", fps), ("__name__", "SkeletonMotion"),
    ])


def own_fk(local: np.ndarray, root: np.ndarray) -> dict[str, np.ndarray]:
    """Each body's world position (T, 3), computed here."""
    world, pos = {}, {}
    for name, parent, offset in BODIES:
        if parent < 0:
            world[name], pos[name] = local[:, 0], root
        else:
            p = NAMES[parent]
            world[name] = world[p] @ local[:, NAMES.index(name)]
            pos[name] = pos[p] + world[p] @ np.array(offset)
    return pos


@pytest.fixture
def motion_file(tmp_path) -> tuple[Path, np.ndarray, np.ndarray]:
    local = walk()
    root = np.stack([np.linspace(0, 1, len(local)), np.zeros(len(local)), np.full(len(local), 0.9)], 1)
    path = tmp_path / "walk.npy"
    np.save(path, skeleton_motion(local, root))
    return path, local, root


def test_an_amp_humanoid_motion_imports_onto_smpl(motion_file):
    path, local, root = motion_file
    [seq] = get_loader("poselib")(path)
    assert (seq.source, seq.sequence, seq.fps, len(seq)) == ("poselib", "walk", 30.0, 20)
    report = seq.import_report
    assert report["joint_map"] == "amp_humanoid" and report["plausible"]
    assert (report["up"], report["up_from"], report["unit"]) == ("z", "detected", "m")
    # The limb bones lie along the file's own, computed here (heading removed by canonicalisation).
    pos = own_fk(local, root)
    smpl, _ = forward_kinematics(seq.root_orient, seq.body_pose, seq.transl)
    z_to_y = Rotation.from_euler("x", -90, degrees=True).as_matrix()
    for (a, b) in (("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("right_shoulder", "right_elbow"),
                   ("right_elbow", "right_wrist")):
        mine = smpl[:, SMPL_JOINT_NAMES.index(b)] - smpl[:, SMPL_JOINT_NAMES.index(a)]
        theirs = (pos[SMPL_OF[b]] - pos[SMPL_OF[a]]) @ z_to_y.T
        # compare the vertical component and the length-free angle to the vertical (heading-free)
        cos_mine = mine[:, 1] / np.linalg.norm(mine, axis=-1)
        cos_theirs = theirs[:, 1] / np.linalg.norm(theirs, axis=-1)
        assert np.degrees(np.abs(np.arccos(cos_mine) - np.arccos(cos_theirs))).max() < 1.0, (a, b)


def test_forward_kinematics_follows_the_file(motion_file):
    path, local, root = motion_file
    motion = poselib_forward_kinematics(path)
    pos = own_fk(local, root)
    for name in NAMES:
        assert np.allclose(motion.positions[:, NAMES.index(name)], pos[name], atol=1e-5)


class Evil:
    """An object whose unpickling would run a command."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        import os

        return os.system, (f"touch {self.marker}",)


def test_a_pickle_that_names_code_is_refused_and_nothing_runs(tmp_path, motion_file):
    path, local, root = motion_file
    data = skeleton_motion(local, root)
    marker = tmp_path / "ran"
    data["fps"] = Evil(marker)
    bad = tmp_path / "evil.npy"
    np.save(bad, data, allow_pickle=True)
    with pytest.raises(PoseDataError, match="system") as info:
        load_poselib(bad)
    assert info.value.field == "file" and "nothing of it was run" in info.value.found
    assert not marker.exists()


def test_bad_files_name_the_field(tmp_path, motion_file):
    path, local, root = motion_file
    data = skeleton_motion(local, root)
    data["__name__"] = "SkeletonState"
    np.save(tmp_path / "state.npy", data)
    with pytest.raises(PoseDataError) as info:
        load_poselib(tmp_path / "state.npy")
    assert info.value.field == "__name__"
    data = skeleton_motion(local, root)
    data["rotation"]["arr"] = data["rotation"]["arr"][:, :14]
    np.save(tmp_path / "short.npy", data)
    with pytest.raises(PoseDataError) as info:
        load_poselib(tmp_path / "short.npy")
    assert info.value.field == "rotation"
    np.save(tmp_path / "plain.npy", np.zeros((3, 4)))
    with pytest.raises(PoseDataError) as info:
        load_poselib(tmp_path / "plain.npy")
    assert info.value.field == "file"
