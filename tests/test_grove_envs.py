"""grove_rl environments: body order, state tensors, reset/termination rules, seeding, API checks."""

from __future__ import annotations

import gymnasium
import mujoco
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from grove_rl.envs import EMBODIMENTS
from grove_rl.envs.embodiments import HUMANOID_V5_BODIES, pose2clip_embodiments
from grove_rl.factory import make_env, make_vector_env
from pose2clip.humanoid import body as humanoid15
from pose2clip.humanoid.body import HUMANOID15_BODIES

torch.set_num_threads(1)

DOCUMENTED_HUMANOID15 = (
    "pelvis", "torso", "head", "right_upper_arm", "right_lower_arm", "right_hand",
    "left_upper_arm", "left_lower_arm", "left_hand", "right_thigh", "right_shin", "right_foot",
    "left_thigh", "left_shin", "left_foot",
)
DOCUMENTED_HUMANOID_V5 = (
    "torso", "lwaist", "pelvis", "right_thigh", "right_shin", "right_foot",
    "left_thigh", "left_shin", "left_foot", "right_upper_arm", "right_lower_arm",
    "left_upper_arm", "left_lower_arm",
)
ALL_ENVS = sorted(EMBODIMENTS)


def _random_rollout(name: str, seed: int, steps: int = 25, num_envs: int = 3) -> tuple[np.ndarray, np.ndarray]:
    env = make_vector_env(name, num_envs)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    observations, rewards = [obs], []
    for _ in range(steps):
        obs, reward, _, _, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        observations.append(obs)
        rewards.append(reward)
    env.close()
    return np.stack(observations), np.stack(rewards)


def test_humanoid15_bodies_are_the_documented_fifteen_in_order():
    env = make_vector_env("humanoid15", 2)
    assert HUMANOID15_BODIES == DOCUMENTED_HUMANOID15
    model_order = tuple(env.model.body(i).name for i in range(1, env.model.nbody))
    assert model_order == DOCUMENTED_HUMANOID15
    env.reset(seed=0)
    state = env.body_state()
    assert state.body_names == DOCUMENTED_HUMANOID15
    assert state.pos.shape == (2, 15, 3) and state.quat.shape == (2, 15, 4)
    assert state.lin_vel.shape == (2, 15, 3) and state.ang_vel.shape == (2, 15, 3)
    assert state.pos.dtype == torch.float32
    assert state.qpos.shape == (2, env.model.nq) and state.qvel.shape == (2, env.model.nv)


def test_each_embodiment_says_whether_pose2clip_reads_it():
    assert pose2clip_embodiments() == ("humanoid15", "humanoid15_held")
    for name, embodiment in EMBODIMENTS.items():
        assert embodiment.reads_pose2clip == (embodiment.body_map is not None)
        if embodiment.reads_pose2clip:  # the body map reads humanoid15's bodies from humanoid15's MJCF models
            assert embodiment.body_map == "humanoid15" and embodiment.body_names == HUMANOID15_BODIES
            assert embodiment.model_path in (humanoid15.MODEL_PATH, humanoid15.HELD_MODEL_PATH)
    assert not EMBODIMENTS["humanoid_v5"].reads_pose2clip  # a humanoid, but other bodies


def test_humanoid15_body_frames_align_with_world_at_rest():
    env = make_vector_env("humanoid15", 1)
    data = mujoco.MjData(env.model)
    mujoco.mj_forward(env.model, data)
    np.testing.assert_allclose(data.xquat[1:], np.tile([1.0, 0, 0, 0], (15, 1)), atol=1e-12)
    z = {name: data.xpos[env.model.body(name).id][2] for name in DOCUMENTED_HUMANOID15}
    assert z["head"] > z["torso"] > z["pelvis"] > z["right_shin"] > z["right_foot"]
    assert data.xpos[env.model.body("left_hand").id][1] > 0 > data.xpos[env.model.body("right_hand").id][1]
    height = data.geom_xpos[env.model.geom("head").id][2] + env.model.geom("head").size[0]
    assert 1.6 < height < 1.9  # adult height, metres


@pytest.mark.parametrize("name", ALL_ENVS)
def test_body_state_matches_mujoco_kinematics_at_reset(name):
    env = make_vector_env(name, 2)
    env.reset(seed=3)
    state = env.body_state()
    data = mujoco.MjData(env.model)
    for row in range(2):
        mujoco.mj_setState(env.model, data, env.physics_state[row], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(env.model, data)
        ids = [env.model.body(b).id for b in env.embodiment.body_names]
        np.testing.assert_allclose(state.pos[row].numpy(), data.xpos[ids], atol=1e-5)
        np.testing.assert_allclose(state.quat[row].numpy(), data.xquat[ids], atol=1e-5)


def test_humanoid_stands_at_reset():
    env = make_vector_env("humanoid15", 4)
    env.reset(seed=0)
    state = env.body_state()
    feet = state.pos[:, [state.index("right_foot"), state.index("left_foot")], 2]
    assert torch.all(state.pos[:, 0, 2] > 0.95)
    assert torch.all((feet > 0.075) & (feet < 0.095))  # soles within 1 cm of the floor
    assert torch.all(state.axis("torso", 2)[:, 2] > 0.99)  # upright
    data = mujoco.MjData(env.model)
    for row in range(4):
        mujoco.mj_setState(env.model, data, env.physics_state[row], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(env.model, data)
        assert all(data.contact[i].dist > -1e-3 for i in range(data.ncon))  # no interpenetration
    _, _, terminated, _ = env.advance(np.zeros((4, env.model.nu)))
    assert not terminated.any()


def test_humanoid_falls_without_actuation():
    env = make_vector_env("humanoid15", 2)
    env.reset(seed=0)
    fell_at = None
    for step in range(150):  # 3 seconds
        _, _, terminated, _ = env.advance(np.zeros((2, env.model.nu)))
        if terminated.all():
            fell_at = step
            break
    assert fell_at is not None, "the unactuated humanoid did not fall within 3 s"
    assert fell_at > 10  # it stood for a moment first
    assert torch.all(env.body_state().pos[:, 0, 2] < 0.6)


@pytest.mark.parametrize("name", ALL_ENVS)
def test_env_is_repeatable_under_a_seed(name):
    obs_a, rew_a = _random_rollout(name, seed=7)
    obs_b, rew_b = _random_rollout(name, seed=7)
    obs_c, _ = _random_rollout(name, seed=8)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    assert not np.array_equal(obs_a[0], obs_c[0])
    assert np.isfinite(obs_a).all()


@pytest.mark.parametrize("name", ALL_ENVS)
@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value is")  # unbounded on purpose
def test_single_env_passes_gymnasium_env_checker(name):
    env = make_env(name)
    check_env(env, skip_render_check=True)
    env.close()


def test_fallen_episode_autoresets_in_the_same_step():
    env = make_vector_env("cartpole", 2)
    env.reset(seed=0)
    for step in range(100):
        obs, reward, terminated, truncated, info = env.step(np.ones((2, 1)))
        if terminated.any():
            break
    assert terminated.all(), "pushing the cart hard one way must tip the pole over"
    assert info["_final_obs"].all() and info["_episode"].all()
    assert np.all(np.abs(info["final_obs"][:, 1]) > 0.2)  # the pole had fallen
    assert np.all(np.abs(obs[:, 1]) < 0.02)  # and the returned observation starts a new episode
    assert np.all(info["episode"]["l"] == step + 1)
    np.testing.assert_allclose(info["episode"]["expert"], info["episode"]["r"])


def test_episode_truncates_at_max_steps():
    env = make_vector_env("ant", 2, max_episode_steps=5)
    env.reset(seed=0)
    flags = [env.step(np.zeros((2, 8)))[3] for _ in range(5)]
    assert not any(f.any() for f in flags[:4]) and flags[4].all()


@pytest.mark.parametrize("name", ["ant", "cartpole", "anymal_c"])
def test_reset_noise_moves_every_hinge_and_slide_joint_and_leaves_the_free_root(name):
    env = make_vector_env(name, 16)
    env.reset(seed=0)
    m, half_width = env.model, env.embodiment.reset_qpos_noise
    joints = np.zeros(m.nq, dtype=bool)
    for j in range(m.njnt):
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE:
            joints[m.jnt_qposadr[j]] = True
    offset = env.qpos - env._init_qpos
    assert np.all(np.abs(offset[:, joints]) <= half_width)
    assert np.all(np.abs(offset[:, joints]).max(axis=0) > half_width / 4)  # every joint was moved
    np.testing.assert_array_equal(offset[:, ~joints], 0.0)  # a free root keeps its pose


def test_default_episode_length_is_300():
    env = make_vector_env("cartpole", 1)
    assert env.max_episode_steps == 300


def test_expert_reward_is_reported_whatever_is_optimised():
    env = make_vector_env("ant", 3, reward_fn=lambda state, action: -action.square().sum(-1))
    env.reset(seed=0)
    actions = np.full((3, 8), 0.5)
    _, reward, _, _, info = env.step(actions)
    np.testing.assert_allclose(reward, -2.0)
    np.testing.assert_allclose(info["expert_reward"], env.body_state().lin_vel[:, 0, 0].numpy(), atol=1e-6)


def test_bad_inputs_give_clear_errors():
    with pytest.raises(KeyError, match="choose one of"):
        make_vector_env("spot", 1)
    with pytest.raises(ValueError, match="not 'ant'"):
        make_vector_env("ant", 1, task="bow")
    env = make_vector_env("ant", 2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 8\)"):
        env.step(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="num_envs"):
        make_vector_env("ant", 0)


def test_humanoid15_local_rotations_are_the_joint_rotations():
    from scipy.spatial.transform import Rotation

    from grove_rl.envs.humanoid15 import mujoco_local_rotations
    from pose2clip.humanoid.body import HUMANOID15_PARENTS

    env = make_vector_env("humanoid15", 2)
    for body, parent in zip(DOCUMENTED_HUMANOID15, HUMANOID15_PARENTS):
        expected = "world" if parent < 0 else DOCUMENTED_HUMANOID15[parent]
        assert env.model.body(env.model.body(body).parentid[0]).name == expected
    qpos = env.model.qpos0.copy()
    env.set_state(0, qpos)
    angles = {"right_elbow": 1.2, "left_shoulder_x": 0.3, "left_shoulder_y": -0.4, "left_shoulder_z": 0.5}
    for joint, angle in angles.items():
        qpos[env.model.joint(joint).qposadr[0]] = angle
    env.set_state(1, qpos)
    rotations = mujoco_local_rotations(env.body_state())
    torch.testing.assert_close(rotations[0], torch.eye(3, dtype=torch.float64).expand(15, 3, 3), atol=1e-5, rtol=0)
    elbow = Rotation.from_rotvec([0.0, -1.2, 0.0]).as_matrix()  # right_elbow axis is -y
    np.testing.assert_allclose(rotations[1, 4].numpy(), elbow, atol=1e-5)
    shoulder = Rotation.from_euler("XYZ", [0.3, 0.4, 0.5]).as_matrix()  # left_shoulder_y axis is -y
    np.testing.assert_allclose(rotations[1, 6].numpy(), shoulder, atol=1e-5)
    np.testing.assert_allclose(rotations[1, 5].numpy(), np.eye(3), atol=1e-5)  # the hand follows the forearm


def test_anymal_stands_on_its_pd_actuators_and_ships_its_licence():
    from grove_rl.envs.embodiments import ANYMAL_BODIES, ASSETS

    env = make_vector_env("anymal_c", 2)
    assert tuple(env.model.body(i).name for i in range(1, env.model.nbody)) == ANYMAL_BODIES
    assert 45 < env.model.body_subtreemass[1] < 60  # ANYmal C weighs about 50 kg
    env.reset(seed=0)
    feet = env.body_state().pos[:, [env.body_state().index(f"{leg}_FOOT") for leg in ("LF", "RF", "LH", "RH")], 2]
    assert torch.all(feet < 0.04)  # the foot spheres (radius 0.03) start on the floor
    for _ in range(100):  # 2 s holding the standing pose (action 0)
        _, _, terminated, _ = env.advance(np.zeros((2, 12)))
        assert not terminated.any()
    height = env.body_state().pos[:, 0, 2]
    assert torch.all((height > 0.45) & (height < 0.56))
    licence = (ASSETS / "anymal_c" / "ANYmal_c_license.txt").read_text()
    assert "ANYbotics" in licence and "Redistribution and use" in licence


def test_a_reward_of_the_wrong_shape_is_named_in_the_error():
    def per_body_reward(state, action):
        return state.pos[..., 2]

    env = make_vector_env("ant", 2, reward_fn=per_body_reward)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"per_body_reward must return a tensor of shape \(2,\), got \(2, 13\)"):
        env.step(np.zeros((2, 8)))


def test_humanoid_v5_bodies_are_the_documented_thirteen_in_model_order():
    env = make_vector_env("humanoid_v5", 2)
    assert HUMANOID_V5_BODIES == DOCUMENTED_HUMANOID_V5
    assert tuple(env.model.body(i).name for i in range(1, env.model.nbody)) == DOCUMENTED_HUMANOID_V5
    assert set(DOCUMENTED_HUMANOID15) - set(DOCUMENTED_HUMANOID_V5) == {"head", "right_hand", "left_hand"}
    env.reset(seed=0)
    state = env.body_state()
    assert state.body_names == DOCUMENTED_HUMANOID_V5
    assert state.pos.shape == (2, 13, 3) and state.quat.shape == (2, 13, 4)
    assert state.lin_vel.shape == (2, 13, 3) and state.ang_vel.shape == (2, 13, 3)
    assert state.qpos.shape == (2, 24) and state.qvel.shape == (2, 23)
    assert env.single_observation_space.shape == (45,) and env.single_action_space.shape == (17,)
    assert env.dt == pytest.approx(0.015) and env.max_episode_steps == 300
    z = {name: float(state.pos[0, state.index(name), 2]) for name in DOCUMENTED_HUMANOID_V5}
    assert z["torso"] > z["lwaist"] > z["pelvis"] > z["right_shin"] > z["right_foot"]
    assert 1.39 < z["torso"] < 1.41  # the free root starts at 1.4 m, as in Humanoid-v5


def test_humanoid_v5_steps_exactly_like_gymnasiums_humanoid_v5():
    env = make_vector_env("humanoid_v5", 1)
    env.reset(seed=1)
    twin = gymnasium.make("Humanoid-v5").unwrapped
    twin.reset(seed=0)
    assert twin.frame_skip == env.embodiment.frame_skip
    np.testing.assert_array_equal(twin.model.body_mass, env.model.body_mass)
    twin.set_state(env.qpos[0].copy(), env.qvel[0].copy())
    rng = np.random.default_rng(0)
    for _ in range(10):
        action = rng.uniform(-1, 1, 17)
        env.advance(action[None])
        twin.do_simulation(0.4 * action, twin.frame_skip)  # Humanoid-v5 controls lie in [-0.4, 0.4]
        np.testing.assert_allclose(env.qpos[0], twin.data.qpos, atol=1e-8)
        np.testing.assert_allclose(env.qvel[0], twin.data.qvel, atol=1e-7)
    twin.close()


def test_humanoid_v5_terminates_outside_the_healthy_torso_height_range():
    env = make_vector_env("humanoid_v5", 5)
    qpos = np.tile(env.model.qpos0, (5, 1))
    qpos[:, 2] = [0.99, 1.0, 1.01, 1.99, 2.0]
    fallen = env.embodiment.is_fallen(qpos, env._body_arrays())
    np.testing.assert_array_equal(fallen, [True, True, False, False, True])  # healthy: 1.0 < z < 2.0
    env.reset(seed=0)
    fell_at = None
    for step in range(100):  # 1.5 s without actuation
        _, _, terminated, _ = env.advance(np.zeros((5, 17)))
        if terminated.all():
            fell_at = step
            break
    assert fell_at is not None and fell_at > 10, fell_at
    assert np.all(env.qpos[:, 2] <= 1.0)


def test_physics_backend_is_injectable_and_checked():
    from grove_rl.envs import EMBODIMENTS
    from grove_rl.envs.batched import BatchedMujocoEnv
    from grove_rl.envs.physics import MujocoPhysics
    from grove_rl.rewards.expert import keep_upright

    body = EMBODIMENTS["cartpole"]
    model, _ = body.build_model()
    given = make_vector_env("cartpole", 3)
    given.reset(seed=4)
    env = BatchedMujocoEnv(body, 3, keep_upright, physics=MujocoPhysics(model, 3, body.frame_skip, nthread=0))
    obs, _ = env.reset(seed=4)
    np.testing.assert_array_equal(obs, given.observe())
    actions = np.random.default_rng(0).uniform(-1, 1, (5, 3, 1))
    for action in actions:
        assert np.array_equal(env.step(action)[0], given.step(action)[0])
    with pytest.raises(ValueError, match="2 rows and frame_skip 2; the env needs 3"):
        BatchedMujocoEnv(body, 3, keep_upright, physics=MujocoPhysics(model, 2, body.frame_skip))
    with pytest.raises(ValueError, match="nthread is set on the physics backend"):
        BatchedMujocoEnv(body, 3, keep_upright, nthread=1, physics=MujocoPhysics(model, 3, body.frame_skip))
    bare = mujoco.MjSpec.from_file(str(body.model_path)).compile()
    with pytest.raises(ValueError, match="no body sensor"):
        BatchedMujocoEnv(body, 3, keep_upright, physics=MujocoPhysics(bare, 3, body.frame_skip))
    env.close()
    env.close()  # closing twice is harmless
    with pytest.raises(RuntimeError, match="after close"):
        env.physics.step(np.zeros((3, 1)))


def test_set_rows_normalises_quaternions_and_evaluates_the_sensors():
    env = make_vector_env("ant", 3)
    env.reset(seed=0)
    qpos = np.tile(env._init_qpos, (2, 1))
    qpos[:, 3:7] = [[2.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0]]  # not unit quaternions
    qpos[1, 7] = 0.3
    before = env.physics_state[1].copy()
    env.physics.set_rows(np.array([0, 2]), qpos, np.zeros((2, env.model.nv)))
    np.testing.assert_array_equal(env.physics_state[1], before)  # the other row is untouched
    np.testing.assert_allclose(env.qpos[[0, 2], 3:7], [[1, 0, 0, 0], [0.5**0.5, 0.5**0.5, 0, 0]], atol=1e-12)
    data = mujoco.MjData(env.model)
    for row in (0, 2):
        mujoco.mj_setState(env.model, data, env.physics_state[row], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(env.model, data)
        np.testing.assert_array_equal(env.physics.sensordata[row], data.sensordata)
