"""What an embodiment is: a MuJoCo model, the bodies it reports, and its episode rules.

The batched environment is generic; everything specific to a robot lives in an
:class:`Embodiment`: its MJCF file, the bodies exposed to reward functions (in a fixed
order), the control period, how actions map to actuator controls, the reset distribution,
the observation and the fall test.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np

#: Values per body in the sensor block appended to every model: pos 3, quat 4, lin vel 3, ang vel 3.
SENSOR_WIDTH = 13

#: The block's sensors, in block order, and the values each gives per body.
_BODY_SENSORS = (
    (mujoco.mjtSensor.mjSENS_FRAMEPOS, 3),
    (mujoco.mjtSensor.mjSENS_FRAMEQUAT, 4),
    (mujoco.mjtSensor.mjSENS_FRAMELINVEL, 3),
    (mujoco.mjtSensor.mjSENS_FRAMEANGVEL, 3),
)
#: Where each sensor's run starts in the block, in values per body.
_FIELD_OFFSETS = tuple(sum(width for _, width in _BODY_SENSORS[:i]) for i in range(len(_BODY_SENSORS)))


def _sensor_name(body: str, sensor_type: mujoco.mjtSensor) -> str:
    return f"grove_{body}_{int(sensor_type)}"


class BodyArrays:
    """Numpy views (N, B, ...) of the per-body state of N environments (world frame; see ``body_state``).

    Fields ``pos`` (N, B, 3), ``quat`` (N, B, 4), ``lin_vel`` (N, B, 3), ``ang_vel`` (N, B, 3) are
    views of the sensor block of :meth:`Embodiment.build_model` starting at ``address``.
    ``sensordata`` (a callable returning the (N, nsensordata) array) is called on the first
    use of a field, so an observation or fall test that never looks at the bodies never makes
    the physics evaluate them (the body sensors of freshly reset rows are computed on demand);
    each field's view is made when it is read.
    """

    def __init__(self, sensordata: Callable[[], np.ndarray], address: int, nbody: int) -> None:
        self._sensordata, self._address, self._nbody = sensordata, address, nbody
        self._read: np.ndarray | None = None

    @staticmethod
    def from_sensordata(sensordata: np.ndarray, address: int, nbody: int) -> BodyArrays:
        """The body arrays of an (N, nsensordata) sensor array at hand."""
        return BodyArrays(lambda: sensordata, address, nbody)

    def _data(self) -> np.ndarray:
        """The sensor array, read on the first call."""
        if self._read is None:
            self._read = self._sensordata()
        return self._read

    def _field(self, which: int) -> np.ndarray:
        """The view (N, B, width) of sensor ``which`` of the block (in ``_BODY_SENSORS`` order)."""
        data, nbody = self._data(), self._nbody
        start = self._address + _FIELD_OFFSETS[which] * nbody
        width = _BODY_SENSORS[which][1]
        return data[:, start : start + width * nbody].reshape(len(data), nbody, width)

    def astype(self, dtype: type) -> BodyArrays:
        """These body arrays copied to ``dtype`` in one pass over the (numpy) sensor block: the
        caller's to keep, not views of the physics' buffers; its fields are views of the copy."""
        start = self._address
        block = self._data()[:, start : start + SENSOR_WIDTH * self._nbody].astype(dtype)
        return BodyArrays.from_sensordata(block, 0, self._nbody)

    @property
    def pos(self) -> np.ndarray:
        """Body frame origins (N, B, 3)."""
        return self._field(0)

    @property
    def quat(self) -> np.ndarray:
        """Body frame orientations (N, B, 4), (w, x, y, z)."""
        return self._field(1)

    @property
    def lin_vel(self) -> np.ndarray:
        """Linear velocities of the body frame origins (N, B, 3)."""
        return self._field(2)

    @property
    def ang_vel(self) -> np.ndarray:
        """Angular velocities of the bodies (N, B, 3)."""
        return self._field(3)


ObserveFn = Callable[[np.ndarray, np.ndarray, BodyArrays], np.ndarray]
FallenFn = Callable[[np.ndarray, BodyArrays], np.ndarray]


@dataclass(frozen=True)
class Embodiment:
    """A robot in MuJoCo and its episode rules.

    Attributes:
        name: registry key, e.g. ``"ant"``.
        model_path: the MJCF file.
        body_names: bodies reported to reward functions, in this order.
        frame_skip: physics steps per environment step.
        observe: ``(qpos (N,nq), qvel (N,nv), bodies) -> obs (N, obs_dim)``.
        is_fallen: ``(qpos, bodies) -> bool (N,)``; a fallen episode terminates.
        default_task: name of the expert task used when none is given.
        policy_widths: hidden widths of the policy and value MLPs.
        learning_rate: PPO's initial learning rate for this embodiment.
        reset_qpos_noise: half-width of the uniform noise added to hinge and slide joint
            positions at reset (a free root keeps its initial position and orientation).
        reset_qvel_noise: standard deviation of the Gaussian velocities at reset.
        init_qpos: joint positions at reset (``None``: the model's ``qpos0``).
        action_offset, action_scale: ``ctrl = offset + scale * action`` for actions in [-1, 1]
            (``None``: the centre and half-width of each actuator's control range).
        rename_bodies: names given to unnamed bodies of a third-party MJCF, by body id.
        camera_distance: distance (m) of the video camera that tracks the first body.
        episode_steps: the episode length, steps before truncation: the default of every
            environment, training run, rendered rollout and description of this embodiment,
            and the length the expert tasks' return references are scaled to.
        body_map: the pose2clip body map that reads this embodiment's states as poses
            (``"humanoid15"``: :mod:`pose2clip.humanoid.body_map`, for ``body_names`` equal to
            humanoid15's and its MJCF's joints), so that Pose2CLIP rewards, goal poses and
            rollout poses can use it; None: Pose2CLIP cannot read it.
    """

    name: str
    model_path: Path
    body_names: tuple[str, ...]
    frame_skip: int
    observe: ObserveFn
    is_fallen: FallenFn
    default_task: str
    policy_widths: tuple[int, ...]
    learning_rate: float
    reset_qpos_noise: float = 0.01
    reset_qvel_noise: float = 0.01
    init_qpos: tuple[float, ...] | None = None
    action_offset: tuple[float, ...] | None = None
    action_scale: tuple[float, ...] | float | None = None
    rename_bodies: dict[int, str] = field(default_factory=dict)
    camera_distance: float = 3.0
    episode_steps: int = 300
    body_map: str | None = None

    @property
    def reads_pose2clip(self) -> bool:
        """Whether Pose2CLIP can read this embodiment's states (it names a ``body_map``)."""
        return self.body_map is not None

    def build_model(self) -> tuple[mujoco.MjModel, int]:
        """Compile the model with a body-state sensor block appended.

        Returns the model and the address in ``sensordata`` where the block starts; the block
        holds the framepos of every body in ``body_names`` order, then their framequat,
        framelinvel and frameangvel (each field one contiguous run per environment, so a field
        is copied in one pass; :meth:`BodyArrays.from_sensordata` reads it).
        """
        if not self.model_path.is_file():
            raise FileNotFoundError(f"{self.name}: MJCF model not found at {self.model_path}")
        spec = mujoco.MjSpec.from_file(str(self.model_path))
        for body_id, new_name in self.rename_bodies.items():
            spec.bodies[body_id].name = new_name
        present = {body.name for body in spec.bodies}
        missing = [name for name in self.body_names if name not in present]
        if missing:
            raise ValueError(f"{self.model_path}: bodies {missing} not in the model (has {sorted(present)})")
        before = spec.compile().nsensordata
        for sensor_type, _ in _BODY_SENSORS:
            for name in self.body_names:
                spec.add_sensor(
                    name=_sensor_name(name, sensor_type),
                    type=sensor_type,
                    objtype=mujoco.mjtObj.mjOBJ_XBODY,  # the body frame, not its inertial frame
                    objname=name,
                )
        model = spec.compile()
        if model.nsensordata - before != SENSOR_WIDTH * len(self.body_names):
            raise RuntimeError(f"{self.name}: unexpected sensor block size {model.nsensordata - before}")
        return model, before

    def sensor_address(self, model: mujoco.MjModel) -> int:
        """Where the body sensor block of a model from :meth:`build_model` starts in ``sensordata``."""
        name = _sensor_name(self.body_names[0], _BODY_SENSORS[0][0])
        try:
            return int(model.sensor(name).adr[0])
        except KeyError:
            raise ValueError(f"{self.name}: the model has no body sensor {name!r}; "
                             "build it with build_model()") from None

    def reset_pose(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
        """The reset configuration (nq,) float64 (``init_qpos`` or the model's ``qpos0``) and the mask (nq,) of
        the qpos entries that get ``reset_qpos_noise``: hinge and slide joints (a free root keeps its pose)."""
        if self.init_qpos is None:
            qpos = model.qpos0.copy()
        else:
            qpos = np.asarray(self.init_qpos, dtype=np.float64)
            if qpos.shape != (model.nq,):
                raise ValueError(f"{self.name}: init_qpos has {qpos.shape[0]} values, model nq is {model.nq}")
        mask = np.zeros(model.nq, dtype=bool)
        hinge_or_slide = np.isin(model.jnt_type, [int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)])
        mask[model.jnt_qposadr[hinge_or_slide]] = True  # numpy ints never equal pybind11 enum members: compare ints
        return qpos, mask

    def control_map(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
        """Offset and scale (each (nu,)) mapping actions in [-1, 1] to actuator controls."""
        low, high = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
        offset = np.asarray(self.action_offset, dtype=np.float64) if self.action_offset is not None else (low + high) / 2
        if self.action_scale is None:
            scale = (high - low) / 2
        else:
            scale = np.broadcast_to(np.asarray(self.action_scale, dtype=np.float64), (model.nu,)).copy()
        if offset.shape != (model.nu,):
            raise ValueError(f"{self.name}: action_offset has {offset.shape[0]} values, the model has {model.nu} actuators")
        return offset, scale
