"""The MuJoCo Warp physics backend: N worlds of one model stepped by ``mujoco_warp`` on a Warp device.

:class:`WarpPhysics` has the interface of :class:`grove_rl.envs.physics.MujocoPhysics` (the
``PhysicsBackend`` seam of ``BatchedMujocoEnv``): ``step(ctrl)``, ``set_rows(rows, qpos, qvel)``,
the ``qpos`` / ``qvel`` / ``sensordata`` / ``physics_state`` views (float64 numpy) and ``close``.
The model is the embodiment's ``MjModel`` (with its body sensor block) put on the device with
``mjw.put_model``; one ``mjw.Data`` holds every world. It needs the optional extra
``pip install .[warp]`` (``mujoco-warp`` and ``warp-lang``).

Devices: ``"cpu"`` (Warp's CPU device: slow, for tests) or ``"cuda"`` / ``"cuda:N"``. The launches
of a step (``frame_skip`` physics steps), of a reset and of a state read are captured once (a CUDA
graph, or Warp's CPU graph: 20x faster than issuing MuJoCo Warp's hundreds of launches per physics
step from Python) and replayed. What crosses to the host per environment step is what the env's numpy interface forces: the
controls in (N x nu float32), and, when the env reads them, qpos, qvel and sensordata out
(plus the FULLPHYSICS rows and a per-world overflow flag), each copied once per step into
pinned host buffers. :meth:`WarpPhysics.tensors` hands the same arrays to torch on the device
without a copy, for a device-resident consumer: ``grove_rl.envs.device_env.DeviceBatchedEnv`` writes
the controls into ``tensors().ctrl`` and calls :meth:`WarpPhysics.step_device`, resets rows with
:meth:`WarpPhysics.set_rows_masked` (a device mask and device states) and evaluates them with
:meth:`WarpPhysics.forward_pending`, none of which copies to or waits for the host. On CUDA, Warp's
stream and torch's current stream are ordered by GPU-side waits around each of these calls.

Differences from the C backend: MuJoCo Warp computes in float32 (the C backend in float64);
its worlds keep the solver's warm start from one control step to the next (``mujoco.rollout``
cold-starts every ``step``), so states agree to float32 and solver tolerance, not bit for bit.
Frictional ground contacts make the two part soonest (docs/grove_rl.md, "Why contacts part the backends").
A row whose state becomes non-finite stays so until the env resets it (C MuJoCo resets such a
row's data itself with a warning). The sensors of rows put by ``set_rows`` are evaluated when
``sensordata`` is next read before a step (the env often does not read them: a step evaluates
them itself); that forward-evaluates every world (MuJoCo Warp has no per-world forward), then puts
back the sensors of the other rows: about the cost of one physics step.

Kernels compile on first use of each model (tens of seconds on a CPU) and are cached on disk by
Warp (``WARP_CACHE_PATH``, default ``~/.cache/warp``); later runs load them in about a second.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Callable, Iterator

import mujoco
import numpy as np
import torch

from grove_rl.envs.physics import STATE_SPEC

try:  # the optional extra
    import mujoco_warp as mjw
    import warp as wp

    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)  # no banner, no line per compiled module
except ImportError:  # pragma: no cover - exercised where the extra is not installed
    mjw = None
    wp = None

INSTALL_HINT = "pip install '.[warp]' (mujoco-warp and warp-lang)"
#: Constraint rows per world: MuJoCo Warp's default (64 for these models) left little margin over the
#: 43 rows measured with C MuJoCo on humanoid15_held under random actions (an overflow raises).
DEFAULT_NJMAX = 128


class WarpUnavailableError(ImportError):
    """``mujoco_warp`` / ``warp`` are not installed, or the requested Warp device does not exist."""


class WarpUnsupportedError(NotImplementedError):
    """The model uses a MuJoCo feature that MuJoCo Warp does not implement."""


def warp_available() -> bool:
    """Whether the optional ``mujoco_warp`` and ``warp`` packages import."""
    return mjw is not None


def _require_warp() -> None:
    if mjw is None:
        raise WarpUnavailableError(f"the Warp physics backend needs mujoco_warp and warp: {INSTALL_HINT}")


def resolve_device(device: str) -> Any:
    """The Warp device named ``device`` ("cpu", "cuda", "cuda:N"), with a clear error if it is absent."""
    _require_warp()
    wp.init()
    names = [str(d) for d in wp.get_devices()]
    if device.startswith("cuda") and wp.get_cuda_device_count() == 0:
        raise WarpUnavailableError(f"Warp device {device!r} requested but Warp finds no CUDA device "
                                   f"(devices: {names}); use device 'cpu'")
    try:
        return wp.get_device(device)
    except (RuntimeError, ValueError) as error:
        raise WarpUnavailableError(f"no Warp device {device!r} (devices: {names})") from error


def default_device() -> str:
    """"cuda" when Warp sees a CUDA device, else "cpu"."""
    _require_warp()
    wp.init()
    return "cuda" if wp.get_cuda_device_count() > 0 else "cpu"


def put_model(model: mujoco.MjModel, name: str) -> Any:
    """``mjw.put_model`` with MuJoCo Warp's refusal turned into an error naming the embodiment and feature."""
    _require_warp()
    try:
        return mjw.put_model(model)
    except (NotImplementedError, ValueError) as error:
        raise WarpUnsupportedError(
            f"{name}: MuJoCo Warp {mjw.__version__} cannot run this model: {error} "
            "Use the C backend (--physics mujoco) for this embodiment."
        ) from error


if wp is not None:

    @wp.kernel
    def _scatter_rows(count: wp.array(dtype=int), rows: wp.array(dtype=int), src: wp.array2d(dtype=float),
                      dst: wp.array2d(dtype=float)):
        """dst[rows[i], j] = src[i, j] for i < count[0]."""
        i, j = wp.tid()
        if i < count[0]:
            dst[rows[i], j] = src[i, j]

    @wp.kernel
    def _put_marked(marked: wp.array(dtype=bool), src: wp.array2d(dtype=float), dst: wp.array2d(dtype=float)):
        """dst[w, j] = src[w, j] for the worlds w that are marked."""
        w, j = wp.tid()
        if marked[w]:
            dst[w, j] = src[w, j]

    @wp.kernel
    def _keep_unmarked(marked: wp.array(dtype=bool), saved: wp.array2d(dtype=float), dst: wp.array2d(dtype=float)):
        """dst[w, j] = saved[w, j] for the worlds w that are not marked."""
        w, j = wp.tid()
        if not marked[w]:
            dst[w, j] = saved[w, j]


def _quaternion_addresses(model: mujoco.MjModel) -> list[int]:
    """qpos addresses of the model's quaternions: a free joint's orientation, a ball joint."""
    adr = []
    for joint in range(model.njnt):
        if model.jnt_type[joint] == mujoco.mjtJoint.mjJNT_FREE:
            adr.append(int(model.jnt_qposadr[joint]) + 3)
        elif model.jnt_type[joint] == mujoco.mjtJoint.mjJNT_BALL:
            adr.append(int(model.jnt_qposadr[joint]))
    return adr


@dataclass(frozen=True)
class WarpTensors:
    """Torch views (no copy) of the device arrays; float32, on the Warp device, live until ``close``."""

    qpos: Any
    qvel: Any
    sensordata: Any
    ctrl: Any
    #: Per-world int32 overflow bits (``mjw.OverflowType``), kept until the world is reset.
    overflow: Any


class _Replay:
    """A fixed sequence of Warp launches: run as Python on its first call, then captured once and replayed.

    Capture (a CUDA graph, or Warp's CPU graph) removes the per-launch Python cost: MuJoCo Warp issues
    hundreds of launches per physics step. The first call runs plainly so every kernel is compiled
    before the capture records them.
    """

    def __init__(self, device: Any, launches: Callable[[], None], capture: bool) -> None:
        self._device, self._launches, self._capture = device, launches, capture
        self._graph = None
        self._ran = False

    def __call__(self) -> None:
        if self._graph is not None:
            wp.capture_launch(self._graph)
        elif self._capture and self._ran:
            with wp.ScopedCapture(device=self._device) as capture:
                self._launches()
            self._graph = capture.graph
            wp.capture_launch(self._graph)
        else:
            self._launches()
            self._ran = True


class _HostView:
    """A device array read to the host at most once per physics update, as float64.

    ``fill`` (if given) writes the device array first, on the first read after an update.
    """

    def __init__(self, array: Any, fill: Callable[[], None] | None = None) -> None:
        self._array = array
        self._fill = fill
        cuda = array.device.is_cuda
        self._host = wp.empty(array.shape, dtype=array.dtype, device="cpu", pinned=True) if cuda else array
        self._value: np.ndarray | None = None

    def invalidate(self) -> None:
        self._value = None

    def get(self) -> np.ndarray:
        if self._value is None:
            if self._fill is not None:
                self._fill()
            if self._host is not self._array:
                wp.copy(self._host, self._array)  # device -> pinned host, asynchronous on the device's stream
                wp.synchronize_device(self._array.device)
            self._value = self._host.numpy().astype(np.float64)
        return self._value


class WarpPhysics:
    """``num_envs`` worlds of ``model`` stepped by MuJoCo Warp on ``device`` (see the module docstring).

    Args:
        model: the compiled model (the embodiment's, with its body sensor block).
        num_envs: number of worlds.
        frame_skip: physics steps per :meth:`step`.
        device: Warp device, ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.
        name: the embodiment's name, for error messages.
        njmax: constraint rows allocated per world (an overflow raises an error naming this).
        nconmax: contacts allocated per world (``None``: MuJoCo Warp's default for the model).
        capture: replay the launches of a step, a reset and a state read from captured graphs
            (CUDA graphs, or Warp's CPU graphs) instead of issuing them from Python each time.
    """

    def __init__(self, model: mujoco.MjModel, num_envs: int, frame_skip: int, device: str = "cpu",
                 name: str = "model", njmax: int = DEFAULT_NJMAX, nconmax: int | None = None,
                 capture: bool = True) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if frame_skip < 1:
            raise ValueError(f"frame_skip must be >= 1, got {frame_skip}")
        self.device = resolve_device(device)
        self.model = model
        self.name = name
        self.num_envs = num_envs
        self.frame_skip = frame_skip
        self.nthread = 0  # no host threads: the Warp device runs the worlds
        self._njmax = njmax
        self._closed = False
        m, nstate = model, mujoco.mj_stateSize(model, STATE_SPEC)
        host = mujoco.MjData(m)
        mujoco.mj_forward(m, host)
        with wp.ScopedDevice(self.device):
            self._m = put_model(m, name)
            self._d = mjw.put_data(m, host, nworld=num_envs, njmax=njmax, nconmax=nconmax)
            self._state = wp.zeros((num_envs, nstate), dtype=float)
            self._saved_sensors = wp.zeros_like(self._d.sensordata)
            self._marked = wp.zeros(num_envs, dtype=bool)  # the rows of this set_rows call
            self._pending = wp.zeros(num_envs, dtype=bool)  # the rows set since the last step, not yet evaluated
            self._count = wp.zeros(1, dtype=int)
            self._rows = wp.zeros(num_envs, dtype=int)
            self._new_qpos = wp.zeros((num_envs, m.nq), dtype=float)
            self._new_qvel = wp.zeros((num_envs, m.nv), dtype=float)
        self._step = _Replay(self.device, self._step_launches, capture)
        self._reset = _Replay(self.device, self._reset_launches, capture)
        self._reset_masked = _Replay(self.device, self._reset_masked_launches, capture)
        # The device-side path (set_rows_masked, forward_pending, step_device) writes these through torch.
        self._torch_device = torch.device(wp.device_to_torch(self.device))
        self._marked_t, self._pending_t = wp.to_torch(self._marked), wp.to_torch(self._pending)
        self._new_qpos_t, self._new_qvel_t = wp.to_torch(self._new_qpos), wp.to_torch(self._new_qvel)
        self._masked_pending = False  # set_rows_masked rows flagged in _pending since the last step
        self._quat_adr = _quaternion_addresses(m)
        self._unit_quat = torch.tensor([1.0, 0.0, 0.0, 0.0], device=self._torch_device)
        self._torch_streams: dict[int, Any] = {}
        self._forward = _Replay(self.device, self._forward_launches, capture)
        self._pending_rows = np.zeros(num_envs, dtype=bool)
        self._get_state = _Replay(self.device, self._state_launches, capture)
        self._views = {key: _HostView(array) for key, array in (
            ("qpos", self._d.qpos), ("qvel", self._d.qvel), ("sensordata", self._d.sensordata),
            ("overflow", self._d.overflow))}
        self._views["state"] = _HostView(self._state, self._get_state)

    # ----------------------------------------------------------------- views
    def _view(self, key: str) -> np.ndarray:
        if self._closed:
            raise RuntimeError("physics read after close()")
        with wp.ScopedDevice(self.device):
            return self._views[key].get()

    @property
    def qpos(self) -> np.ndarray:
        """Generalised positions (N, nq) of the current states."""
        return self._view("qpos")

    @property
    def qvel(self) -> np.ndarray:
        """Generalised velocities (N, nv) of the current states."""
        return self._view("qvel")

    @property
    def sensordata(self) -> np.ndarray:
        """Sensor values (N, nsensordata), timed as after ``mj_step`` (see ``grove_rl.envs.physics``).

        Rows put by :meth:`set_rows` since the last :meth:`step` are forward-evaluated here, on the
        first read (a step would evaluate them itself, so resets that nobody reads cost no forward).
        """
        if not self._closed:
            self.forward_pending()
        return self._view("sensordata")

    @property
    def physics_state(self) -> np.ndarray:
        """MuJoCo ``mjSTATE_FULLPHYSICS`` state rows (N, nstate), ``mj_getState``'s layout."""
        return self._view("state")

    def tensors(self) -> WarpTensors:
        """Torch views of qpos, qvel, sensordata and ctrl on the device (no copy; float32)."""
        if self._closed:
            raise RuntimeError("physics read after close()")
        d = self._d
        return WarpTensors(*(wp.to_torch(a) for a in (d.qpos, d.qvel, d.sensordata, d.ctrl, d.overflow)))

    def _updated(self) -> None:
        for view in self._views.values():
            view.invalidate()

    # ----------------------------------------------------------------- the launch sequences
    def _step_launches(self) -> None:
        for _ in range(self.frame_skip):
            mjw.step(self._m, self._d)

    def _reset_launches(self) -> None:
        d = self._d
        mjw.reset_data(self._m, d, reset=self._marked)
        for new, current in ((self._new_qpos, d.qpos), (self._new_qvel, d.qvel)):
            wp.launch(_scatter_rows, dim=new.shape, inputs=[self._count, self._rows, new, current])

    def _reset_masked_launches(self) -> None:
        d = self._d
        mjw.reset_data(self._m, d, reset=self._marked)
        for new, current in ((self._new_qpos, d.qpos), (self._new_qvel, d.qvel)):
            wp.launch(_put_marked, dim=new.shape, inputs=[self._marked, new, current])

    def _forward_launches(self) -> None:
        d = self._d
        wp.copy(self._saved_sensors, d.sensordata)
        mjw.forward(self._m, d)
        wp.launch(_keep_unmarked, dim=d.sensordata.shape, inputs=[self._pending, self._saved_sensors, d.sensordata])

    def _state_launches(self) -> None:
        mjw.get_state(self._m, self._d, self._state, int(STATE_SPEC))

    # ----------------------------------------------------------------- the interface
    def step(self, ctrl: np.ndarray) -> None:
        """Hold controls ``ctrl`` (N, nu) for ``frame_skip`` physics steps in every world."""
        if self._closed:
            raise RuntimeError("physics stepped after close()")
        ctrl = np.asarray(ctrl)
        if ctrl.shape != (self.num_envs, self.model.nu):
            raise ValueError(f"ctrl must have shape {(self.num_envs, self.model.nu)}, got {ctrl.shape}")
        with wp.ScopedDevice(self.device):
            self._d.ctrl.assign(ctrl.astype(np.float32))
        self._advance()
        self.raise_on_overflow(self._view("overflow"))

    def step_device(self) -> None:
        """Hold the controls in ``tensors().ctrl`` for ``frame_skip`` physics steps: no host copy, no sync.

        For a device-resident loop. Overflow is not checked here: its flags stay in
        ``tensors().overflow`` until the world is reset (:meth:`raise_on_overflow` reports them).
        """
        if self._closed:
            raise RuntimeError("physics stepped after close()")
        self._advance()

    def _advance(self) -> None:
        """The captured step on the controls in the device array; every pending row is evaluated by it."""
        with wp.ScopedDevice(self.device), self._after_torch():
            self._step()
        if self._masked_pending:
            self._pending_t.zero_()
            self._masked_pending = False
        self._pending_rows[:] = False  # the step's own forward evaluated them
        self._updated()

    def raise_on_overflow(self, flags: np.ndarray) -> None:
        """Raise an error naming the worlds whose overflow ``flags`` (N,) are set, if any; else nothing."""
        flags = np.asarray(flags)
        if flags.any():
            worlds = np.flatnonzero(flags)
            kinds = mjw.OverflowType(int(np.bitwise_or.reduce(flags[worlds].astype(np.int64))))
            raise RuntimeError(
                f"{self.name}: MuJoCo Warp ran out of room ({kinds!r}) in {worlds.size} of {self.num_envs} worlds "
                f"(first {worlds[:5].tolist()}); constraints or contacts were dropped. Raise njmax (now "
                f"{self._njmax}) or nconmax of WarpPhysics."
            )

    def set_rows(self, rows: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Put rows ``rows`` (k,) in states ``qpos`` (k, nq), ``qvel`` (k, nv), everything else reset.

        Their sensors are forward-evaluated on the next read of :attr:`sensordata` (lazily; see there).
        """
        if self._closed:
            raise RuntimeError("physics used after close()")
        m, k = self.model, len(rows)
        rows = np.asarray(rows, dtype=np.int32)
        qpos = np.array(qpos, dtype=np.float64).reshape(k, m.nq)  # a copy: normalised in place below
        for row in qpos:
            mujoco.mj_normalizeQuat(m, row)
        qvel = np.asarray(qvel, dtype=np.float64).reshape(k, m.nv)
        marked = np.zeros(self.num_envs, dtype=bool)
        marked[rows] = True
        with wp.ScopedDevice(self.device):
            self._marked.assign(marked)
            self._count.assign(np.array([k], dtype=np.int32))
            self._rows[:k].assign(rows)
            self._new_qpos[:k].assign(qpos.astype(np.float32))
            self._new_qvel[:k].assign(qvel.astype(np.float32))
            self._reset()
        self._pending_rows |= marked
        self._updated()

    def set_rows_masked(self, mask: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        """Device-side :meth:`set_rows`: the rows flagged in ``mask`` take states ``qpos``, ``qvel``, all else reset.

        ``mask`` (N,) bool, ``qpos`` (N, nq) and ``qvel`` (N, nv) float32 are torch tensors on the
        device (the entries of unflagged rows are ignored); quaternions are normalised as
        ``mj_normalizeQuat`` does. Nothing is copied to or waited for on the host. The rows'
        sensors are evaluated by :meth:`forward_pending`, a read of :attr:`sensordata` or the next step.
        """
        if self._closed:
            raise RuntimeError("physics used after close()")
        n, m = self.num_envs, self.model
        for label, tensor, shape, dtype in (("mask", mask, (n,), torch.bool), ("qpos", qpos, (n, m.nq), torch.float32),
                                            ("qvel", qvel, (n, m.nv), torch.float32)):
            if tuple(tensor.shape) != shape or tensor.dtype != dtype or tensor.device != self._torch_device:
                raise ValueError(f"set_rows_masked: {label} must be a {dtype} tensor of shape {shape} on "
                                 f"{self._torch_device}, got {tensor.dtype} {tuple(tensor.shape)} on {tensor.device}")
        self._marked_t.copy_(mask)
        self._new_qpos_t.copy_(qpos)
        self._new_qvel_t.copy_(qvel)
        for adr in self._quat_adr:  # mj_normalizeQuat: q / |q|, or the identity below mjMINVAL
            quat = self._new_qpos_t[:, adr : adr + 4]
            norm = torch.linalg.vector_norm(quat, dim=1, keepdim=True)
            quat.copy_(torch.where(norm < mujoco.mjMINVAL, self._unit_quat, quat / norm))
        self._pending_t |= mask
        with wp.ScopedDevice(self.device), self._after_torch():
            self._reset_masked()
        self._masked_pending = True
        self._updated()

    def forward_pending(self) -> None:
        """Forward-evaluate the rows put since the last step (their sensors then describe their states).

        The other rows' sensors are kept. Nothing runs when no row is pending; rows of
        :meth:`set_rows_masked` need no host sync (those of :meth:`set_rows` copy their flags over).
        """
        if self._closed:
            raise RuntimeError("physics used after close()")
        host_rows = self._pending_rows.any()
        if not (host_rows or self._masked_pending):
            return
        if host_rows:
            self._pending_t |= torch.from_numpy(self._pending_rows).to(self._torch_device)
        with wp.ScopedDevice(self.device), self._after_torch():
            self._forward()
        self._pending_t.zero_()
        self._pending_rows[:] = False
        self._masked_pending = False
        self._views["sensordata"].invalidate()

    @contextmanager
    def _after_torch(self) -> Iterator[None]:
        """Order the enclosed Warp launches after torch's queued work and torch's later work after them.

        CUDA: Warp's stream waits for torch's current stream on entry and torch's for Warp's on exit
        (GPU-side events, no host sync). CPU: nothing to do, both run in issue order.
        """
        if not self.device.is_cuda:
            yield
            return
        current = torch.cuda.current_stream(self._torch_device)
        if current.cuda_stream not in self._torch_streams:
            self._torch_streams[current.cuda_stream] = wp.stream_from_torch(current)
        torch_stream, warp_stream = self._torch_streams[current.cuda_stream], wp.get_stream(self.device)
        if torch_stream.cuda_stream == warp_stream.cuda_stream:
            yield
            return
        warp_stream.wait_stream(torch_stream)
        yield
        torch_stream.wait_stream(warp_stream)

    def close(self) -> None:
        """Release the device arrays and the captured graphs; later use raises."""
        if not self._closed:
            self._closed = True
            self._step = self._reset = self._reset_masked = self._forward = self._get_state = None
            self._views = {}
            self._m = self._d = None
