"""Rendering a rollout of a saved policy to a video with MuJoCo's renderer.

MuJoCo picks its GL backend from ``MUJOCO_GL`` when it is first imported; for headless
machines set ``MUJOCO_GL=osmesa`` (or ``egl``) before that (the ``grove`` command does).
``.gif`` is written by Pillow; ``.mp4`` needs the ``imageio-ffmpeg`` package.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import imageio.v3 as iio
import mujoco
import numpy as np
import torch

from grove_rl.envs.batched import BatchedMujocoEnv
from grove_rl.factory import make_vector_env
from grove_rl.ppo.checkpoint import load_policy

VIDEO_SUFFIXES = (".gif", ".mp4")


@dataclass(frozen=True)
class PlayResult:
    """What a rendered rollout achieved."""

    frames: int
    episode_return: float
    expert_return: float
    fell: bool


def tracking_camera(env: BatchedMujocoEnv) -> mujoco.MjvCamera:
    """A camera following the embodiment's first reported body, from its front-left, slightly above."""
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = env.model.body(env.embodiment.body_names[0]).id
    camera.distance = env.embodiment.camera_distance
    camera.azimuth = 135.0
    camera.elevation = -15.0
    return camera


def resolve_policy_dir(run_dir: Path) -> Path:
    """The checkpoint directory of a run (``RUN_DIR/policy``) or ``run_dir`` itself if it is one."""
    if (run_dir / "policy" / "config.json").is_file():
        return run_dir / "policy"
    if (run_dir / "config.json").is_file() and (run_dir / "model.safetensors").is_file():
        return run_dir
    raise FileNotFoundError(f"no policy checkpoint in {run_dir} (expected {run_dir / 'policy' / 'config.json'})")


def play(run_dir: Path, video: Path, max_steps: int | None = None, width: int = 480, height: int = 360,
         seed: int = 0, deterministic: bool = True) -> PlayResult:
    """Roll out the saved policy of ``run_dir`` for one episode and write every frame to ``video``.

    ``max_steps`` ``None``: the episode length the policy was trained with (the embodiment's
    ``episode_steps`` for a checkpoint that does not record it).
    """
    if video.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"video {video}: unsupported suffix {video.suffix!r}; use one of {VIDEO_SUFFIXES}")
    agent, meta = load_policy(resolve_policy_dir(run_dir))
    if max_steps is None:
        max_steps = meta.get("ppo", {}).get("max_episode_steps")
    env = make_vector_env(meta["env"], 1, meta.get("task"), max_episode_steps=max_steps, nthread=0)
    if env.single_observation_space.shape[0] != meta["obs_dim"]:
        raise ValueError(f"{run_dir}: policy expects {meta['obs_dim']} observations, env {meta['env']} gives "
                         f"{env.single_observation_space.shape[0]}")
    renderer = mujoco.Renderer(env.model, height=height, width=width)
    for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
        renderer.scene.flags[flag] = False  # shadows cost ~120 ms a frame on a CPU renderer
    data, camera = mujoco.MjData(env.model), tracking_camera(env)

    def frame() -> np.ndarray:
        mujoco.mj_setState(env.model, data, env.physics_state[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(env.model, data)
        renderer.update_scene(data, camera)
        return renderer.render().copy()

    torch.manual_seed(seed)
    obs, _ = env.reset(seed=seed)
    frames, total, expert, fell = [frame()], 0.0, 0.0, False
    for _ in range(env.max_episode_steps):
        with torch.no_grad():
            action = agent.act(torch.from_numpy(obs), deterministic=deterministic).numpy()
        reward, expert_reward, terminated, truncated = env.advance(action)
        obs = env.observe()
        total += float(reward[0])
        expert += float(expert_reward[0])
        frames.append(frame())
        if terminated[0] or truncated[0]:
            fell = bool(terminated[0])
            break
    renderer.close()
    env.close()
    write_video(video, frames, fps=round(1.0 / env.dt))
    return PlayResult(len(frames), total, expert, fell)


def write_video(path: Path, frames: list[np.ndarray], fps: int) -> None:
    """Write RGB frames as a looping GIF or an H.264 MP4 (the latter needs ``imageio-ffmpeg``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        iio.imwrite(path, np.stack(frames), duration=1000.0 / fps, loop=0)
        return
    try:
        import imageio_ffmpeg  # noqa: F401  (the plugin imageio uses for mp4)
    except ImportError:
        raise RuntimeError(f"writing {path} needs the imageio-ffmpeg package (pip install imageio-ffmpeg); "
                           "or write a .gif") from None
    iio.imwrite(path, np.stack(frames), plugin="FFMPEG", fps=fps, codec="libx264", macro_block_size=8)
