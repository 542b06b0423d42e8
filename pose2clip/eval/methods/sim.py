"""The simulator render of the evaluation: humanoid15 as MuJoCo shows it, five views.

Each canonical pose is fitted to humanoid15 by the body map
(:func:`pose2clip.humanoid.body_map.rotations_to_qpos`: its capsules, joint ranges and
clipping), placed with its lowest geom on the floor, and rendered by
:class:`pose2clip.render.mujoco_backend.MujocoSceneViews`: MuJoCo's own renderer with the
model's own lights, floor, field of view (MuJoCo's default 45 degrees) and look, a free camera
at the rig's distance, level with the rig's target height, orbiting the body by the rig's five
yaws (:mod:`pose2clip.humanoid.views`). That is what a simulator's default camera shows, the
"simulator render + CLIP" baseline of the GROVE paper.

:func:`pose2clip.humanoid.views.project_points` is that camera as a pinhole model (pixel
coordinates of world points), used to frame the figure (:meth:`SimRenders.figure_boxes`, for
the red-circle visual prompt) and to give the true 2-D joints of the renders
(:meth:`SimRenders.joints_2d`, for the realism probe).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping

import numpy as np

from pose2clip.humanoid.body import JOINT_BODIES
from pose2clip.humanoid.views import FRONT_AZIMUTH_DEG, LOOKAT, project_points, view_azimuths
from pose2clip.render import rig


def pose_digest(poses: Mapping[str, np.ndarray]) -> str:
    """A key of a pose batch's content (every field, its shape and float32 bytes), for caching renders."""
    h = hashlib.sha256()
    for name in sorted(poses):
        value = np.ascontiguousarray(np.asarray(poses[name], np.float32))
        h.update(f"{name}{value.shape}".encode())
        h.update(value.tobytes())
    return h.hexdigest()


class SimRenders:
    """Five-view MuJoCo renders of humanoid15 posed from canonical poses, cached per pose batch.

    Args:
        image_size: width and height of each view in pixels.
        platform: headless GL (``osmesa`` or ``egl``); selected before mujoco is imported.
        progress: show a progress bar while rendering.
    """

    def __init__(self, image_size: int = 224, platform: str = "osmesa", progress: bool = False) -> None:
        from pose2clip.render.mujoco_backend import MujocoSceneViews, select_mujoco_gl

        select_mujoco_gl(platform)
        import mujoco

        from pose2clip.humanoid.body_map import humanoid15_model

        self._mj = mujoco
        self.model = humanoid15_model()  # the body map's compiled model, read here, never changed
        self.data = mujoco.MjData(self.model)
        self.image_size, self.progress = image_size, progress
        self.fovy_deg = float(self.model.vis.global_.fovy)
        self._views = MujocoSceneViews(self.model, image_size, platform)
        self._figure_geoms = np.flatnonzero(self.model.geom_bodyid > 0)  # every geom but the world's floor
        self._cache: dict[str, dict[str, np.ndarray]] = {}

    def _posed(self, poses: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Images, figure boxes and 2-D joints of a pose batch (rendered once per batch)."""
        key = pose_digest(poses)
        if key in self._cache:
            return self._cache[key]
        from tqdm import tqdm

        from pose2clip.humanoid.body_map import rotations_to_qpos
        from pose2clip.model.encodings import pose_rotations

        mj, model, data = self._mj, self.model, self.data
        qpos = rotations_to_qpos(pose_rotations(poses, "amp15", "cpu").numpy()).qpos
        joint_ids = [model.body(b).id for b in JOINT_BODIES.values()]
        images, boxes, joints = [], [], []
        for q in tqdm(qpos, desc="simulator renders", unit="pose", disable=not self.progress, leave=False):
            data.qpos[:] = q
            mj.mj_kinematics(model, data)
            images.append(self._views.render(data, LOOKAT, FRONT_AZIMUTH_DEG))
            boxes.append(np.stack([self._figure_box(az) for az in view_azimuths()]))
            joints.append(np.stack([project_points(data.xpos[joint_ids], az, self.fovy_deg, self.image_size)[0]
                                    for az in view_azimuths()]))
        n, size = len(qpos), self.image_size
        out = {
            "images": np.stack(images) if n else np.zeros((0, len(rig.VIEW_YAWS_DEG), size, size, 3), np.uint8),
            "boxes": np.stack(boxes) if n else np.zeros((0, len(rig.VIEW_YAWS_DEG), 4)),
            "joints_2d": np.stack(joints) if n else np.zeros((0, len(rig.VIEW_YAWS_DEG), len(JOINT_BODIES), 2)),
        }
        self._cache = {key: out}  # one batch kept: the evaluation asks for one batch many times
        return out

    def _figure_box(self, azimuth_deg: float) -> np.ndarray:
        """Pixel box (x0, y0, x1, y1) holding every humanoid geom of the current state in one view."""
        model, data = self.model, self.data
        points, radii = [], []
        for g in self._figure_geoms:
            kind, size, pos, mat = model.geom_type[g], model.geom_size[g], data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3)
            if kind == self._mj.mjtGeom.mjGEOM_CAPSULE:
                axis = mat[:, 2] * size[1]
                points += [pos - axis, pos + axis]
                radii += [size[0], size[0]]
            elif kind == self._mj.mjtGeom.mjGEOM_SPHERE:
                points.append(pos)
                radii.append(size[0])
            else:  # boxes (the feet) and anything else: the corners of its bounding box
                corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * size[:3]
                points += list(pos + corners @ mat.T)
                radii += [0.0] * 8
        xy, depth = project_points(np.array(points), azimuth_deg, self.fovy_deg, self.image_size)
        focal = 0.5 * self.image_size / np.tan(np.radians(self.fovy_deg) / 2)
        r = focal * np.array(radii) / depth
        return np.array([(xy[:, 0] - r).min(), (xy[:, 1] - r).min(), (xy[:, 0] + r).max(), (xy[:, 1] + r).max()])

    def images(self, poses: Mapping[str, np.ndarray]) -> np.ndarray:
        """RGB renders (P, 5, H, W, 3) uint8 of canonical poses."""
        return self._posed(poses)["images"]

    def figure_boxes(self, poses: Mapping[str, np.ndarray]) -> np.ndarray:
        """Pixel boxes (P, 5, 4) ``x0, y0, x1, y1`` of the figure in each view (from the geoms, not the pixels)."""
        return self._posed(poses)["boxes"]

    def joints_2d(self, poses: Mapping[str, np.ndarray]) -> np.ndarray:
        """Pixel coordinates (P, 5, J, 2) of the joints of :data:`JOINT_BODIES` in each view."""
        return self._posed(poses)["joints_2d"]

    def forget(self) -> None:
        """Drop the cached renders (the benchmark times each method from cold)."""
        self._cache.clear()

    def close(self) -> None:
        """Free the GL context."""
        self._views.close()
