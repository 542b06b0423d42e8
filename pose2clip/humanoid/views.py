"""The simulator views of humanoid15: MuJoCo's free camera placed as the render rig's five views.

The evaluation's sim methods (:mod:`pose2clip.eval.methods.sim`) and grove_rl's render reward
(``RenderClipReward``) look at the humanoid from here: the rig's distance and target height,
orbiting the body by the rig's five yaws, the front facing the humanoid (which faces +x).
"""

from __future__ import annotations

import numpy as np

from pose2clip.render import rig

FRONT_AZIMUTH_DEG = 180.0  # humanoid15 faces +x; MuJoCo's free camera at azimuth 180 looks along -x
LOOKAT = np.array([0.0, 0.0, rig.CAMERA_TARGET[1]])  # the rig's target: on the vertical axis, 0.95 m up


def view_azimuths() -> np.ndarray:
    """Free-camera azimuth (degrees) of each rig view: turning the body by +yaw is orbiting the camera by -yaw."""
    return FRONT_AZIMUTH_DEG - np.asarray(rig.VIEW_YAWS_DEG)


def project_points(points: np.ndarray, azimuth_deg: float, fovy_deg: float, image_size: int,
                   lookat: np.ndarray = LOOKAT, distance: float = rig.CAMERA_DISTANCE,
                   elevation_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (..., 2) (x right, y down, pixel centres at +0.5) and depths (...) of world points (..., 3).

    MuJoCo's free camera: forward ``(cos e cos a, cos e sin a, sin e)``, up ``(-sin e cos a,
    -sin e sin a, cos e)``, placed at ``lookat - distance * forward``; a square image whose
    vertical field of view is ``fovy_deg``.
    """
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    forward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    up = np.array([-np.sin(e) * np.cos(a), -np.sin(e) * np.sin(a), np.cos(e)])
    right = np.cross(forward, up)
    rel = np.asarray(points, np.float64) - (np.asarray(lookat, np.float64) - distance * forward)
    depth = rel @ forward
    focal = 0.5 * image_size / np.tan(np.radians(fovy_deg) / 2)
    xy = np.stack([0.5 * image_size + focal * (rel @ right) / depth, 0.5 * image_size - focal * (rel @ up) / depth], -1)
    return xy, depth


__all__ = ["FRONT_AZIMUTH_DEG", "LOOKAT", "project_points", "view_azimuths"]
