"""pose2clip.rotations, the one module of rotation conversions: agreement with scipy, round trips,
batching, angles near 0 and pi, numpy and torch (CPU; CUDA when there is a device)."""

import itertools

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from pose2clip.rotations import (
    aim_angle,
    axis_angle_to_matrix,
    axis_rotation,
    euler_to_matrix,
    matrix_to_axis_angle,
    matrix_to_euler,
    matrix_to_quat,
    matrix_to_rot6d,
    quat_to_matrix,
    remove_heading,
    rotation_angle,
    rotation_between,
    twist_angle,
)

#: Rotation angles where conversion formulas break down: 0, tiny, near and at pi, past pi.
EDGE_ANGLES = np.array([0.0, 1e-12, 1e-9, 1e-7, 1e-5, 1e-3, np.pi - 1e-3, np.pi - 1e-7, np.pi, np.pi + 1e-7, 4.0])
TAIT_BRYAN = ["".join(p) for p in itertools.permutations("xyz")]
ORDERS = TAIT_BRYAN + [o.upper() for o in TAIT_BRYAN]


def random_axes(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) random unit vectors."""
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def edge_rotvecs(repeats: int = 50, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Axis-angle vectors with every angle of EDGE_ANGLES about random axes, and those angles."""
    angles = np.repeat(EDGE_ANGLES, repeats)
    return random_axes(len(angles), np.random.default_rng(seed)) * angles[:, None], angles


@pytest.fixture(scope="module")
def random_rotations() -> Rotation:
    return Rotation.random(500, random_state=1)


def test_axis_angle_to_matrix_is_exact_near_0_and_pi():
    rotvec, angles = edge_rotvecs()
    expected = Rotation.from_rotvec(rotvec).as_matrix()
    assert np.array_equal(axis_angle_to_matrix(rotvec), expected)  # numpy: scipy itself
    got = axis_angle_to_matrix(torch.from_numpy(rotvec)).numpy()
    assert np.isfinite(got).all()
    assert np.abs(got - expected).max() < 1e-14
    assert np.abs(got @ got.swapaxes(-1, -2) - np.eye(3)).max() < 1e-14
    assert np.array_equal(got[angles == 0], np.broadcast_to(np.eye(3), ((angles == 0).sum(), 3, 3)))
    # Tiny angles: R - R^T = 2 sin(t)/t [v]x must keep full relative precision (no 0/0, no cancellation).
    tiny = rotvec[np.isin(angles, (1e-12, 1e-9))]
    skew = axis_angle_to_matrix(torch.from_numpy(tiny)).numpy()
    assert np.allclose((skew[:, 2, 1] - skew[:, 1, 2]) / 2, tiny[:, 0], rtol=1e-12, atol=0)
    single = axis_angle_to_matrix(torch.tensor([0.0, 0.0, np.pi / 2], dtype=torch.float32))
    quarter_turn_about_z = torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    assert single.dtype == torch.float32 and torch.allclose(single, quarter_turn_about_z, atol=1e-6)


def test_axis_angle_round_trip_and_rotation_angle_near_0_and_pi():
    rotvec, angles = edge_rotvecs()
    matrices = axis_angle_to_matrix(rotvec)
    back = matrix_to_axis_angle(matrices)
    np.testing.assert_allclose(axis_angle_to_matrix(back), matrices, atol=1e-14)
    assert np.all(np.linalg.norm(back, axis=-1) <= np.pi + 1e-12)
    wrapped = np.where(angles > np.pi, 2 * np.pi - angles, angles)  # 4 rad about v = 2 pi - 4 about -v
    for m in (matrices, torch.from_numpy(matrices)):
        got = np.asarray(rotation_angle(m))
        np.testing.assert_allclose(got, wrapped, rtol=1e-6, atol=1e-15)  # relative precision down to 1e-12 rad


def test_torch_matrix_to_axis_angle_agrees_with_scipy_near_0_and_pi(random_rotations):
    rotvec, angles = edge_rotvecs()
    matrices = np.concatenate([axis_angle_to_matrix(rotvec), random_rotations.as_matrix()])
    got = matrix_to_axis_angle(torch.from_numpy(matrices))
    assert got.dtype == torch.float64 and got.shape == (len(matrices), 3)
    np.testing.assert_allclose(axis_angle_to_matrix(got).numpy(), matrices, atol=1e-12)  # the same rotations
    away = np.concatenate([np.abs(angles - np.pi) > 1e-3, np.ones(len(random_rotations), bool)])  # +-v at pi
    np.testing.assert_allclose(got.numpy()[away], matrix_to_axis_angle(matrices)[away], atol=1e-9)
    tiny = np.isin(angles, (1e-12, 1e-9))
    np.testing.assert_allclose(got.numpy()[: len(angles)][tiny], rotvec[tiny], rtol=1e-6)  # full relative precision


@pytest.mark.parametrize("order", ORDERS)
def test_euler_agrees_with_scipy_and_round_trips(random_rotations, order):
    matrices = random_rotations.as_matrix()
    expected = random_rotations.as_euler(order)
    for m in (matrices, torch.from_numpy(matrices)):
        angles = matrix_to_euler(m, order)
        assert type(angles) is type(m)
        np.testing.assert_allclose(np.asarray(angles), expected, atol=1e-12)
        np.testing.assert_allclose(np.asarray(euler_to_matrix(angles, order)), matrices, atol=1e-12)
    np.testing.assert_allclose(euler_to_matrix(expected, order), matrices, atol=1e-12)


@pytest.mark.parametrize("order", ["x", "Y", "xz", "ZY", "XY"])
def test_euler_with_fewer_axes_agrees_with_scipy(order):
    angles = np.random.default_rng(2).uniform(-np.pi, np.pi, (100, len(order)))
    expected = Rotation.from_euler(order, angles).as_matrix()
    np.testing.assert_allclose(euler_to_matrix(angles, order), expected, atol=1e-14)
    np.testing.assert_allclose(euler_to_matrix(torch.from_numpy(angles), order).numpy(), expected, atol=1e-14)


def test_euler_near_gimbal_lock_still_reconstructs():
    rng = np.random.default_rng(3)
    euler = rng.uniform(-np.pi, np.pi, (200, 3))
    euler[:, 1] = rng.choice([-1.0, 1.0], 200) * (np.pi / 2 - 1e-6)
    matrices = Rotation.from_euler("XYZ", euler).as_matrix()
    back = euler_to_matrix(matrix_to_euler(matrices, "XYZ"), "XYZ")
    assert np.abs(back - matrices).max() < 1e-8  # asin's conditioning: error ~ eps / margin


def test_quaternions_are_wxyz_and_agree_with_scipy(random_rotations):
    matrices = random_rotations.as_matrix()
    quat = matrix_to_quat(matrices)
    np.testing.assert_allclose(quat, random_rotations.as_quat(canonical=True, scalar_first=True), atol=1e-15)
    assert np.all(quat[:, 0] >= 0)
    np.testing.assert_allclose(quat_to_matrix(quat), matrices, atol=1e-14)
    np.testing.assert_allclose(quat_to_matrix(torch.from_numpy(-quat)).numpy(), matrices, atol=1e-14)  # q and -q
    assert np.array_equal(quat_to_matrix(np.array([1.0, 0, 0, 0])), np.eye(3))


def test_batching_keeps_leading_shapes_and_torch_dtypes():
    rotvec = np.random.default_rng(4).normal(size=(2, 3, 5, 3))
    matrices = axis_angle_to_matrix(rotvec)
    assert matrices.shape == (2, 3, 5, 3, 3)
    assert matrix_to_axis_angle(matrices).shape == (2, 3, 5, 3)
    assert matrix_to_quat(matrices).shape == (2, 3, 5, 4) and quat_to_matrix(matrix_to_quat(matrices)).shape == matrices.shape
    assert matrix_to_euler(matrices, "xyz").shape == (2, 3, 5, 3)
    assert matrix_to_rot6d(matrices).shape == (2, 3, 5, 6)
    np.testing.assert_array_equal(matrix_to_rot6d(matrices)[..., 3:], matrices[..., :, 1])
    assert rotation_angle(matrices).shape == twist_angle(matrices, "y").shape == (2, 3, 5)
    assert axis_rotation("z", 0.5).shape == (3, 3) and axis_rotation("z", np.zeros((4, 2))).shape == (4, 2, 3, 3)
    for dtype in (torch.float32, torch.float64):
        m = axis_angle_to_matrix(torch.from_numpy(rotvec).to(dtype))
        assert m.dtype == dtype and m.shape == (2, 3, 5, 3, 3)
        assert matrix_to_euler(m, "XYZ").dtype == dtype and remove_heading(m).dtype == dtype
        assert quat_to_matrix(torch.tensor([[1.0, 0, 0, 0]], dtype=dtype)).dtype == dtype


def test_axis_rotations_twist_and_aim():
    angles = np.linspace(-3.0, 3.0, 13)
    for axis in "xyz":
        matrices = axis_rotation(axis, angles)
        np.testing.assert_allclose(matrices, Rotation.from_euler(axis, angles[:, None]).as_matrix(), atol=1e-15)
        np.testing.assert_allclose(twist_angle(matrices, axis), angles, atol=1e-14)
        other = "xyz"[("xyz".index(axis) + 1) % 3]
        direction = np.eye(3)["xyz".index(other)]  # perpendicular to the axis
        np.testing.assert_allclose(aim_angle(matrices, axis, direction), angles, atol=1e-14)
    # A general rotation: the twist is the nearest rotation about the axis, the aim points the segment best.
    matrices = Rotation.random(50, random_state=6).as_matrix()
    grid = np.linspace(-np.pi, np.pi, 20001)
    candidates = axis_rotation("y", grid)
    segment = np.array([0.0, 0.0, -1.0])
    for m, twist, aim in zip(matrices, twist_angle(matrices, "y"), aim_angle(matrices, "y", segment)):
        distance = rotation_angle(np.swapaxes(candidates, -1, -2) @ m)
        assert rotation_angle(axis_rotation("y", twist).T @ m) <= distance.min() + 1e-9
        pointing = (candidates @ segment) @ (m @ segment)
        assert (axis_rotation("y", aim) @ segment) @ (m @ segment) >= pointing.max() - 1e-9
    torch_aim = aim_angle(torch.from_numpy(matrices), "y", segment)
    np.testing.assert_allclose(torch_aim.numpy(), aim_angle(matrices, "y", segment), atol=1e-14)


def test_remove_heading_is_the_canonical_convention():
    tilt = Rotation.from_euler("xz", np.random.default_rng(7).uniform(-0.5, 0.5, (100, 2)))
    yaw = np.random.default_rng(8).uniform(-np.pi, np.pi, 100)
    rot = Rotation.from_euler("y", yaw[:, None]) * tilt
    got = remove_heading(rot.as_matrix())
    forward = got[:, :, 2]
    np.testing.assert_allclose(forward[:, 0], 0.0, atol=1e-15)
    assert np.all(forward[:, 2] > 0)
    # What canonicalize does, written with scipy: turn about y by minus the heading of R e_z.
    f = rot.apply([0.0, 0.0, 1.0])
    expected = (Rotation.from_euler("y", -np.arctan2(f[:, 0], f[:, 2])[:, None]) * rot).as_matrix()
    np.testing.assert_allclose(got, expected, atol=1e-14)
    np.testing.assert_allclose(remove_heading(torch.from_numpy(rot.as_matrix())).numpy(), got, atol=1e-14)
    np.testing.assert_allclose(remove_heading(got), got, atol=1e-14)  # idempotent


def test_rotation_between_turns_a_onto_b_including_opposite_directions():
    rng = np.random.default_rng(9)
    a, b = random_axes(200, rng), random_axes(200, rng)
    b[:3] = -a[:3]  # opposite
    b[3:6] = a[3:6]  # equal
    m = rotation_between(2.0 * a, b)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", m, a), b, atol=1e-12)
    angle = rotation_angle(m)
    np.testing.assert_allclose(angle, np.arccos(np.clip((a * b).sum(1), -1, 1)), atol=1e-7)  # the least turn
    np.testing.assert_allclose(m[3:6], np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-15)


def test_bad_orders_and_axes_are_refused():
    m = np.eye(3)
    for order in ("xyx", "xYz", "xy", "abc"):
        with pytest.raises(ValueError, match="Euler order"):
            matrix_to_euler(m, order)
    with pytest.raises(ValueError, match="needs 2 angles"):
        euler_to_matrix(np.zeros(3), "XY")
    with pytest.raises(ValueError, match="axis must be one of"):
        axis_rotation("w", 0.0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_torch_conversions_on_cuda_match_cpu(random_rotations):
    matrices = torch.from_numpy(random_rotations.as_matrix())
    rotvec = torch.from_numpy(random_rotations.as_rotvec())
    quat = torch.from_numpy(matrix_to_quat(random_rotations.as_matrix()))
    for fn, x in ((axis_angle_to_matrix, rotvec), (quat_to_matrix, quat), (remove_heading, matrices),
                  (matrix_to_rot6d, matrices), (rotation_angle, matrices), (lambda m: matrix_to_euler(m, "xyz"), matrices),
                  (lambda m: twist_angle(m, "z"), matrices), (lambda m: aim_angle(m, "y", [0.0, 0.0, -1.0]), matrices),
                  (lambda a: euler_to_matrix(a, "XYZ"), rotvec), (lambda a: axis_rotation("x", a), rotvec[:, 0])):
        on_gpu = fn(x.cuda())
        assert on_gpu.device.type == "cuda"
        torch.testing.assert_close(on_gpu.cpu(), fn(x), atol=1e-12, rtol=0)
