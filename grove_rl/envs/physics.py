"""The physics backend of the batched environments: N state rows of one model, stepped together.

:class:`MujocoPhysics` is the C backend (``mujoco.rollout`` on a CPU thread pool). A backend
holds the current state of every row and knows nothing of rewards, observations or episodes;
``BatchedMujocoEnv`` does the rest. Any backend with the same attributes and methods can be
passed to ``BatchedMujocoEnv(..., physics=...)``:

- ``model`` (``mujoco.MjModel``, the embodiment's model with its body sensor block),
  ``num_envs``, ``frame_skip`` (physics steps per ``step``), ``nthread``;
- ``step(ctrl)``: ``ctrl`` (N, nu) float64 actuator controls, held for ``frame_skip`` physics steps;
- ``set_rows(rows, qpos, qvel)``: put rows ``rows`` (k,) in states ``qpos`` (k, nq), ``qvel``
  (k, nv) float64, every other state component reset to the model's defaults, quaternions in
  ``qpos`` normalised, forward-evaluated (their ``sensordata`` describes the new state exactly;
  a backend may compute it when ``sensordata`` is next read, as ``MujocoPhysics`` does);
- ``qpos`` (N, nq), ``qvel`` (N, nv), ``sensordata`` (N, nsensordata), ``physics_state``
  (N, nstate ``mjSTATE_FULLPHYSICS``): float64 arrays of the current state;
- ``close()``: release threads or devices.

Timing of ``sensordata``: MuJoCo evaluates sensors at the start of each physics step, so after
``step`` the sensors describe the state at the start of the last substep (``timestep`` before
``qpos``/``qvel``), as ``data.sensordata`` does after ``mj_step``; after ``set_rows`` they are
exact for those rows.
"""

from __future__ import annotations

import os
from typing import Protocol

import mujoco
import mujoco.rollout
import numpy as np

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


class PhysicsBackend(Protocol):
    """What ``BatchedMujocoEnv`` needs of a physics backend (see the module docstring)."""

    model: mujoco.MjModel
    num_envs: int
    frame_skip: int
    nthread: int

    @property
    def qpos(self) -> np.ndarray: ...
    @property
    def qvel(self) -> np.ndarray: ...
    @property
    def sensordata(self) -> np.ndarray: ...
    @property
    def physics_state(self) -> np.ndarray: ...
    def step(self, ctrl: np.ndarray) -> None: ...
    def set_rows(self, rows: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None: ...
    def close(self) -> None: ...


def default_threads(num_envs: int) -> int:
    """Rollout threads: one per CPU core, at most ``num_envs``; 0 (the calling thread) for one."""
    threads = min(os.cpu_count() or 1, num_envs)
    return threads if threads > 1 else 0


class MujocoPhysics:
    """``num_envs`` state rows of ``model`` stepped by ``mujoco.rollout`` on ``nthread`` threads.

    Args:
        model: the compiled model (shared by every row).
        num_envs: number of rows.
        frame_skip: physics steps per :meth:`step`.
        nthread: rollout threads (``None``: :func:`default_threads`; 0: the calling thread).
    """

    def __init__(self, model: mujoco.MjModel, num_envs: int, frame_skip: int, nthread: int | None = None) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if frame_skip < 1:
            raise ValueError(f"frame_skip must be >= 1, got {frame_skip}")
        self.model = model
        self.num_envs = num_envs
        self.frame_skip = frame_skip
        self.nthread = default_threads(num_envs) if nthread is None else nthread
        self._rollout: mujoco.rollout.Rollout | None = mujoco.rollout.Rollout(nthread=self.nthread)
        # Two chunks of rows per thread: 2-10% less time in rollout than its default of ten (fewer
        # tasks for the pool), most for cheap models (cartpole); benchmarks/bench_envs.py.
        self._chunk_size = max(1, num_envs // (2 * max(1, self.nthread)))
        self._models = [model] * num_envs  # rollout's unchecked path takes one model per row
        self._datas = [mujoco.MjData(model) for _ in range(max(1, self.nthread))]
        self._scratch = mujoco.MjData(model)

        m, k = model, frame_skip
        self._nstate = mujoco.mj_stateSize(m, STATE_SPEC)
        self._state = np.zeros((num_envs, self._nstate))
        self._control = np.zeros((num_envs, k, m.nu))
        self._traj_state = np.zeros((num_envs, k, self._nstate))
        self._traj_sensor = np.zeros((num_envs, k, m.nsensordata))
        self._sensors = self._traj_sensor[:, -1]  # the last substep's sensors, in place (no copy a step)
        self._stale = np.zeros(num_envs, dtype=bool)  # rows set since the last step: sensors not yet evaluated
        self._any_stale = False
        self._qpos_slice = slice(1, 1 + m.nq)  # FULLPHYSICS layout: time, qpos, qvel, act, ...
        self._qvel_slice = slice(1 + m.nq, 1 + m.nq + m.nv)
        self._check_state_layout()
        self._default_state = np.zeros(self._nstate)  # mj_resetData's state: time 0, qpos0, zero velocity, ...
        mujoco.mj_getState(m, self._scratch, self._default_state, STATE_SPEC)
        self._default_rows = np.tile(self._default_state, (num_envs, 1))  # set_rows copies a prefix
        free_or_ball = [int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)]
        self._has_quaternions = bool(np.isin(m.jnt_type, free_or_ball).any())

    def _check_state_layout(self) -> None:
        """Guard against a MuJoCo release that orders ``mjSTATE_FULLPHYSICS`` differently."""
        m, d = self.model, self._scratch
        d.qpos[:], d.qvel[:] = np.arange(m.nq) + 1.0, -np.arange(m.nv) - 1.0
        row = np.zeros(self._nstate)
        mujoco.mj_getState(m, d, row, STATE_SPEC)
        if not (np.array_equal(row[self._qpos_slice], d.qpos) and np.array_equal(row[self._qvel_slice], d.qvel)):
            raise RuntimeError(f"mujoco {mujoco.__version__}: unexpected mjSTATE_FULLPHYSICS layout")
        mujoco.mj_resetData(m, d)

    @property
    def pool(self) -> mujoco.rollout.Rollout:
        """The rollout thread pool, for a caller's own rollouts on the same threads (benchmarks)."""
        if self._rollout is None:
            raise RuntimeError("physics used after close()")
        return self._rollout

    @property
    def qpos(self) -> np.ndarray:
        """Generalised positions (N, nq) of the current states."""
        return self._state[:, self._qpos_slice]

    @property
    def qvel(self) -> np.ndarray:
        """Generalised velocities (N, nv) of the current states."""
        return self._state[:, self._qvel_slice]

    @property
    def sensordata(self) -> np.ndarray:
        """Sensor values (N, nsensordata), timed as the module docstring says."""
        if self._any_stale:
            self._evaluate_stale()
        return self._sensors

    @property
    def physics_state(self) -> np.ndarray:
        """MuJoCo ``mjSTATE_FULLPHYSICS`` state rows (N, nstate)."""
        return self._state

    def step(self, ctrl: np.ndarray) -> None:
        """Hold controls ``ctrl`` (N, nu) for ``frame_skip`` physics steps in every row."""
        if self._rollout is None:
            raise RuntimeError("physics stepped after close()")
        self._control[:] = ctrl[:, None, :]
        self._rollout.rollout(
            self._models, self._datas, self._state, self._control,
            control_spec=mujoco.mjtState.mjSTATE_CTRL.value, skip_checks=True,
            nstep=self.frame_skip, state=self._traj_state, sensordata=self._traj_sensor, chunk_size=self._chunk_size,
        )
        self._state[:] = self._traj_state[:, -1]
        if self._any_stale:
            self._stale[:], self._any_stale = False, False

    def set_rows(self, rows: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Put rows ``rows`` (k,) in states ``qpos`` (k, nq), ``qvel`` (k, nv), forward-evaluated.

        The rows are built in numpy (the default state with these positions and velocities,
        quaternions normalised in place); their sensors are computed when ``sensordata`` is
        next read (one ``mj_forward`` per row), which an autoreset before the next ``step``
        often never does.
        """
        new = self._default_rows[: len(rows)].copy()  # built apart, then one indexed write
        new[:, self._qpos_slice] = qpos
        new[:, self._qvel_slice] = qvel
        if self._has_quaternions:
            for row in new:
                mujoco.mj_normalizeQuat(self.model, row[self._qpos_slice])
        self._state[rows] = new
        self._stale[rows], self._any_stale = True, True

    def _evaluate_stale(self) -> None:
        """Forward-evaluate the rows set since the last step, for their sensors."""
        m, d = self.model, self._scratch
        for row in np.flatnonzero(self._stale).tolist():
            mujoco.mj_setState(m, d, self._state[row], STATE_SPEC)
            mujoco.mj_forward(m, d)
            self._sensors[row] = d.sensordata
        self._stale[:], self._any_stale = False, False

    def close(self) -> None:
        """Stop the rollout thread pool."""
        if self._rollout is not None:
            self._rollout.close()
            self._rollout = None
