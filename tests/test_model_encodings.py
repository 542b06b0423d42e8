"""Pose encodings: widths, conventions, the amp15 body map and bad input."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from pose2clip.data.canonical import root_height
from pose2clip.data.encodings import (
    AMP15_BODY_NAMES, AMP15_PARENT_BODIES, AMP15_SMPL_JOINTS, ENCODINGS, EncodingError, amp15_rotations,
    encode_poses, encode_rotations,
)
from pose2clip.data.generator import random_poses
from pose2clip.data.skeleton import SMPL_JOINT_NAMES, forward_kinematics, joint_index, local_rotations


@pytest.fixture(scope="module")
def poses():
    return random_poses(32, seed=3)


@pytest.mark.parametrize("name,dim", [("smpl24_euler_height", 73), ("amp15_euler", 45),
                                      ("smpl24_rot6d_height", 145), ("amp15_rot6d", 90)])
def test_widths(poses, name, dim):
    x = encode_poses(poses, name)
    assert x.shape == (32, dim) and x.dtype == np.float32 and ENCODINGS[name].dim == dim
    assert np.isfinite(x).all()


def test_smpl24_layout_is_euler_per_joint_then_height(poses):
    x = encode_poses(poses, "smpl24_euler_height")
    knee = joint_index("left_knee")
    expected = Rotation.from_rotvec(poses.body_pose[:, knee - 1]).as_euler("xyz")
    assert np.allclose(x[:, 3 * knee : 3 * knee + 3], expected, atol=1e-5)
    assert np.allclose(x[:, :3], Rotation.from_rotvec(poses.root_orient).as_euler("xyz"), atol=1e-5)
    assert np.allclose(x[:, 66:72], 0)  # SMPL hand joints 22, 23: identity in SMPL-X poses
    assert np.allclose(x[:, 72], root_height(poses.transl))


def test_amp15_bodies_compose_their_joints_consistently_with_forward_kinematics(poses):
    """The global rotation of each body's last joint = parent body's global @ body's local rotation."""
    _, glob = forward_kinematics(poses.root_orient, poses.body_pose)
    bodies = amp15_rotations(local_rotations(poses.root_orient.astype(np.float64), poses.body_pose.astype(np.float64)))
    covered = set()
    for b, body in enumerate(AMP15_BODY_NAMES):
        joints = AMP15_SMPL_JOINTS[body]
        covered.update(joints)
        parent = AMP15_PARENT_BODIES[body]
        parent_glob = np.eye(3) if parent is None else glob[:, joint_index(AMP15_SMPL_JOINTS[parent][-1])]
        assert np.allclose(parent_glob @ bodies[:, b], glob[:, joint_index(joints[-1])], atol=1e-9), body
    assert covered == set(SMPL_JOINT_NAMES)  # every SMPL joint belongs to exactly one body
    x = encode_poses(poses, "amp15_euler")
    elbow = Rotation.from_rotvec(poses.body_pose[:, joint_index("right_elbow") - 1]).as_euler("xyz")
    assert np.allclose(x[:, 12:15], elbow, atol=1e-5)  # body 4: right_lower_arm


def test_rot6d_is_continuous_where_euler_wraps():
    n = 41
    angle = np.linspace(np.pi - 0.2, np.pi + 0.2, n)  # a root turn through 180 degrees
    root = Rotation.from_euler("x", angle[:, None]).as_rotvec()
    poses = {"root_orient": root, "body_pose": np.zeros((n, 21, 3)), "root_height": np.ones(n)}
    euler = encode_poses(poses, "smpl24_euler_height")[:, :3]
    rot6d = encode_poses(poses, "smpl24_rot6d_height")[:, :6]
    assert np.abs(np.diff(euler, axis=0)).max() > 3.0  # a jump of about 2 pi
    assert np.abs(np.diff(rot6d, axis=0)).max() < 0.02


def test_single_pose_and_mapping_input(poses):
    one = {"root_orient": poses.root_orient[0], "body_pose": poses.body_pose[0], "transl": poses.transl[0]}
    assert np.allclose(encode_poses(one, "smpl24_euler_height"), encode_poses(poses, "smpl24_euler_height")[:1])


def test_bad_input_is_named():
    with pytest.raises(EncodingError, match="unknown pose encoding 'smpl_euler'.*amp15_euler"):
        encode_poses({"root_orient": np.zeros((2, 3)), "body_pose": np.zeros((2, 21, 3))}, "smpl_euler")
    with pytest.raises(EncodingError, match=r"'body_pose'.*\(2, 21, 3\).*\(2, 22, 3\)"):
        encode_poses({"root_orient": np.zeros((2, 3)), "body_pose": np.zeros((2, 22, 3))}, "amp15_euler")
    with pytest.raises(EncodingError, match="root_height"):
        encode_poses({"root_orient": np.zeros((2, 3)), "body_pose": np.zeros((2, 21, 3))}, "smpl24_euler_height")
    with pytest.raises(EncodingError, match="root_orient"):
        encode_poses({"body_pose": np.zeros((2, 21, 3))}, "amp15_euler")


@pytest.mark.parametrize("name", sorted(ENCODINGS))
def test_torch_encoding_from_rotations_matches(poses, name):
    local = local_rotations(poses.root_orient.astype(np.float64), poses.body_pose.astype(np.float64))
    rotations = amp15_rotations(local) if name.startswith("amp15") else local
    got = encode_rotations(torch.from_numpy(rotations), name, torch.from_numpy(root_height(poses.transl)))
    assert np.allclose(got.numpy(), encode_poses(poses, name), atol=1e-5)
    with pytest.raises(EncodingError, match=r"rotations: expected shape \(N, "):
        encode_rotations(torch.zeros(2, 5, 3, 3), name)
