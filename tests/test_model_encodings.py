"""Pose encodings: widths, conventions, the amp15 body map, bad input, and the torch path
against an independent scipy reference (including rotations near 0 and pi; the rotation
conversions themselves are tested in test_rotations.py)."""

from dataclasses import replace
from functools import reduce

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

import pose2clip.rotations
from pose2clip.formats.canonical import root_height
from pose2clip.humanoid.body import AMP15_PARENT_BODIES
from pose2clip.model import encodings
from pose2clip.model.encodings import (
    AMP15_BODY_NAMES,
    AMP15_SMPL_JOINTS,
    ENCODINGS,
    EncodingError,
    amp15_rotations,
    encode_poses,
    encode_poses_torch,
    encode_rotations,
    pose_rotations,
)
from pose2clip.rotations import axis_angle_to_matrix
from pose2clip.skeleton import SMPL_JOINT_NAMES, forward_kinematics, joint_index, local_rotations
from pose2clip.testing.generator import random_poses


@pytest.fixture(scope="module")
def poses():
    return random_poses(32, seed=3)


@pytest.mark.parametrize("name,dim", [("smpl24_euler_height", 73), ("amp15_euler", 45),
                                      ("smpl24_rot6d_height", 145), ("amp15_rot6d", 90),
                                      ("grove_calm15_euler", 45), ("grove_smpl24_euler_height", 73)])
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
    local = local_rotations(poses.root_orient.astype(np.float64), poses.body_pose.astype(np.float64))
    bodies = amp15_rotations(torch.from_numpy(local)).numpy()
    covered = []
    for b, body in enumerate(AMP15_BODY_NAMES):
        joints = AMP15_SMPL_JOINTS[body]
        covered += joints
        parent = AMP15_PARENT_BODIES[body]
        parent_glob = np.eye(3) if parent is None else glob[:, joint_index(AMP15_SMPL_JOINTS[parent][-1])]
        assert np.allclose(parent_glob @ bodies[:, b], glob[:, joint_index(joints[-1])], atol=1e-9), body
    assert sorted(covered) == sorted(SMPL_JOINT_NAMES)  # every SMPL joint belongs to exactly one body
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


def test_amp15_euler_writes_an_elbow_bent_past_90_degrees_one_way_whatever_the_rounding():
    """A bend about y past 90 degrees has Euler x = z = +-pi, the sign set by rounding; amp15_euler writes +pi."""
    bend = torch.as_tensor(Rotation.from_euler("y", 2.0).as_matrix())
    wobble = [torch.as_tensor(Rotation.from_euler("xz", [sx * 1e-7, sz * 1e-7]).as_matrix()) for sx in (-1, 1)
              for sz in (-1, 1)]
    rotations = torch.eye(3, dtype=torch.float64).repeat(len(wobble), 15, 1, 1)
    elbow = AMP15_BODY_NAMES.index("right_lower_arm")
    rotations[:, elbow] = torch.stack([bend @ w for w in wobble])
    raw = pose2clip.rotations.matrix_to_euler(rotations[:, elbow], "xyz")
    assert (raw[:, 0] < 0).any() and (raw[:, 0] > 0).any()  # scipy's convention splits them 2 pi apart
    euler = encode_rotations(rotations, "amp15_euler").reshape(-1, 15, 3)[:, elbow]
    assert torch.allclose(euler, torch.tensor([np.pi, np.pi - 2.0, np.pi], dtype=euler.dtype), atol=1e-6)
    assert encodings.EULER_WRAP_TOL == 1e-3
    near = torch.tensor([-np.pi + 0.5e-3, -np.pi + 2e-3, np.pi])
    assert torch.allclose(encodings.unwrap_near_minus_pi(near), torch.tensor([np.pi + 0.5e-3, -np.pi + 2e-3, np.pi]))
    rot6d = encode_rotations(rotations, "amp15_rot6d").reshape(-1, 15, 6)[:, elbow]
    assert torch.allclose(rot6d, rot6d[:1].expand_as(rot6d), atol=1e-6)  # no jump to remove there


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
    with pytest.raises(EncodingError, match=r"'transl': expected 2 values \(one per pose\), found 3"):
        encode_poses({"root_orient": np.zeros((2, 3)), "body_pose": np.zeros((2, 21, 3)), "transl": np.zeros((3, 3))},
                     "smpl24_euler_height")


@pytest.mark.parametrize("name", sorted(ENCODINGS))
def test_torch_encoding_from_rotations_matches(poses, name):
    local = local_rotations(poses.root_orient.astype(np.float64), poses.body_pose.astype(np.float64))
    rotations = amp15_rotations(torch.from_numpy(local)) if name.startswith("amp15") else torch.from_numpy(local)
    got = encode_rotations(rotations, name, torch.from_numpy(root_height(poses.transl)))
    assert np.allclose(got.numpy(), encode_poses(poses, name), atol=1e-5)
    with pytest.raises(EncodingError, match=r"rotations: expected shape \(N, "):
        encode_rotations(torch.zeros(2, 5, 3, 3), name)


def test_pose_rotations_are_what_the_encodings_write(poses):
    local = local_rotations(poses.root_orient.astype(np.float64), poses.body_pose.astype(np.float64))
    smpl = pose_rotations(poses, "smpl24")
    assert smpl.dtype == torch.float64 and smpl.shape == (32, 24, 3, 3)
    np.testing.assert_allclose(smpl.numpy(), local, atol=1e-12)
    np.testing.assert_allclose(pose_rotations(poses).numpy(), amp15_rotations(torch.from_numpy(local)).numpy(), atol=1e-12)
    assert np.allclose(encode_rotations(pose_rotations(poses), "amp15_euler").float().numpy(), encode_poses(poses, "amp15_euler"))
    with pytest.raises(EncodingError, match="bodies: expected 'smpl24' or 'amp15'"):
        pose_rotations(poses, "smpl22")


def scipy_reference(poses: dict, name: str) -> np.ndarray:
    """The encoding computed independently with scipy (axis-angle -> matrices -> amp15 products ->
    ``as_euler("xyz")`` or the first two columns), float64."""
    spec = ENCODINGS[name]
    root = np.asarray(poses["root_orient"], np.float64)
    if name.startswith("grove_"):  # the GROVE authors' data: the root as AMASS stores it, in a Z-up world
        root = (Rotation.from_euler("x", 90, degrees=True) * Rotation.from_rotvec(root.reshape(-1, 3))).as_rotvec()
    local = local_rotations(root, np.asarray(poses["body_pose"], np.float64))
    if name == "grove_calm15_euler":  # their train_calm.py's calm_joints_order, by SMPL name
        names = ("pelvis", "left_hip", "left_knee", "left_foot", "right_hip", "right_knee", "right_foot", "spine1",
                 "head", "left_shoulder", "left_elbow", "left_hand", "right_shoulder", "right_elbow", "right_hand")
        local = local[:, [SMPL_JOINT_NAMES.index(j) for j in names]]
    if spec.bodies == "amp15":
        local = np.stack([reduce(np.matmul, [local[:, joint_index(j)] for j in AMP15_SMPL_JOINTS[body]])
                          for body in AMP15_BODY_NAMES], axis=1)
    if spec.rotation == "euler":
        values = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_euler("xyz").reshape(len(local), -1)
    else:
        values = np.concatenate([local[..., :, 0], local[..., :, 1]], axis=-1).reshape(len(local), -1)
    if spec.uses_height:
        height = poses["root_height"] if "root_height" in poses else root_height(np.asarray(poses["transl"]))
        values = np.concatenate([values, np.reshape(height, (-1, 1))], axis=1)
    return values


def assert_encoding_close(got: np.ndarray, expected: np.ndarray, name: str, atol: float = 1e-5) -> None:
    """Equal to ``atol``; Euler angles compared modulo 2 pi (at +-pi both ends name the same rotation)."""
    diff = np.abs(got - expected)
    if ENCODINGS[name].rotation == "euler":
        angles = slice(0, 3 * ENCODINGS[name].num_rotations)
        diff[:, angles] = np.minimum(diff[:, angles], 2 * np.pi - diff[:, angles])
    assert diff.max() <= atol, (name, float(diff.max()), np.unravel_index(diff.argmax(), diff.shape))


def random_axes(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) random unit vectors."""
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


#: Rotation angles where axis-angle -> matrix formulas break down: 0, tiny, near and at pi, past pi.
EDGE_ANGLES = np.array([0.0, 1e-12, 1e-9, 1e-7, 1e-5, 1e-3, np.pi - 1e-3, np.pi - 1e-7, np.pi, np.pi + 1e-7, 4.0])


def edge_poses(rng: np.random.Generator, repeats: int = 4) -> dict:
    """Poses whose 22 joint rotations all have angles from EDGE_ANGLES, about random axes."""
    n = len(EDGE_ANGLES) * repeats
    angle = np.repeat(EDGE_ANGLES, repeats)[:, None, None]
    rotvec = random_axes(n * 22, rng).reshape(n, 22, 3) * angle
    return {"root_orient": rotvec[:, 0], "body_pose": rotvec[:, 1:], "transl": rng.normal(0, 0.3, (n, 3))}


def near_gimbal_lock_poses(rng: np.random.Generator, n: int = 16, margin: float = 1e-3) -> dict:
    """Poses whose joints have a middle Euler angle within ``margin`` of +-90 degrees (where the
    first and last angle amplify rounding by 1 / margin: float32 math would miss 1e-5 there)."""
    euler = rng.uniform(-np.pi, np.pi, (n * 22, 3))
    euler[:, 1] = rng.choice([-1.0, 1.0], n * 22) * (np.pi / 2 - margin)
    rotvec = Rotation.from_euler("xyz", euler).as_rotvec().reshape(n, 22, 3)
    return {"root_orient": rotvec[:, 0], "body_pose": rotvec[:, 1:], "root_height": rng.uniform(0, 1, n)}


@pytest.mark.parametrize("name", sorted(ENCODINGS))
def test_torch_path_matches_scipy_reference_including_angles_near_0_and_pi(poses, name):
    rng = np.random.default_rng(11)
    for batch in (poses.arrays(), edge_poses(rng), near_gimbal_lock_poses(rng)):
        expected = scipy_reference(batch, name)
        from_numpy = encode_poses_torch(batch, name)
        assert from_numpy.dtype == torch.float32 and from_numpy.shape == expected.shape
        assert_encoding_close(from_numpy.numpy(), expected, name)
        as_tensors = {k: torch.as_tensor(np.asarray(v, np.float32)) for k, v in batch.items()}
        assert_encoding_close(encode_poses_torch(as_tensors, name).numpy(), scipy_reference(
            {k: v.numpy() for k, v in as_tensors.items()}, name), name)
        assert np.array_equal(encode_poses(batch, name), from_numpy.numpy())


def test_torch_path_is_differentiable_after_an_inference_mode_call(poses):
    pose2clip.rotations._skew_basis.cache_clear()
    encodings._amp15_joint_table.cache_clear()
    with torch.inference_mode():  # fills the cached constants; they must still work with autograd
        encode_poses_torch(poses, "amp15_rot6d")
    root = torch.tensor(poses.root_orient[:4], dtype=torch.float64, requires_grad=True)
    body = torch.zeros(4, 21, 3, dtype=torch.float64, requires_grad=True)  # angle 0: gradient still finite
    out = encode_poses_torch({"root_orient": root, "body_pose": body}, "amp15_rot6d")
    out.sum().backward()
    assert torch.isfinite(root.grad).all() and torch.isfinite(body.grad).all() and root.grad.abs().sum() > 0
    assert torch.autograd.gradcheck(axis_angle_to_matrix, (root.detach().clone().requires_grad_(),))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_torch_path_on_cuda_matches_cpu(poses):
    on_gpu = {k: torch.as_tensor(v).cuda() for k, v in poses.arrays().items()}
    for name in ENCODINGS:
        got = encode_poses_torch(on_gpu, name)
        assert got.device.type == "cuda"
        assert_encoding_close(got.cpu().numpy(), encode_poses(poses, name), name)
        assert encode_poses_torch(poses, name, "cuda").device.type == "cuda"


def test_grove_encodings_are_the_authors_scipy_computation_written_out(poses):
    """Their adjust_height.py: ``from_rotvec(pose_aa).as_euler('xyz')`` of 24 joints + the height; the root
    in AMASS's Z-up world (the canonical body then faces -y); train_calm.py's CALM joints for 45 inputs."""
    n = len(poses)
    hands = np.random.default_rng(4).normal(0, 0.4, (n, 30, 3))  # SMPL-X hand pose: left hand's 15 joints first
    poses = replace(poses, hand_pose=hands.astype(np.float32))
    to_zup = Rotation.from_matrix([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    assert np.allclose(to_zup.apply([[0, 1, 0], [0, 0, 1]]), [[0, 0, 1], [0, -1, 0]])  # up -> +z, forward -> -y
    zup = to_zup * Rotation.from_rotvec(poses.root_orient)
    pose_aa = np.concatenate([zup.as_rotvec()[:, None], poses.body_pose, poses.hand_pose[:, :2]], axis=1)  # [:, 0:72]
    euler = Rotation.from_rotvec(pose_aa.reshape(-1, 3)).as_euler("xyz").reshape(n, 72)
    full = np.concatenate([euler, root_height(poses.transl)[:, None]], axis=1)
    assert_encoding_close(encode_poses(poses, "grove_smpl24_euler_height"), full, "grove_smpl24_euler_height")
    calm_joints = (0, 1, 4, 10, 2, 5, 11, 3, 15, 16, 18, 22, 17, 19, 23)
    calm = np.concatenate([euler[:, 3 * j:3 * j + 3] for j in calm_joints], 1)
    assert_encoding_close(encode_poses(poses, "grove_calm15_euler"), calm, "grove_calm15_euler")
    # the root and the hand slots differ from the y-up encoding's, the other joints do not
    y_up = encode_poses(poses, "smpl24_euler_height")
    assert np.abs(y_up[:, :3] - full[:, :3]).max() > 0.5 and np.allclose(y_up[:, 3:66], full[:, 3:66], atol=1e-5)
    assert np.allclose(y_up[:, 66:72], 0) and np.abs(full[:, 66:72]).max() > 0.5
    no_hands = {"root_orient": poses.root_orient, "body_pose": poses.body_pose, "transl": poses.transl}
    assert np.allclose(encode_poses(no_hands, "grove_smpl24_euler_height")[:, 66:72], 0)  # none given: identity
    with pytest.raises(EncodingError, match="field 'hand_pose': expected shape"):
        encode_poses({**no_hands, "hand_pose": hands[:3]}, "grove_calm15_euler")


def test_grove_encodings_write_gimbal_lock_as_scipy_does():
    """An elbow bent exactly 90 degrees about y is at Euler 'xyz''s gimbal lock: scipy writes (turn, 90, 0);
    the released models saw that (the other split, (pi, 90, pi), moved pose2clip.pth's output by 0.1)."""
    rng = np.random.default_rng(5)
    n = 8
    euler = rng.uniform(-np.pi, np.pi, (n, 21, 3))
    euler[:, :, 1] = rng.choice([-1.0, 1.0], (n, 21)) * np.pi / 2
    body = Rotation.from_euler("xyz", euler.reshape(-1, 3)).as_rotvec().reshape(n, 21, 3)
    body[0, 18] = [0.0, np.pi / 2, 0.0]  # the eval set's exactly bent elbow
    poses = {"root_orient": rng.normal(0, 1, (n, 3)), "body_pose": body, "root_height": np.ones(n)}
    with pytest.warns(UserWarning, match="Gimbal lock"):
        expected = Rotation.from_rotvec(body.reshape(-1, 3)).as_euler("xyz").reshape(n, 63)
    got = encode_poses(poses, "grove_smpl24_euler_height")[:, 3:66]
    assert np.abs(got - expected).max() < 1e-5 and np.allclose(got[0, 54:57], [0, np.pi / 2, 0], atol=1e-6)
    assert np.allclose(expected[:, 2::3], 0)  # scipy's last angle at the lock
