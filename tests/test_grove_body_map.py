"""pose2clip.humanoid.body_map (through grove_rl's BodyState adapters): humanoid15 <-> canonical SMPL poses, both
directions, through MuJoCo.

Round trips: canonical pose -> qpos -> MuJoCo (the environment's own body-state sensors) ->
BodyState -> amp15 encoding against the encoding of the canonical pose itself, on the shipped
CMU take and on random poses within the generator's joint limits; and humanoid joint angles
-> BodyState -> canonical pose -> joint angles. Tolerances: 1e-5 rad on rotations, 1e-4 rad
on Euler angles (the BodyState is float32), wherever the humanoid's joints can show the body's
rotation (no clipping, a joint for each degree of freedom); elsewhere the difference must be
what the map reports (``residual``).
"""

from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch

from grove_rl.envs.humanoid15 import (
    body_state_rotations,
    body_state_to_poses,
    canonical_to_qpos,
    encode_body_state,
    shown_goal_state,
)
from grove_rl.factory import make_vector_env
from pose2clip.formats.canonical import surface_min_height
from pose2clip.formats.posefile import load_pose_file
from pose2clip.humanoid.body import (
    AMP15_PARENT_BODIES,
    HEAD_SPHERE_CENTRE,
    HEAD_SPHERE_RADIUS,
    HUMANOID15_BODIES,
    HUMANOID15_PARENTS,
    JOINT_BODIES,
    SMPL_TO_MUJOCO,
)
from pose2clip.humanoid.body_map import (
    hinge_angles_to_poses,
    hinges,
    humanoid15_model,
    qpos_to_world,
    rotations_to_qpos,
)
from pose2clip.model.encodings import AMP15_BODY_NAMES, EncodingError, encode_poses, pose_rotations
from pose2clip.rotations import axis_angle_to_matrix, quat_to_matrix, remove_heading, rotation_angle
from pose2clip.skeleton import NUM_BODY_JOINTS, SMPL_JOINT_NAMES, forward_kinematics, joint_index
from pose2clip.sources.key_poses import key_pose
from pose2clip.testing.generator import random_poses

torch.set_num_threads(1)
SAMPLE = Path(__file__).resolve().parents[1] / "datasets" / "sample"
ROTATION_TOL = 1e-5  # rad: float32 quaternions of the BodyState
EULER_TOL = 1e-4  # rad
#: Bodies whose joints give all three degrees of freedom (the pelvis: the free joint).
FULL_BODIES = [HUMANOID15_BODIES.index(b) for b in (
    "pelvis", "torso", "head", "right_upper_arm", "left_upper_arm", "right_thigh", "left_thigh")]
#: (SMPL joint, SMPL joint, humanoid body, humanoid body): the same bone on both skeletons.
BONES = [
    ("left_shoulder", "left_elbow", "left_upper_arm", "left_lower_arm"),
    ("left_elbow", "left_wrist", "left_lower_arm", "left_hand"),
    ("right_shoulder", "right_elbow", "right_upper_arm", "right_lower_arm"),
    ("right_elbow", "right_wrist", "right_lower_arm", "right_hand"),
    ("left_hip", "left_knee", "left_thigh", "left_shin"),
    ("left_knee", "left_ankle", "left_shin", "left_foot"),
    ("right_hip", "right_knee", "right_thigh", "right_shin"),
    ("right_knee", "right_ankle", "right_shin", "right_foot"),
    ("spine1", "neck", "torso", "head"),
]


def simulate(qpos: np.ndarray):
    """The BodyState that grove_rl's batched environment reports for these joint positions."""
    env = make_vector_env("humanoid15", len(qpos))
    for row, q in enumerate(qpos):
        env.set_state(row, q)
    return env.body_state()


def euler_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a - b| per angle, modulo 2 pi."""
    return np.abs(np.angle(np.exp(1j * (a.astype(np.float64) - b))))


def away_from_lock(euler: np.ndarray) -> np.ndarray:
    """(N, 15) bool: the middle Euler angle is more than 1 degree from +-90 degrees, where the
    outer two amplify the float32 rounding of the state (rotations are compared there instead)."""
    return np.abs(euler.reshape(len(euler), 15, 3)[..., 1]) < np.radians(89)


def check_round_trip(poses) -> dict:
    """canonical -> qpos -> MuJoCo -> BodyState -> rotations and encodings, against the canonical pose."""
    fit = canonical_to_qpos(poses)
    state = simulate(fit.qpos)
    simulated = body_state_rotations(state).numpy()
    direct = pose_rotations(poses, "amp15", "cpu").numpy()
    error = rotation_angle(np.swapaxes(simulated, -1, -2) @ direct)  # (N, 15) rad
    # The difference is exactly what the map says it could not show.
    np.testing.assert_allclose(error, fit.residual, atol=ROTATION_TOL)
    exact = np.zeros(error.shape, bool)
    exact[:, FULL_BODIES] = ~fit.was_clipped[:, FULL_BODIES]
    assert error[exact].max() < ROTATION_TOL
    assert np.all(fit.residual[:, 0] == 0)  # the free root follows the pelvis exactly
    for name in ("amp15_euler", "amp15_rot6d"):
        from_sim = encode_body_state(state, name).numpy().reshape(len(error), 15, -1)
        from_pose = encode_poses(poses, name).reshape(len(error), 15, -1)
        if name == "amp15_euler":
            diff, compared = euler_difference(from_sim, from_pose), exact & away_from_lock(from_pose)
        else:
            diff, compared = np.abs(from_sim - from_pose), exact
        assert diff[compared].max() < EULER_TOL, name
    return {"fit": fit, "state": state, "error": error}


@pytest.fixture(scope="module")
def cmu():
    [seq] = load_pose_file(SAMPLE / "cmu_test.npz")
    return seq


@pytest.fixture(scope="module")
def cmu_round_trip(cmu):
    return check_round_trip(cmu)


def test_one_definition_of_the_bodies_and_the_mjcf_agrees():
    assert HUMANOID15_BODIES is AMP15_BODY_NAMES
    for body, parent in zip(HUMANOID15_BODIES, HUMANOID15_PARENTS):
        assert AMP15_PARENT_BODIES[body] == (None if parent < 0 else HUMANOID15_BODIES[parent])
    model = humanoid15_model()
    assert tuple(model.body(i).name for i in range(1, model.nbody)) == HUMANOID15_BODIES
    for i, parent in enumerate(HUMANOID15_PARENTS):
        assert model.body_parentid[i + 1] == parent + 1
    assert len(hinges()) == model.njnt - 1 == model.nq - 7  # one free root, every other joint a hinge
    assert np.allclose(model.body_quat[1:], [1, 0, 0, 0])  # body frames = world frame at rest
    head = model.geom("head")
    assert head.bodyid[0] == model.body("head").id and head.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE
    assert tuple(head.pos) == HEAD_SPHERE_CENTRE and head.size[0] == HEAD_SPHERE_RADIUS
    assert set(JOINT_BODIES.values()) <= set(HUMANOID15_BODIES)


def test_the_goal_state_is_what_the_environment_reports_without_building_one():
    """qpos -> the bodies' world frames by kinematics alone equals the batched env's body sensors, bit for bit."""
    pose = key_pose("arms_raised")
    qpos = canonical_to_qpos(pose).qpos[:1]
    env = make_vector_env("humanoid15", 1)
    env.set_state(0, qpos[0])
    reported = env.body_state()
    goal = shown_goal_state(pose)
    assert torch.equal(goal.quat, reported.quat) and torch.equal(goal.pos, reported.pos)
    assert torch.equal(goal.qpos, reported.qpos)
    assert torch.equal(encode_body_state(goal), encode_body_state(reported))
    pos, quat = qpos_to_world(qpos)
    assert pos.shape == (1, 15, 3) and quat.shape == (1, 15, 4) and pos.dtype == np.float64
    with pytest.raises(ValueError, match=r"qpos: expected shape \(N, 33\)"):
        qpos_to_world(qpos[:, :30])
    with pytest.raises(ValueError, match=r"rotations: expected shape \(N, 15, 3, 3\)"):
        rotations_to_qpos(np.zeros((1, 24, 3, 3)))


def test_rest_postures_match():
    """SMPL with the arms hanging is humanoid15's qpos0; humanoid15 at rest is that SMPL pose."""
    body_pose = np.zeros((1, NUM_BODY_JOINTS, 3))
    body_pose[0, joint_index("left_shoulder") - 1] = [0, 0, -np.pi / 2]
    body_pose[0, joint_index("right_shoulder") - 1] = [0, 0, np.pi / 2]
    fit = canonical_to_qpos({"root_orient": np.zeros((1, 3)), "body_pose": body_pose})
    model = humanoid15_model()
    np.testing.assert_allclose(fit.qpos[0, 3:], model.qpos0[3:], atol=1e-12)
    assert fit.residual.max() < 1e-12 and fit.clipped.max() == 0
    data = mujoco.MjData(model)
    data.qpos[:] = fit.qpos[0]
    mujoco.mj_forward(model, data)
    foot = model.geom("left_foot").id
    assert abs(data.geom_xpos[foot, 2] - model.geom_size[foot, 2]) < 1e-9  # standing on the floor
    back = body_state_to_poses(simulate(model.qpos0[None]))
    np.testing.assert_allclose(back.body_pose, body_pose, atol=1e-6)
    np.testing.assert_allclose(back.root_orient, 0.0, atol=1e-6)
    # The T-pose: both arms abducted a quarter turn.
    tpose = canonical_to_qpos({"root_orient": np.zeros((1, 3)), "body_pose": np.zeros((1, 21, 3))}).qpos[0]
    for side in ("left", "right"):
        assert np.isclose(tpose[model.joint(f"{side}_shoulder_x").qposadr[0]], np.pi / 2)


def test_cmu_take_round_trip(cmu_round_trip):
    fit, error = cmu_round_trip["fit"], cmu_round_trip["error"]
    assert fit.qpos.shape == (2751, humanoid15_model().nq)
    # Measured (docs/grove_rl.md): what the humanoid cannot show of the CMU take, per body.
    mean = dict(zip(HUMANOID15_BODIES, np.degrees(error.mean(0))))
    assert max(mean[b] for b in ("torso", "head", "right_upper_arm", "left_upper_arm", "right_thigh", "left_thigh")) < 0.5
    assert max(mean["right_lower_arm"], mean["left_lower_arm"]) < 25  # elbows bend only
    assert max(mean["right_shin"], mean["left_shin"]) < 15  # knees bend only
    assert max(mean["right_hand"], mean["left_hand"]) < 20  # no wrists
    assert fit.clipped.max() < np.radians(60)


def test_random_poses_within_joint_limits_round_trip():
    result = check_round_trip(random_poses(300, seed=21))
    full = result["error"][:, FULL_BODIES]
    assert np.median(full) < ROTATION_TOL  # most full-freedom bodies need no clipping


def test_joint_angles_round_trip_through_smpl():
    """humanoid15 joint angles within their ranges -> BodyState -> canonical pose -> the same angles."""
    rng = np.random.default_rng(4)
    model = humanoid15_model()
    n = 500
    qpos = np.tile(model.qpos0, (n, 1))
    for h in hinges():
        qpos[:, h.qpos] = rng.uniform(h.low + 1e-3, h.high - 1e-3, n)
    tilt = axis_angle_to_matrix(np.concatenate([rng.uniform(-0.4, 0.4, (n, 2)), rng.uniform(-np.pi, np.pi, (n, 1))], 1))
    qpos[:, 3:7] = mujoco_quat(tilt)
    qpos[:, :3] = rng.uniform(-2, 2, (n, 3))
    state = simulate(qpos)
    poses = body_state_to_poses(state)
    encoding = encode_body_state(state).numpy()
    diff = euler_difference(encode_poses(poses, "amp15_euler"), encoding).reshape(n, 15, 3)
    assert diff[away_from_lock(encoding)].max() < EULER_TOL
    fit = canonical_to_qpos(poses)
    assert fit.clipped.max() == 0
    hands = [HUMANOID15_BODIES.index(b) for b in ("left_hand", "right_hand")]
    assert np.delete(fit.residual, hands, axis=1).max() < ROTATION_TOL
    again = body_state_rotations(simulate(fit.qpos)).numpy()
    assert rotation_angle(np.swapaxes(again, -1, -2) @ body_state_rotations(state).numpy()).max() < ROTATION_TOL
    # Joint angles: equal, except where a body's middle hinge is within 1 degree of +-90 degrees
    # (gimbal lock: its outer hinges trade angle; the rotation, checked above, is still the same).
    for h in hinges():
        same_body = [m for m in hinges() if m.body == h.body]
        near_lock = np.zeros(n, bool)
        if len(same_body) == 3:
            near_lock = np.abs(np.abs(qpos[:, same_body[1].qpos]) - np.pi / 2) < np.radians(1)
        error = np.abs(fit.qpos[~near_lock, h.qpos] - qpos[~near_lock, h.qpos])
        assert error.max() < EULER_TOL, (h.name, np.degrees(error.max()))
    # The root: the same tilt, the heading that canonical poses remove taken off.
    sim_root = quat_to_matrix(fit.qpos[:, 3:7])
    c = SMPL_TO_MUJOCO
    expected = c @ remove_heading(c.T @ quat_to_matrix(qpos[:, 3:7]) @ c) @ c.T
    assert rotation_angle(np.swapaxes(sim_root, -1, -2) @ expected).max() < ROTATION_TOL


def mujoco_quat(matrices: np.ndarray) -> np.ndarray:
    """(w, x, y, z) quaternions of rotation matrices, by MuJoCo itself."""
    out = np.empty((len(matrices), 4))
    for row, m in zip(out, matrices):
        mujoco.mju_mat2Quat(row, m.reshape(-1))
    return out


def test_body_state_to_poses_is_canonical(cmu_round_trip):
    poses = body_state_to_poses(cmu_round_trip["state"])
    poses.take(np.arange(0, len(poses), 50)).validate()
    sample = poses.take(np.arange(0, len(poses), 50))
    forward = axis_angle_to_matrix(sample.root_orient.astype(np.float64))[:, :, 2]
    np.testing.assert_allclose(forward[:, 0], 0.0, atol=1e-5)  # facing +z
    assert np.all(forward[:, 2] > 0)
    np.testing.assert_allclose(surface_min_height(sample.root_orient, sample.body_pose) + sample.transl[:, 1], 0, atol=1e-5)


def test_the_skeletons_look_alike_on_the_cmu_take(cmu, cmu_round_trip):
    """Bone directions of the SMPL skeleton and of the simulated humanoid, in one (MuJoCo) frame."""
    smpl, _ = forward_kinematics(cmu.root_orient, cmu.body_pose, cmu.transl)
    smpl = smpl @ SMPL_TO_MUJOCO.T
    sim = cmu_round_trip["state"].pos.double().numpy()
    for a, b, body_a, body_b in BONES:
        bone = smpl[:, joint_index(b)] - smpl[:, joint_index(a)]
        segment = sim[:, HUMANOID15_BODIES.index(body_b)] - sim[:, HUMANOID15_BODIES.index(body_a)]
        cos = (bone * segment).sum(-1) / np.linalg.norm(bone, axis=-1) / np.linalg.norm(segment, axis=-1)
        angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
        # Measured: means 5-19 deg; the upper arms' 18 / 9 deg are the rest skeletons' own difference.
        assert angle.mean() < 20 and np.percentile(angle, 95) < 35, (a, b, angle.mean())


def test_raised_arms_and_a_squat_look_alike():
    names = list(SMPL_JOINT_NAMES)
    body_pose = np.zeros((2, NUM_BODY_JOINTS, 3))
    body_pose[0, names.index("left_shoulder") - 1] = [0, 0, np.pi / 2]  # both arms straight up
    body_pose[0, names.index("right_shoulder") - 1] = [0, 0, -np.pi / 2]
    for side in ("left", "right"):  # a squat: thighs forward, shins back, a quarter turn each
        body_pose[1, names.index(f"{side}_hip") - 1] = [-np.pi / 2, 0, 0]
        body_pose[1, names.index(f"{side}_knee") - 1] = [np.pi / 2, 0, 0]
    poses = {"root_orient": np.zeros((2, 3)), "body_pose": body_pose}
    fit = canonical_to_qpos(poses)
    state = simulate(fit.qpos)
    smpl, _ = forward_kinematics(poses["root_orient"], body_pose)
    smpl = smpl @ SMPL_TO_MUJOCO.T  # MuJoCo axes: x forward, z up
    model = humanoid15_model()
    head = state.pos[:, 2].double().numpy() + np.einsum(
        "nij,j->ni", quat_to_matrix(state.quat[:, 2].double()).numpy(), model.geom("head").pos)
    sim = state.pos.double().numpy()
    for side in ("left", "right"):
        wrist = sim[0, HUMANOID15_BODIES.index(f"{side}_hand")]
        assert smpl[0, names.index(f"{side}_wrist"), 2] > smpl[0, names.index("head"), 2] + 0.2
        assert wrist[2] > head[0, 2] + 0.2
        knee, hip = sim[1, HUMANOID15_BODIES.index(f"{side}_shin")], sim[1, HUMANOID15_BODIES.index(f"{side}_thigh")]
        assert smpl[1, names.index(f"{side}_knee"), 0] > smpl[1, names.index(f"{side}_hip"), 0] + 0.3
        assert knee[0] > hip[0] + 0.3 and abs(knee[2] - hip[2]) < 0.05
    # Abduction past 160 degrees is clipped, and said so.
    clipped = dict(zip(fit.hinge_names, fit.clipped[0]))
    assert np.isclose(clipped["left_shoulder_x"], np.radians(20)) and np.isclose(clipped["right_shoulder_x"], np.radians(20))


def test_encode_body_state_checks_its_input(cmu_round_trip):
    state = cmu_round_trip["state"]
    assert encode_body_state(state).shape == (2751, 45) and encode_body_state(state).dtype == torch.float32
    assert encode_body_state(state, "amp15_rot6d").shape == (2751, 90)
    assert encode_body_state(state, "smpl24_euler_height").shape == (2751, 73)  # the SMPL joints, by the shares
    with pytest.raises(EncodingError, match="unknown pose encoding 'amp16_euler'"):
        encode_body_state(state, "amp16_euler")
    ant = make_vector_env("ant", 1)
    ant.reset(seed=0)
    with pytest.raises(ValueError, match="humanoid15's bodies"):
        encode_body_state(ant.body_state())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_encode_body_state_on_cuda(cmu_round_trip):
    import dataclasses

    state = cmu_round_trip["state"]
    on_gpu = dataclasses.replace(state, quat=state.quat.cuda())
    for name in ("amp15_euler", "grove_calm15_euler", "grove_smpl24_euler_height"):
        got = encode_body_state(on_gpu, name)
        assert got.device.type == "cuda"
        torch.testing.assert_close(got.cpu(), encode_body_state(state, name), atol=1e-5, rtol=0)


def test_hinge_angles_to_poses_is_body_state_to_poses_without_a_simulator():
    rng = np.random.default_rng(8)
    model = humanoid15_model()
    angles = np.stack([rng.uniform(h.low, h.high, 32) for h in hinges()], 1)
    qpos = np.tile(model.qpos0, (32, 1))
    qpos[:, [h.qpos for h in hinges()]] = angles
    direct, simulated = hinge_angles_to_poses(angles), body_state_to_poses(simulate(qpos))
    assert direct.sequence == "humanoid15" and len(direct) == 32
    for name in ("amp15_rot6d", "smpl24_rot6d_height"):  # the rotations and the height above the ground
        assert np.abs(encode_poses(direct, name) - encode_poses(simulated, name)).max() < 1e-5, name
    with pytest.raises(ValueError, match=r"angles: expected shape \(N, 26\)"):
        hinge_angles_to_poses(angles[:, :25])
