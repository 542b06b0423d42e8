"""N copies of one MuJoCo model stepped together, as a gymnasium VectorEnv.

One compiled model, one physics state row per environment, held by a physics backend
(``grove_rl.envs.physics``; by default ``mujoco.rollout`` on a C++ thread pool) that steps every
row ``frame_skip`` physics steps per environment step. The per-body state is read from a block
of frame sensors appended to the model, so no Python loop over environments runs per step.

Timing of the body state: MuJoCo evaluates sensors at the start of each physics step, so the
body state after an environment step is the one of its last physics substep (``timestep``
before the returned ``qpos``/``qvel``); this is the same moment ``data.xpos`` describes after
``mj_step`` in gymnasium's MuJoCo environments. At reset it is exact.

Autoreset is ``SAME_STEP``: when an episode ends, ``step`` returns the reward and flags of its
last step, the first observation of the next episode, and the last observation in
``info["final_obs"]`` (rows flagged in ``info["_final_obs"]``).
"""

from __future__ import annotations

import math
from typing import Any, Callable

import gymnasium
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv

from grove_rl.envs.body_state import BodyState
from grove_rl.envs.embodiment import BodyArrays, Embodiment
from grove_rl.envs.physics import MujocoPhysics, PhysicsBackend

#: A reward computed batched from the state: ``(state, action (N, nu)) -> reward (N,)``.
RewardFn = Callable[[BodyState, torch.Tensor], torch.Tensor]


class _Float32Copy:
    """One step's body arrays (one cast-and-copy of the sensor block), ``qpos`` and ``qvel`` in float32.

    :meth:`tensor` makes the field a :meth:`BodyState.deferred` reads first into a contiguous tensor
    of these copies, so a reward pays only for the fields it reads and the state stays the caller's
    to keep (nothing of it is a view of the physics' buffers, which the next step overwrites).
    """

    __slots__ = ("bodies", "qpos", "qvel")

    def __init__(self, bodies: BodyArrays, qpos: np.ndarray, qvel: np.ndarray) -> None:
        self.bodies = bodies.astype(np.float32)
        self.qpos = qpos.astype(np.float32)
        self.qvel = qvel.astype(np.float32)

    def tensor(self, field: str) -> torch.Tensor:
        """The contiguous float32 tensor of ``field`` (a ``BodyState`` tensor field)."""
        if field == "qpos" or field == "qvel":
            return torch.from_numpy(getattr(self, field))
        return torch.from_numpy(np.ascontiguousarray(getattr(self.bodies, field)))


def set_box_spaces(env: VectorEnv, obs_dim: int, nu: int) -> None:
    """Give a vector env of ``env.num_envs`` its float32 spaces: observations unbounded, actions in [-1, 1]."""
    env.single_observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    env.single_action_space = gymnasium.spaces.Box(-1.0, 1.0, (nu,), np.float32)
    env.observation_space = gymnasium.vector.utils.batch_space(env.single_observation_space, env.num_envs)
    env.action_space = gymnasium.vector.utils.batch_space(env.single_action_space, env.num_envs)


class BatchedMujocoEnv(VectorEnv):
    """``num_envs`` environments of one embodiment, stepped together.

    Args:
        embodiment: the robot and its rules.
        num_envs: number of environments.
        reward_fn: the reward returned by ``step`` (batched, on torch tensors).
        expert_fn: the task's expert reward, reported in ``info["expert_reward"]`` every step
            whatever ``reward_fn`` is (``None``: same as ``reward_fn``).
        max_episode_steps: episodes are truncated after this many steps (``None``: the
            embodiment's ``episode_steps``).
        nthread: rollout threads of the default backend (``None``: one per CPU core, at most
            ``num_envs``; none, i.e. the calling thread, for a single environment or a single core).
        physics: the physics backend (``None``: :class:`MujocoPhysics` on ``embodiment.build_model()``);
            its ``num_envs`` and ``frame_skip`` must match. See ``grove_rl.envs.physics``.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        embodiment: Embodiment,
        num_envs: int,
        reward_fn: RewardFn,
        expert_fn: RewardFn | None = None,
        max_episode_steps: int | None = None,
        nthread: int | None = None,
        physics: PhysicsBackend | None = None,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if max_episode_steps is None:
            max_episode_steps = embodiment.episode_steps
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        self.embodiment = embodiment
        self.num_envs = num_envs
        self.reward_fn = reward_fn
        self.expert_fn = expert_fn if expert_fn is not None else reward_fn
        self.max_episode_steps = max_episode_steps
        if physics is None:
            physics = MujocoPhysics(embodiment.build_model()[0], num_envs, embodiment.frame_skip, nthread)
        elif nthread is not None:
            raise ValueError("nthread is set on the physics backend when one is given, not on the env")
        if physics.num_envs != num_envs or physics.frame_skip != embodiment.frame_skip:
            raise ValueError(f"physics backend has {physics.num_envs} rows and frame_skip {physics.frame_skip}; "
                             f"the env needs {num_envs} and {embodiment.name}'s {embodiment.frame_skip}")
        self.physics = physics
        self.model = physics.model
        self.nthread = physics.nthread
        self._sensor_adr = embodiment.sensor_address(self.model)
        self.dt = self.model.opt.timestep * embodiment.frame_skip
        self._ctrl_offset, self._ctrl_scale = embodiment.control_map(self.model)
        self._init_qpos, self._noisy_qpos = embodiment.reset_pose(self.model)
        self._noise_everywhere = bool(self._noisy_qpos.all())  # no free root: every qpos entry gets noise
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._longest = 0  # an upper bound of _steps (exact after a full reset): no truncation test below max
        self._episode_sums = np.zeros((2, num_envs))  # the return and the expert return of each running episode
        self._episode_return, self._episode_expert = self._episode_sums
        self._rng = np.random.default_rng()

        set_box_spaces(self, self.observe().shape[1], self.model.nu)

    # ----------------------------------------------------------------- state views
    @property
    def qpos(self) -> np.ndarray:
        """Generalised positions (N, nq) of the current states."""
        return self.physics.qpos

    @property
    def qvel(self) -> np.ndarray:
        """Generalised velocities (N, nv) of the current states."""
        return self.physics.qvel

    @property
    def physics_state(self) -> np.ndarray:
        """MuJoCo ``mjSTATE_FULLPHYSICS`` state rows (N, nstate), for rendering or inspection."""
        return self.physics.physics_state

    def _body_arrays(self) -> BodyArrays:
        """The body arrays of the current states (the backend's sensors read on first use)."""
        physics = self.physics
        return BodyArrays(lambda: physics.sensordata, self._sensor_adr, len(self.embodiment.body_names))

    def body_state(self, arrays: BodyArrays | None = None) -> BodyState:
        """The per-body state of all environments as float32 torch tensors (see ``BodyState``).

        Every call copies: the tensors are the caller's to keep. The sensor block, ``qpos`` and
        ``qvel`` are copied now (three cast-and-copy passes); each field becomes a tensor when
        first read (:meth:`BodyState.deferred`). ``arrays``: this step's ``_body_arrays()``,
        when the caller has them already.
        """
        arrays = self._body_arrays() if arrays is None else arrays
        copies = _Float32Copy(arrays, self.qpos, self.qvel)
        return BodyState.deferred(self.embodiment.body_names, copies.tensor)

    def observe(self) -> np.ndarray:
        """Observations (N, obs_dim) of the current states, float32."""
        obs = self.embodiment.observe(self.qpos, self.qvel, self._body_arrays())
        return np.asarray(obs, dtype=np.float32)

    # ----------------------------------------------------------------- reset
    def set_state(self, row: int, qpos: np.ndarray, qvel: np.ndarray | None = None) -> None:
        """Put environment ``row`` in configuration ``qpos`` (velocities ``qvel``, default zero).

        Its body state describes the new state when next read; its episode counters are left alone.
        """
        qpos = np.asarray(qpos, dtype=np.float64)
        if qpos.shape != (self.model.nq,):
            raise ValueError(f"qpos must have shape ({self.model.nq},), got {qpos.shape}")
        qvel = np.zeros(self.model.nv) if qvel is None else np.asarray(qvel, dtype=np.float64)
        self.physics.set_rows(np.array([row]), qpos[None], qvel[None])

    def _reset_rows(self, rows: np.ndarray) -> None:
        """Draw fresh initial states for the environments ``rows``."""
        m, e, k = self.model, self.embodiment, len(rows)
        noise = self._rng.uniform(-e.reset_qpos_noise, e.reset_qpos_noise, (k, m.nq))
        qvel = self._rng.normal(0.0, e.reset_qvel_noise, (k, m.nv))
        if not self._noise_everywhere:
            noise *= self._noisy_qpos
        self.physics.set_rows(rows, self._init_qpos + noise, qvel)
        self._steps[rows] = 0
        self._episode_return[rows] = 0.0
        self._episode_expert[rows] = 0.0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Reset every environment; a ``seed`` makes the whole run (resets and autoresets) repeatable."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._reset_rows(np.arange(self.num_envs))
        self._longest = 0
        return self.observe(), {}

    # ----------------------------------------------------------------- step
    def advance(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step physics for every environment without autoreset.

        Returns reward (N,), expert reward (N,), terminated (N,) and truncated (N,) for the step.
        """
        actions = np.asarray(actions)
        if actions.dtype != np.float32:
            actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.num_envs, self.model.nu):
            raise ValueError(f"actions must have shape {(self.num_envs, self.model.nu)}, got {actions.shape}")
        # Clipped in the actions' own precision (float32 clipped is float64 clipped, rounded: exact); the
        # controls in float64. np.clip's Python wrapper costs more than the work.
        actions = np.minimum(np.maximum(actions, -1.0), 1.0)
        self.physics.step(self._ctrl_offset + self._ctrl_scale * actions)
        self._steps += 1
        self._longest += 1

        arrays = self._body_arrays()
        state = self.body_state(arrays)
        action_t = torch.from_numpy(actions if actions.dtype == np.float32 else actions.astype(np.float32))
        reward = self._evaluate(self.reward_fn, state, action_t)
        expert = reward if self.expert_fn is self.reward_fn else self._evaluate(self.expert_fn, state, action_t)
        terminated = self.embodiment.is_fallen(self.qpos, arrays)
        physics_state = self.physics.physics_state
        if not math.isfinite(np.add.reduce(physics_state, axis=None)):  # a NaN or inf (or an overflow): which rows?
            unstable = ~np.isfinite(physics_state).all(axis=1)
            reward[unstable], expert[unstable] = 0.0, 0.0
            terminated = terminated | unstable
        if self._longest >= self.max_episode_steps:
            self._longest = int(self._steps.max())  # exact again: rows reset since count from 0
        if self._longest >= self.max_episode_steps:
            truncated = (self._steps >= self.max_episode_steps) & ~terminated
        else:
            truncated = np.zeros(self.num_envs, dtype=bool)
        if expert is reward:
            self._episode_sums += reward
        else:
            self._episode_return += reward
            self._episode_expert += expert
        return reward, expert, terminated, truncated

    def _evaluate(self, reward_fn: RewardFn, state: BodyState, action: torch.Tensor) -> np.ndarray:
        """Call a reward function and check that it returned one value per environment."""
        value = reward_fn(state, action)
        if not isinstance(value, torch.Tensor) or value.shape != (self.num_envs,):
            shape = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
            name = getattr(reward_fn, "__name__", repr(reward_fn))
            raise ValueError(f"reward function {name} must return a tensor of shape ({self.num_envs},), got {shape}")
        if value.requires_grad or not value.is_cpu:
            value = value.detach().cpu()
        return value.numpy().astype(np.float64)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Gymnasium vector step with same-step autoreset (see the module docstring)."""
        reward, expert, terminated, truncated = self.advance(actions)
        done = terminated | truncated
        info: dict[str, Any] = {"expert_reward": expert}
        obs = self.observe()
        rows = done.nonzero()[0]
        if len(rows):
            info["final_obs"], info["_final_obs"] = np.where(done[:, None], obs, 0), done
            returns = np.where(done, self._episode_sums, 0.0)
            info["episode"] = {"r": returns[0], "expert": returns[1], "l": np.where(done, self._steps, 0)}
            info["_episode"] = done.copy()
            self._reset_rows(rows)
            obs = self.observe()  # the other rows' states are untouched: their observations are the same
        return obs, reward.astype(np.float32), terminated, truncated, info

    def close(self, **kwargs: Any) -> None:
        """Release the physics backend (its threads or device)."""
        if getattr(self, "physics", None) is not None:
            self.physics.close()
