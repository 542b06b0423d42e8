"""Rollout poses: the poses a humanoid15 policy visits while training, saved as canonical pose files.

The GROVE paper adds such poses (re-oriented to the canonical frame) to Pose2CLIP's training
data, so that the poses the agent actually reaches are covered. :class:`RolloutPoseRecorder` is
a training callback (``grove_rl.ppo.train.TrainCallback``): every ``every``-th environment step
it keeps the body orientations of every environment that did not just reset (a reset row shows
its new episode's first state, not a visited pose), and every ``flush_updates`` updates and at
the end it writes them through :func:`grove_rl.envs.humanoid15.body_state_to_poses` (canonical SMPL
poses: y-up, heading removed, feet on the ground) to ``OUT/poses_NNNNN.npz`` in the canonical
pose-file format (``pose2clip.formats.posefile``), one sequence per environment and file, named
``PREFIX/envIII/NNNNN``, each frame's ``frame`` the global step it was recorded at.

``pose2clip data build`` reads them as any other source, kind ``canonical``
(``datasets/manifests/rollouts.toml``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from grove_rl.envs.body_state import BodyState
from grove_rl.envs.humanoid15 import body_state_to_poses
from pose2clip.formats.posefile import save_pose_file
from pose2clip.humanoid.body import HUMANOID15_BODIES


class RolloutPoseRecorder:
    """Records visited poses during training and writes canonical pose files (module docstring).

    Args:
        out_dir: where the pose files go (made when the first one is written).
        every: keep the poses of one environment step in this many (>= 1).
        flush_updates: write a file every this many PPO updates (and at the end).
        prefix: the start of every sequence name (the run's name, so sequences of runs differ).
        fps: the frame rate recorded with each sequence (the control rate, 1 / dt).
    """

    def __init__(self, out_dir: str | Path, every: int = 10, flush_updates: int = 50, prefix: str = "rollout",
                 fps: float = 50.0) -> None:
        if every < 1 or flush_updates < 1:
            raise ValueError(f"rollout poses: every and flush_updates must be >= 1, found {every}, {flush_updates}")
        self.out_dir, self.every, self.flush_updates = Path(out_dir), every, flush_updates
        self.prefix, self.fps = prefix, fps
        self._steps = 0
        self._quats: list[np.ndarray] = []  # (n, 15, 4) per kept step
        self._rows: list[np.ndarray] = []  # environment of each kept pose
        self._frames: list[np.ndarray] = []  # global step of each kept pose
        self.files: list[Path] = []
        self.poses_written = 0

    def on_step(self, global_step: int, env, done: np.ndarray) -> None:
        """Keep the non-reset environments' body orientations on every ``every``-th step."""
        self._steps += 1
        if self._steps % self.every:
            return
        if env.embodiment.body_names != HUMANOID15_BODIES:
            raise ValueError(f"rollout poses: the body map is humanoid15's; {env.embodiment.name!r} has other bodies")
        rows = np.flatnonzero(~np.asarray(done, bool))
        if len(rows):
            self._quats.append(env.body_state().quat.cpu().numpy()[rows])  # a device env's tensors may be on CUDA
            self._rows.append(rows)
            self._frames.append(np.full(len(rows), global_step, np.int64))

    def on_update(self, update: int, global_step: int) -> None:
        """Write the kept poses every ``flush_updates`` updates."""
        if update % self.flush_updates == 0:
            self.flush()

    def close(self) -> None:
        """Write what is left."""
        self.flush()

    def flush(self) -> Path | None:
        """Write the kept poses to the next pose file (None when there are none)."""
        if not self._quats:
            return None
        quats, rows, frames = (np.concatenate(parts) for parts in (self._quats, self._rows, self._frames))
        self._quats, self._rows, self._frames = [], [], []
        number = len(self.files)
        sequences = []
        for env_row in np.unique(rows):
            mine = rows == env_row
            q = torch.from_numpy(quats[mine])
            zeros = torch.zeros(q.shape[:2] + (3,))
            state = BodyState(HUMANOID15_BODIES, zeros, q, zeros, zeros, torch.zeros(len(q), 0), torch.zeros(len(q), 0))
            seq = body_state_to_poses(state, sequence=f"{self.prefix}/env{env_row:03d}/{number:05d}", fps=self.fps)
            seq.frame = frames[mine]
            sequences.append(seq)
        path = save_pose_file(self.out_dir / f"poses_{number:05d}.npz", sequences)
        self.files.append(path)
        self.poses_written += len(quats)
        return path


__all__ = ["RolloutPoseRecorder"]
