"""Physics backends side by side: C MuJoCo (``mujoco.rollout``) and MuJoCo Warp, against the number of worlds.

One run prints, per embodiment and number of worlds N, env-steps/s (summed over worlds) of:
- ``physics``: the backend alone, ``step(ctrl)`` on pre-drawn random controls (one control step =
  ``frame_skip`` physics steps);
- ``env``: ``BatchedMujocoEnv.step`` on that backend (actions in, expert reward, observation,
  fall test, autoreset; numpy on the host);
for ``mujoco`` (one rollout thread per core) and ``warp`` on every Warp device present (CPU
always, CUDA where there is one; N on Warp's CPU device is capped by ``--cpu-max-worlds``); and
for Warp the device loop, where nothing of a step crosses to the host:
- ``dev physics``: ``WarpPhysics.step_device`` on controls written into the device ``ctrl`` array;
- ``dev env``: ``DeviceBatchedEnv.step`` (torch actions on the device, expert reward, observation,
  fall test, autoreset, all in torch on the device).
Then PPO env-steps/s end to end with the expert reward on each backend (``warp``: the device loop,
policy and update on the Warp device). Warp's kernel load (compile on the first run of a model,
cached on disk afterwards) is timed apart and printed.

    .venv/bin/python benchmarks/bench_physics_backends.py [--embodiments humanoid15 ant] [--worlds 64 1024 16384]
        [--steps 20] [--cpu-max-worlds 1024] [--ppo-env humanoid15] [--ppo-envs 256] [--ppo-steps 32768]
        [--cuda-ppo-envs 4096] [--cuda-ppo-steps 1048576] [--smoke]

Goals of issue 13 on one H100 (not measurable without a GPU): humanoid15 physics >= 1M env-steps/s,
PPO with the expert reward >= 300k env-steps/s end to end.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from bench_envs import machine

from grove_rl.envs.embodiments import get_embodiment
from grove_rl.envs.physics import MujocoPhysics
from grove_rl.envs.warp_physics import WarpPhysics, warp_available
from grove_rl.factory import make_device_env, make_vector_env
from grove_rl.ppo import PPOConfig
from grove_rl.runs.train import train_from_config

EMBODIMENTS = ("humanoid15", "ant", "cartpole", "anymal_c")
WORLDS = (64, 256, 1024, 4096, 16384)


def warp_devices() -> list[str]:
    """Warp's devices here: "cpu", then "cuda" when Warp sees a GPU (none without the warp extra)."""
    if not warp_available():
        return []
    import warp as wp

    wp.init()
    return ["cpu"] + (["cuda"] if wp.get_cuda_device_count() > 0 else [])


def backends(devices: list[str]) -> list[tuple[str, str | None]]:
    """(physics, device) pairs to measure: the C backend, then Warp on each device."""
    return [("mujoco", None)] + [("warp", device) for device in devices]


def make_backend(name: str, num_envs: int, physics: str, device: str | None):
    body = get_embodiment(name)
    model = body.build_model()[0]
    if physics == "mujoco":
        return MujocoPhysics(model, num_envs, body.frame_skip)
    return WarpPhysics(model, num_envs, body.frame_skip, device=device, name=name)


def physics_rate(name: str, num_envs: int, steps: int, physics: str, device: str | None) -> tuple[float, float]:
    """Env-steps/s of the backend alone, and the seconds of its first two steps (Warp: kernel load, graph capture)."""
    backend = make_backend(name, num_envs, physics, device)
    body, model = get_embodiment(name), backend.model
    offset, scale = body.control_map(model)
    ctrls = offset + scale * np.random.default_rng(0).uniform(-1, 1, (steps + 2, num_envs, model.nu))
    start = time.perf_counter()
    start_qpos = model.qpos0 if body.init_qpos is None else np.asarray(body.init_qpos)  # the env's reset pose
    backend.set_rows(np.arange(num_envs), np.tile(start_qpos, (num_envs, 1)), np.zeros((num_envs, model.nv)))
    for ctrl in ctrls[:2]:
        backend.step(ctrl)
        _ = backend.qpos, backend.sensordata  # what the env reads every step (Warp: the host copies)
    first = time.perf_counter() - start
    start = time.perf_counter()
    for ctrl in ctrls[2:]:
        backend.step(ctrl)
        _ = backend.qpos, backend.sensordata
    rate = steps * num_envs / (time.perf_counter() - start)
    backend.close()
    return rate, first


def env_rate(name: str, num_envs: int, steps: int, physics: str, device: str | None) -> float:
    """Env-steps/s of ``BatchedMujocoEnv.step`` on the backend, after two warm-up steps."""
    env = make_vector_env(name, num_envs, physics=physics, physics_device=device)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps + 2, num_envs, env.model.nu))
    env.reset(seed=0)
    env.step(actions[0])
    env.step(actions[1])
    start = time.perf_counter()
    for action in actions[2:]:
        env.step(action)
    rate = steps * num_envs / (time.perf_counter() - start)
    env.close()
    return rate


def _synchronize(device: torch.device) -> None:
    """Wait for the device's queued work (CUDA); nothing on the CPU, where it has run already."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def device_physics_rate(name: str, num_envs: int, steps: int, device: str) -> float:
    """Env-steps/s of ``WarpPhysics.step_device``: controls written into the device ``ctrl`` array, no host read."""
    physics = make_backend(name, num_envs, "warp", device)
    body, model = get_embodiment(name), physics.model
    view = physics.tensors()
    offset, scale = body.control_map(model)
    start_qpos = model.qpos0 if body.init_qpos is None else np.asarray(body.init_qpos)
    physics.set_rows(np.arange(num_envs), np.tile(start_qpos, (num_envs, 1)), np.zeros((num_envs, model.nv)))
    ctrls = torch.as_tensor(offset + scale * np.random.default_rng(0).uniform(-1, 1, (steps + 2, num_envs, model.nu)),
                            dtype=torch.float32, device=view.ctrl.device)
    for ctrl in ctrls[:2]:  # graph capture
        view.ctrl.copy_(ctrl)
        physics.step_device()
    _synchronize(view.ctrl.device)
    start = time.perf_counter()
    for ctrl in ctrls[2:]:
        view.ctrl.copy_(ctrl)
        physics.step_device()
    _synchronize(view.ctrl.device)
    rate = steps * num_envs / (time.perf_counter() - start)
    physics.close()
    return rate


def device_env_rate(name: str, num_envs: int, steps: int, device: str) -> float:
    """Env-steps/s of ``DeviceBatchedEnv.step`` (torch actions on the device), after two warm-up steps."""
    env = make_device_env(name, num_envs, device=device)
    generator = torch.Generator(device=env.device).manual_seed(0)
    actions = torch.rand((steps + 2, num_envs, env.model.nu), generator=generator, device=env.device) * 2 - 1
    env.reset(seed=0)
    env.step(actions[0])
    env.step(actions[1])
    _synchronize(env.device)
    start = time.perf_counter()
    for action in actions[2:]:
        env.step(action)
    _synchronize(env.device)
    rate = steps * num_envs / (time.perf_counter() - start)
    env.close()
    return rate


def ppo_rate(name: str, total_steps: int, num_envs: int, physics: str, device: str | None) -> tuple[float, float]:
    """PPO env-steps/s (the run's own steps_per_s at its end) with the expert reward, and the wall seconds."""
    config = PPOConfig(env=name, total_steps=total_steps, num_envs=num_envs, num_steps=32, progress_bar=False,
                       physics=physics, physics_device=device)
    with tempfile.TemporaryDirectory() as run_dir:
        start = time.perf_counter()
        result = train_from_config(config, Path(run_dir))
        return result.history[-1]["steps_per_s"], time.perf_counter() - start


def main() -> None:
    """Measure and print every figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--embodiments", nargs="+", default=list(EMBODIMENTS))
    parser.add_argument("--worlds", nargs="+", type=int, default=list(WORLDS))
    parser.add_argument("--steps", type=int, default=20, help="control steps per measurement")
    parser.add_argument("--cpu-max-worlds", type=int, default=1024, help="largest N on Warp's CPU device")
    parser.add_argument("--ppo-env", default="humanoid15")
    parser.add_argument("--ppo-envs", type=int, default=256, help="worlds of the PPO runs")
    parser.add_argument("--ppo-steps", type=int, default=32_768)
    parser.add_argument("--cuda-ppo-envs", type=int, default=4096, help="worlds of the PPO run on CUDA")
    parser.add_argument("--cuda-ppo-steps", type=int, default=1_048_576, help="env steps of the PPO run on CUDA")
    parser.add_argument("--smoke", action="store_true", help="tiny sizes: cart-pole, 64 worlds, a short PPO run")
    args = parser.parse_args()
    if args.smoke:
        args.embodiments, args.worlds, args.steps = ["cartpole"], [64], 5
        args.ppo_env, args.ppo_envs, args.ppo_steps = "cartpole", 16, 1024
        args.cuda_ppo_envs, args.cuda_ppo_steps = 256, 16_384
    torch.set_num_threads(1)
    devices = warp_devices()
    print(f"machine: {machine()}")
    print(f"Warp devices: {devices or 'none (mujoco_warp not installed)'}")
    if "cuda" not in devices:
        print("no GPU here: Warp runs on its CPU device only; the issue's H100 goals are not measured")
    print(f"env-steps/s, random actions, {args.steps} control steps per figure (the first two apart)")
    print(f"{'embodiment':<11} {'N':>6} {'backend':<11} {'physics':>10} {'env':>10} {'dev physics':>12} "
          f"{'dev env':>10} {'first 2 steps s':>16}")
    for name in args.embodiments:
        for num_envs in args.worlds:
            for physics, device in backends(devices):
                if device == "cpu" and num_envs > args.cpu_max_worlds:
                    continue
                rate, first = physics_rate(name, num_envs, args.steps, physics, device)
                stepped = env_rate(name, num_envs, args.steps, physics, device)
                if device is None:
                    on_device = f"{'-':>12} {'-':>10}"
                else:
                    on_device = (f"{device_physics_rate(name, num_envs, args.steps, device):>12.0f} "
                                 f"{device_env_rate(name, num_envs, args.steps, device):>10.0f}")
                label = physics if device is None else f"warp:{device}"
                print(f"{name:<11} {num_envs:>6} {label:<11} {rate:>10.0f} {stepped:>10.0f} {on_device} {first:>16.2f}")
    print(f"PPO with the expert reward on {args.ppo_env}, 32 steps a rollout (warp: the device loop, policy and "
          f"update on the Warp device):")
    ppo_rate(args.ppo_env, 512, 16, "mujoco", None)  # untimed: the first run pays torch's and the logger's start-up
    for physics, device in backends(devices):
        envs, steps = (args.cuda_ppo_envs, args.cuda_ppo_steps) if device == "cuda" else (args.ppo_envs, args.ppo_steps)
        rate, wall = ppo_rate(args.ppo_env, steps, envs, physics, device)
        label = physics if device is None else f"warp:{device}"
        print(f"  {label:<11} {envs:>6} worlds {steps:>8} steps {rate:>9.0f} env-steps/s end to end "
              f"({wall:.1f} s wall)")


if __name__ == "__main__":
    main()
