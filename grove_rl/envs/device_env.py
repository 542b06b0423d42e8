"""N environments of one embodiment on MuJoCo Warp, stepped and reset on the device in torch.

:class:`DeviceBatchedEnv` is :class:`grove_rl.envs.batched.BatchedMujocoEnv` with every array a
torch tensor on the physics' Warp device (``"cpu"``, or ``"cuda:N"``, where nothing of a step
crosses to the host): actions come in as a tensor, are clipped and mapped to controls written
into the device ``ctrl`` array, the physics steps by graph replay
(:meth:`~grove_rl.envs.warp_physics.WarpPhysics.step_device`), the body state is read from the
device sensor array, the reward and expert reward run on it, the fall test, truncation, episode
counters and the ``SAME_STEP`` autoreset are torch operations, and the observation is built in
torch. Reset states are drawn with a ``torch.Generator`` on the device and put by the physics'
masked reset (:meth:`~grove_rl.envs.warp_physics.WarpPhysics.set_rows_masked`).

Same semantics as ``BatchedMujocoEnv``: the same reset distribution (uniform joint-position noise
on hinges and slides, Gaussian velocities; other random numbers), controls
``offset + scale * clip(action)`` (computed in float64, as there), the body state's timing,
termination on a fall or a non-finite state (the reward of such a row is 0), truncation after
``max_episode_steps``, the expert reward in ``info["expert_reward"]``. Differences forced by staying
on the device: ``info`` always holds ``final_obs``/``_final_obs`` and ``episode``/``_episode``
(rows flagged where an episode ended; zeros elsewhere), since whether any row ended is not known
without a sync; a non-finite state is tested on qpos, qvel and the sensors (``BatchedMujocoEnv``
tests the whole ``mjSTATE_FULLPHYSICS`` row); MuJoCo Warp's overflow flags are gathered on the
device and raised by :meth:`DeviceBatchedEnv.check_overflow` (the training loop calls it once per
update), not after every step. On the CPU device, where a check costs no device sync, the reset
is skipped on steps where no episode ended.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv

from grove_rl.envs.batched import RewardFn, set_box_spaces
from grove_rl.envs.body_state import BodyState
from grove_rl.envs.embodiment import BodyArrays, Embodiment
from grove_rl.envs.embodiments import TORCH_OBSERVERS
from grove_rl.envs.warp_physics import WarpPhysics, default_device


class DeviceBatchedEnv(VectorEnv):
    """``num_envs`` environments of one embodiment on a Warp device, in torch (see the module docstring).

    Args:
        embodiment: the robot and its rules (its ``observe`` needs a torch twin in
            ``grove_rl.envs.embodiments.TORCH_OBSERVERS``).
        num_envs: number of environments.
        reward_fn: the reward returned by ``step`` (batched, on the device's tensors).
        expert_fn: the task's expert reward, in ``info["expert_reward"]`` (``None``: ``reward_fn``).
        max_episode_steps: truncation length (``None``: the embodiment's ``episode_steps``).
        physics: the :class:`WarpPhysics` (``None``: one on ``device`` for ``embodiment.build_model()``);
            its ``num_envs`` and ``frame_skip`` must match.
        device: the Warp device of a physics built here (``None``: CUDA when Warp sees one, else its CPU).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, embodiment: Embodiment, num_envs: int, reward_fn: RewardFn, expert_fn: RewardFn | None = None,
                 max_episode_steps: int | None = None, physics: WarpPhysics | None = None,
                 device: str | None = None) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        max_episode_steps = embodiment.episode_steps if max_episode_steps is None else max_episode_steps
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        if embodiment.observe not in TORCH_OBSERVERS:
            raise ValueError(f"{embodiment.name}: its observation {embodiment.observe.__name__} has no torch twin in "
                             "grove_rl.envs.embodiments.TORCH_OBSERVERS; the device env needs one")
        if physics is None:
            physics = WarpPhysics(embodiment.build_model()[0], num_envs, embodiment.frame_skip,
                                  device=device or default_device(), name=embodiment.name)
        elif device is not None:
            raise ValueError("device is the physics' own when a physics is given")
        if physics.num_envs != num_envs or physics.frame_skip != embodiment.frame_skip:
            raise ValueError(f"physics has {physics.num_envs} worlds and frame_skip {physics.frame_skip}; "
                             f"the env needs {num_envs} and {embodiment.name}'s {embodiment.frame_skip}")
        self.embodiment = embodiment
        self.num_envs = num_envs
        self.reward_fn = reward_fn
        self.expert_fn = expert_fn if expert_fn is not None else reward_fn
        self.max_episode_steps = max_episode_steps
        self.physics = physics
        self.model = model = physics.model
        self.nthread = 0
        self._tensors = physics.tensors()
        self.device = self._tensors.qpos.device
        self.dt = model.opt.timestep * embodiment.frame_skip
        self._observe = TORCH_OBSERVERS[embodiment.observe]
        self._sensor_adr = embodiment.sensor_address(model)
        offset, scale = embodiment.control_map(model)
        self._ctrl_offset, self._ctrl_scale = (torch.as_tensor(v, dtype=torch.float64, device=self.device)
                                               for v in (offset, scale))
        self._init_qpos, self._noisy_qpos = self._reset_distribution()
        self._steps = torch.zeros(num_envs, dtype=torch.int64, device=self.device)
        self._episode_return = torch.zeros(num_envs, dtype=torch.float64, device=self.device)
        self._episode_expert = torch.zeros(num_envs, dtype=torch.float64, device=self.device)
        self._overflow = torch.zeros(num_envs, dtype=torch.int32, device=self.device)
        self._generator = torch.Generator(device=self.device)
        self._generator.seed()
        #: Skip the (masked, unconditional) reset on steps where no episode ended: a check that costs a
        #: host sync on CUDA, none on the CPU device, where it is on.
        self.skip_idle_resets = self.device.type == "cpu"

        set_box_spaces(self, self.observe().shape[1], model.nu)

    # ----------------------------------------------------------------- state views
    @property
    def qpos(self) -> torch.Tensor:
        """Generalised positions (N, nq) of the current states: a live float32 view on the device."""
        return self._tensors.qpos

    @property
    def qvel(self) -> torch.Tensor:
        """Generalised velocities (N, nv) of the current states: a live float32 view on the device."""
        return self._tensors.qvel

    def _sensordata(self) -> torch.Tensor:
        """The device sensor array, rows reset since the last step forward-evaluated first (if any)."""
        self.physics.forward_pending()
        return self._tensors.sensordata

    def _body_arrays(self) -> BodyArrays:
        """Body views of the device sensors, read (and reset rows evaluated) on first use."""
        return BodyArrays(self._sensordata, self._sensor_adr, len(self.embodiment.body_names))

    def body_state(self, arrays: BodyArrays | None = None) -> BodyState:
        """The per-body state as float32 tensors on the device; copies, the caller's to keep."""
        arrays = self._body_arrays() if arrays is None else arrays
        return BodyState(
            body_names=self.embodiment.body_names,
            pos=arrays.pos.clone(), quat=arrays.quat.clone(), lin_vel=arrays.lin_vel.clone(),
            ang_vel=arrays.ang_vel.clone(), qpos=self.qpos.clone(), qvel=self.qvel.clone(),
        )

    def observe(self) -> torch.Tensor:
        """Observations (N, obs_dim) of the current states, float32 on the device (a new tensor)."""
        return self._observe(self.qpos, self.qvel, self._body_arrays()).float()

    # ----------------------------------------------------------------- reset
    def _reset_distribution(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The reset pose (nq,) and the mask of the qpos entries that get noise, on the device."""
        init, mask = self.embodiment.reset_pose(self.model)
        return (torch.as_tensor(init, dtype=torch.float64, device=self.device),
                torch.as_tensor(mask, device=self.device))

    def _reset_rows(self, rows: torch.Tensor) -> None:
        """Draw fresh initial states for the environments flagged in ``rows`` (N,) bool, on the device."""
        e, n = self.embodiment, self.num_envs
        uniform = torch.rand((n, self.model.nq), generator=self._generator, device=self.device, dtype=torch.float64)
        noise = (2.0 * uniform - 1.0) * e.reset_qpos_noise
        qvel = torch.randn((n, self.model.nv), generator=self._generator, device=self.device) * e.reset_qvel_noise
        qpos = (self._init_qpos + noise * self._noisy_qpos).float()
        self.physics.set_rows_masked(rows, qpos, qvel)
        self._steps.masked_fill_(rows, 0)
        self._episode_return.masked_fill_(rows, 0.0)
        self._episode_expert.masked_fill_(rows, 0.0)
        self._overflow.masked_fill_(rows, 0)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[torch.Tensor, dict]:
        """Reset every environment; a ``seed`` makes the whole run (resets and autoresets) repeatable."""
        if seed is not None:
            self._generator.manual_seed(seed)
        self._reset_rows(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        return self.observe(), {}

    def set_state(self, row: int, qpos: np.ndarray, qvel: np.ndarray | None = None) -> None:
        """Put environment ``row`` in configuration ``qpos`` (velocities ``qvel``, default zero), from the host.

        For tests and inspection (one host copy); its episode counters are left alone.
        """
        qpos = np.asarray(qpos, dtype=np.float64)
        if qpos.shape != (self.model.nq,):
            raise ValueError(f"qpos must have shape ({self.model.nq},), got {qpos.shape}")
        qvel = np.zeros(self.model.nv) if qvel is None else np.asarray(qvel, dtype=np.float64)
        self.physics.set_rows(np.array([row]), qpos[None], qvel[None])

    # ----------------------------------------------------------------- step
    def advance(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Step physics for every environment without autoreset.

        Returns reward (N,) float32, expert reward (N,) float32, terminated (N,) and truncated (N,) bool.
        """
        if not isinstance(actions, torch.Tensor) or tuple(actions.shape) != (self.num_envs, self.model.nu):
            shape = tuple(actions.shape) if isinstance(actions, torch.Tensor) else type(actions).__name__
            raise ValueError(f"actions must be a tensor of shape {(self.num_envs, self.model.nu)}, got {shape}")
        if actions.device != self.device:
            raise ValueError(f"actions must be on the env's device {self.device}, got {actions.device}")
        clipped = actions.detach().double().clamp(-1.0, 1.0)
        self._tensors.ctrl.copy_(self._ctrl_offset + self._ctrl_scale * clipped)
        self.physics.step_device()
        self._overflow |= self._tensors.overflow
        self._steps += 1

        arrays = self._body_arrays()
        state = self.body_state(arrays)
        action = clipped.float()
        reward = self._evaluate(self.reward_fn, state, action)
        expert = reward if self.expert_fn is self.reward_fn else self._evaluate(self.expert_fn, state, action)
        unstable = ~(torch.isfinite(state.qpos).all(1) & torch.isfinite(state.qvel).all(1)
                     & torch.isfinite(self._tensors.sensordata).all(1))
        reward, expert = reward.masked_fill(unstable, 0.0), expert.masked_fill(unstable, 0.0)
        terminated = self.embodiment.is_fallen(self.qpos, arrays) | unstable
        truncated = (self._steps >= self.max_episode_steps) & ~terminated
        self._episode_return += reward
        self._episode_expert += expert
        return reward, expert, terminated, truncated

    def _evaluate(self, reward_fn: RewardFn, state: BodyState, action: torch.Tensor) -> torch.Tensor:
        """Call a reward function; check it returned one value per environment; float32 on the device."""
        value = reward_fn(state, action)
        if not isinstance(value, torch.Tensor) or tuple(value.shape) != (self.num_envs,):
            shape = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
            name = getattr(reward_fn, "__name__", repr(reward_fn))
            raise ValueError(f"reward function {name} must return a tensor of shape ({self.num_envs},), got {shape}")
        return value.detach().to(self.device, torch.float32)

    def step(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        """Gymnasium vector step with same-step autoreset, every value a tensor on the device (module docstring)."""
        reward, expert, terminated, truncated = self.advance(actions)
        done = terminated | truncated
        obs = self.observe()
        info: dict[str, Any] = {
            "expert_reward": expert,
            "final_obs": obs.masked_fill(~done[:, None], 0.0), "_final_obs": done,
            "episode": {"r": self._episode_return.masked_fill(~done, 0.0),
                        "expert": self._episode_expert.masked_fill(~done, 0.0),
                        "l": self._steps.masked_fill(~done, 0)},
            "_episode": done,
        }
        if not self.skip_idle_resets or bool(done.any()):
            self._reset_rows(done)
            obs = torch.where(done[:, None], self.observe(), obs)
        return obs, reward, terminated, truncated, info

    def check_overflow(self) -> None:
        """Raise if MuJoCo Warp overflowed in any world since its reset (one host read of the gathered flags)."""
        self.physics.raise_on_overflow(self._overflow.cpu().numpy())

    def close(self, **kwargs: Any) -> None:
        """Release the physics (device arrays and graphs)."""
        if getattr(self, "physics", None) is not None:
            self.physics.close()
