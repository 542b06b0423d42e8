"""The MuJoCo Warp physics backend (grove_rl.envs.warp_physics) against the C backend, on Warp's CPU device.

Warp compiles kernels on first use of each model (cartpole about 20 s, ant/humanoid15/anymal_c up
to 90 s on a shared 2-core machine) and caches them on disk (``WARP_CACHE_PATH``, default
``~/.cache/warp``); later tests and runs load them in about a second. Cart-pole's checks run in the
fast suite; the other embodiments' are ``heavy``. Tolerances and horizons are the figures measured
on this machine (docs/grove_rl.md, "Physics backends") with a margin.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
import torch

from grove_rl.envs.embodiment import BodyArrays
from grove_rl.envs.embodiments import get_embodiment
from grove_rl.envs.physics import MujocoPhysics
from grove_rl.envs.warp_physics import WarpPhysics, WarpUnavailableError, WarpUnsupportedError, warp_available
from grove_rl.factory import make_physics, make_vector_env
from grove_rl.ppo.config import PPOConfig

needs_warp = pytest.mark.skipif(not warp_available(), reason="mujoco_warp is not installed (pip install '.[warp]')")
HEAVY = ("ant", "humanoid15", "humanoid15_held", "anymal_c")
EMBODIMENTS = ["cartpole", *(pytest.param(name, marks=pytest.mark.heavy) for name in HEAVY)]

#: Largest |C - Warp| after one control step from reset states: body position (m) and orientation
#: (quaternion components), linear and angular velocity (m/s, rad/s). Measured maxima over 32 worlds:
#: pos <= 3e-7 and vel <= 2e-4 for all but humanoid15_held (pos 2.4e-5, vel 1e-2: its stiff pelvis weld).
POS_TOL, QUAT_TOL = 1e-4, 1e-4
VEL_TOL = {"humanoid15_held": 5e-2}
DEFAULT_VEL_TOL = 1e-3
#: Control steps for which every world of a random-action rollout keeps every body within 1 cm of the
#: C backend's (the smallest over 32 worlds, seed 0; medians are in the docs), measured with mujoco-warp
#: 4.2.0 less a margin. Cart-pole and ANYmal stay close the whole 100 steps (least 100); ant (least 21)
#: and humanoid15 (least 6, held 5) part later, through the chaos of frictional ground contacts.
HORIZON = {"cartpole": 100, "anymal_c": 100, "ant": 16, "humanoid15": 5, "humanoid15_held": 4}


def _pair(name: str, num_envs: int) -> tuple:
    body = get_embodiment(name)
    model, address = body.build_model()
    c = MujocoPhysics(model, num_envs, body.frame_skip, nthread=0)
    w = make_physics(body, num_envs, "warp", "cpu")
    return body, model, address, c, w


def _reset_states(body, model, num_envs: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """States from the embodiment's reset distribution (joint noise; a free root keeps its pose)."""
    hinge_or_slide = np.zeros(model.nq, dtype=bool)
    for j in range(model.njnt):
        if model.jnt_type[j] in (mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE):
            hinge_or_slide[model.jnt_qposadr[j]] = True
    init = model.qpos0 if body.init_qpos is None else np.asarray(body.init_qpos)
    noise = rng.uniform(-body.reset_qpos_noise, body.reset_qpos_noise, (num_envs, model.nq)) * hinge_or_slide
    return init + noise, rng.normal(0.0, body.reset_qvel_noise, (num_envs, model.nv))


def _bodies(physics, address: int, nbody: int) -> BodyArrays:
    return BodyArrays.from_sensordata(physics.sensordata.copy(), address, nbody)


def _quat_error(a: np.ndarray, b: np.ndarray) -> float:
    """Largest component error of quaternions up to sign."""
    return float(np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1)).max())


@needs_warp
@pytest.mark.parametrize("name", EMBODIMENTS)
def test_one_control_step_matches_the_c_backend(name):
    """The same reset states and actions through both envs give the same body state, rewards and flags."""
    num_envs = 16
    env_c = make_vector_env(name, num_envs, nthread=0)
    env_w = make_vector_env(name, num_envs, physics="warp", physics_device="cpu")
    obs_c, _ = env_c.reset(seed=3)
    obs_w, _ = env_w.reset(seed=3)
    np.testing.assert_allclose(obs_w, obs_c, atol=1e-5)
    actions = np.random.default_rng(4).uniform(-1, 1, (num_envs, env_c.model.nu))
    _, reward_c, term_c, trunc_c, info_c = env_c.step(actions)
    _, reward_w, term_w, trunc_w, info_w = env_w.step(actions)
    c, w = env_c.body_state(), env_w.body_state()
    vel_tol = VEL_TOL.get(name, DEFAULT_VEL_TOL)
    assert (w.pos - c.pos).abs().max() < POS_TOL
    assert _quat_error(w.quat.numpy(), c.quat.numpy()) < QUAT_TOL
    assert (w.lin_vel - c.lin_vel).abs().max() < vel_tol
    assert (w.ang_vel - c.ang_vel).abs().max() < vel_tol
    assert (w.qvel - c.qvel).abs().max() < 10 * vel_tol
    np.testing.assert_allclose(info_w["expert_reward"], info_c["expert_reward"], atol=1e-2, rtol=1e-3)
    assert np.array_equal(term_w, term_c) and np.array_equal(trunc_w, trunc_c)
    env_c.close()
    env_w.close()


@needs_warp
@pytest.mark.parametrize("name", EMBODIMENTS)
def test_random_rollouts_stay_close_for_the_stated_horizon(name):
    num_envs, rng = 32, np.random.default_rng(0)
    body, model, address, c, w = _pair(name, num_envs)
    qpos, qvel = _reset_states(body, model, num_envs, rng)
    rows = np.arange(num_envs)
    c.set_rows(rows, qpos, qvel)
    w.set_rows(rows, qpos, qvel)
    offset, scale = body.control_map(model)
    nbody = len(body.body_names)
    for step in range(HORIZON[name]):
        ctrl = offset + scale * rng.uniform(-1, 1, (num_envs, model.nu))
        c.step(ctrl)
        w.step(ctrl)
        error = np.abs(_bodies(c, address, nbody).pos - _bodies(w, address, nbody).pos).max()
        assert error < 0.01, f"{name}: a body is {error:.3f} m off after {step + 1} steps"
    w.close()


@needs_warp
@pytest.mark.heavy
def test_ant_contacts_match_the_c_backend_with_either_friction_cone():
    """From states in ground contact, one ant step agrees to 1e-3 m/s with the model's pyramidal cones and with
    elliptic ones. (mujoco-warp 4.0.0 built the pyramid's tangent frame from the contact normal alone and
    differed by up to ~1 m/s with pyramidal cones; 4.2.0 orients it as C MuJoCo does: 1.6e-6 measured.)"""
    num_envs, rng = 16, np.random.default_rng(1)
    body = get_embodiment("ant")
    errors = {}
    for cone in (mujoco.mjtCone.mjCONE_PYRAMIDAL, mujoco.mjtCone.mjCONE_ELLIPTIC):
        model, address = body.build_model()
        model.opt.cone = int(cone)
        c = MujocoPhysics(model, num_envs, body.frame_skip, nthread=0)
        qpos, qvel = _reset_states(body, model, num_envs, np.random.default_rng(1))
        c.set_rows(np.arange(num_envs), qpos, qvel)
        offset, scale = body.control_map(model)
        for _ in range(15):  # past the landing: the feet are on the floor
            c.step(offset + scale * rng.uniform(-1, 1, (num_envs, model.nu)))
        w = WarpPhysics(model, num_envs, body.frame_skip, device="cpu", name="ant")
        qpos, qvel = c.qpos.copy(), c.qvel.copy()
        c.set_rows(np.arange(num_envs), qpos, qvel)
        w.set_rows(np.arange(num_envs), qpos, qvel)
        ctrl = offset + scale * rng.uniform(-1, 1, (num_envs, model.nu))
        c.step(ctrl)
        w.step(ctrl)
        errors[cone] = np.abs(_bodies(c, address, 13).lin_vel - _bodies(w, address, 13).lin_vel).max()
        w.close()
    assert errors[mujoco.mjtCone.mjCONE_PYRAMIDAL] < 1e-3 and errors[mujoco.mjtCone.mjCONE_ELLIPTIC] < 1e-3, errors


@needs_warp
def test_set_rows_evaluates_those_rows_and_leaves_the_others_alone():
    body, model, address, c, w = _pair("cartpole", 6)
    rng = np.random.default_rng(0)
    qpos, qvel = _reset_states(body, model, 6, rng)
    rows = np.arange(6)
    c.set_rows(rows, qpos, qvel)
    w.set_rows(rows, qpos, qvel)
    np.testing.assert_allclose(w.sensordata, c.sensordata, atol=1e-6)
    np.testing.assert_allclose(w.physics_state, c.physics_state, atol=1e-6)  # time, qpos, qvel in mj_getState layout
    assert w.physics_state.shape == c.physics_state.shape and w.physics_state.dtype == np.float64
    for _ in range(3):
        ctrl = rng.uniform(-3, 3, (6, model.nu))
        c.step(ctrl)
        w.step(ctrl)
    before = {key: getattr(w, key).copy() for key in ("qpos", "qvel", "sensordata", "physics_state")}
    new_qpos, new_qvel = np.array([[0.1, -0.05]]), np.array([[0.3, 0.2]])
    c.set_rows(np.array([2]), new_qpos, new_qvel)
    w.set_rows(np.array([2]), new_qpos, new_qvel)
    others = np.array([0, 1, 3, 4, 5])
    for key, value in before.items():
        np.testing.assert_array_equal(getattr(w, key)[others], value[others], err_msg=key)
    np.testing.assert_allclose(w.sensordata[2], c.sensordata[2], atol=1e-6)
    assert w.physics_state[2, 0] == 0.0  # time reset
    tensors = w.tensors()
    np.testing.assert_array_equal(tensors.qpos.numpy(), w.qpos.astype(np.float32))
    assert tensors.sensordata.shape == (6, model.nsensordata) and tensors.qpos.dtype == torch.float32
    with pytest.raises(ValueError, match=r"ctrl must have shape \(6, 1\)"):
        w.step(np.zeros((5, 1)))
    w.close()
    w.close()
    with pytest.raises(RuntimeError, match="after close"):
        w.step(np.zeros((6, 1)))


@needs_warp
def test_captured_graphs_replay_exactly_the_launches_they_recorded():
    """Steps, resets and state reads replayed from Warp's CPU graphs equal the same launches issued from Python."""
    body = get_embodiment("cartpole")
    model = body.build_model()[0]
    runs = {}
    for capture in (True, False):
        w = WarpPhysics(model, 4, body.frame_skip, device="cpu", name="cartpole", capture=capture)
        rng = np.random.default_rng(2)
        w.set_rows(np.arange(4), np.zeros((4, 2)), rng.normal(0, 0.1, (4, 2)))
        trace = []
        for step in range(6):
            w.step(rng.uniform(-3, 3, (4, 1)))
            if step in (2, 4):  # the second reset replays the captured graph
                w.set_rows(np.array([step % 4]), rng.normal(0, 0.05, (1, 2)), np.zeros((1, 2)))
            trace.append(np.concatenate([w.physics_state, w.sensordata], axis=1))
        runs[capture] = np.stack(trace)
        w.close()
    np.testing.assert_array_equal(runs[True], runs[False])


@needs_warp
def test_reset_sensors_evaluated_or_not_the_next_step_is_the_same():
    """The forward of set_rows rows runs only when sensordata is read; a step without that read ends the same."""
    body = get_embodiment("cartpole")
    model = body.build_model()[0]
    rng = np.random.default_rng(3)
    start, ctrl = rng.normal(0, 0.05, (4, 2)), rng.uniform(-3, 3, (2, 4, 1))
    ends = []
    for read in (True, False):
        w = WarpPhysics(model, 4, body.frame_skip, device="cpu", name="cartpole")
        w.set_rows(np.arange(4), start, np.zeros((4, 2)))
        w.step(ctrl[0])
        w.set_rows(np.array([1, 3]), start[:2], np.ones((2, 2)))
        if read:
            assert np.abs(w.sensordata[1] - w.sensordata[0]).max() > 0  # row 1 evaluated at its new state
        w.step(ctrl[1])
        ends.append(np.concatenate([w.physics_state, w.sensordata], axis=1))
        w.close()
    np.testing.assert_array_equal(ends[0], ends[1])


@needs_warp
def test_autoresets_follow_the_c_backend_over_episodes():
    """Random cart-pole actions end episodes every few dozen steps; both envs end and restart the same ones."""
    env_c = make_vector_env("cartpole", 8, nthread=0)
    env_w = make_vector_env("cartpole", 8, physics="warp", physics_device="cpu")
    obs_c, _ = env_c.reset(seed=5)
    obs_w, _ = env_w.reset(seed=5)
    rng = np.random.default_rng(6)
    episodes = 0
    for _ in range(80):
        actions = rng.uniform(-1, 1, (8, 1))
        obs_c, _, term_c, trunc_c, info_c = env_c.step(actions)
        obs_w, _, term_w, trunc_w, info_w = env_w.step(actions)
        assert np.array_equal(term_w, term_c) and np.array_equal(trunc_w, trunc_c)
        np.testing.assert_allclose(obs_w, obs_c, atol=1e-3)
        if "episode" in info_c:
            episodes += int(info_c["_episode"].sum())
            np.testing.assert_array_equal(info_w["episode"]["l"], info_c["episode"]["l"])
    assert episodes >= 8
    env_c.close()
    env_w.close()


@needs_warp
def test_an_unsupported_feature_is_named_with_the_embodiment():
    with pytest.raises(WarpUnsupportedError, match=r"humanoid_v5: MuJoCo Warp .* mjSOL_PGS is unsupported"):
        make_physics(get_embodiment("humanoid_v5"), 2, "warp", "cpu")


@needs_warp
def test_a_missing_cuda_device_is_a_clear_error():
    import warp as wp

    wp.init()
    if wp.get_cuda_device_count() > 0:
        pytest.skip("a CUDA device is present")
    with pytest.raises(WarpUnavailableError, match="finds no CUDA device"):
        make_physics(get_embodiment("cartpole"), 2, "warp", "cuda")


def test_backend_choice_errors():
    body = get_embodiment("cartpole")
    with pytest.raises(ValueError, match=r"unknown physics backend 'bullet'; choose one of \['mujoco', 'warp'\]"):
        make_physics(body, 2, "bullet")
    with pytest.raises(ValueError, match="a device applies to physics 'warp'"):
        make_physics(body, 2, "mujoco", "cuda")
    with pytest.raises(ValueError, match="nthread applies to the 'mujoco' physics backend"):
        make_physics(body, 2, "warp", "cpu", nthread=2)
    assert make_physics(body, 2, "mujoco") is None  # the env builds its default C backend
    with pytest.raises(ValueError, match="physics must be 'mujoco' or 'warp'"):
        PPOConfig(physics="bullet")
    with pytest.raises(ValueError, match="physics_device .* applies to physics 'warp' only"):
        PPOConfig(physics_device="cpu")
    if not warp_available():
        with pytest.raises(WarpUnavailableError, match=r"pip install '\.\[warp\]'"):
            make_physics(body, 2, "warp", "cpu")


@needs_warp
def test_grove_train_takes_physics_warp(tmp_path):
    """``--physics warp`` trains on the device loop (its learning test: tests/test_grove_device_loop.py)."""
    from grove_rl.cli import main

    out = tmp_path / "run"
    code = main(["train", "--env", "cartpole", "--physics", "warp", "--physics-device", "cpu", "--total-steps", "256",
                 "--num-envs", "4", "--num-steps", "64", "--no-progress", "-o", str(out)])
    assert code == 0
    config = json.loads((out / "config.json").read_text())
    assert config["physics"] == "warp" and config["physics_device"] == "cpu"
    assert (out / "policy" / "model.safetensors").is_file()
