"""Canonical poses: the one pose format every stage after the loaders reads (docs/formats.md).

A canonical pose is a set of SMPL-X body parameters in axis-angle:
``root_orient (3)``, ``body_pose (21, 3)``, ``hand_pose (30, 3)`` (zeros when the source has
no hands), ``transl (3)``, ``betas (10)``, in a y-up world in metres, with the heading removed
(the pelvis faces +z at yaw 0, its left at +x) and the feet on the ground (the lowest point of
the body surface at height 0). Each frame is canonicalised on its own: horizontal translation
is zero, so ``transl = (0, h, 0)``.

``root_height`` is the pelvis height above the ground, the scalar that the 73-D encoding
appends to the joint angles.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from pose2clip.formats.errors import PoseDataError
from pose2clip.skeleton import NUM_BETAS, NUM_BODY_JOINTS, NUM_HAND_JOINTS, rest_joints

# Rotation taking a z-up world (AMASS, MuJoCo) to our y-up world: z -> y, y -> -z.
Z_UP_TO_Y_UP = Rotation.from_euler("x", -90, degrees=True)

POSE_FIELDS: dict[str, tuple[int, ...]] = {
    "root_orient": (3,),
    "body_pose": (NUM_BODY_JOINTS, 3),
    "hand_pose": (NUM_HAND_JOINTS, 3),
    "transl": (3,),
    "betas": (NUM_BETAS,),
}
#: Largest magnitude a field may hold: far beyond any real motion (axis-angle in radians,
#: translation in metres, shape values in standard deviations), so only garbage is refused.
MAX_ABS_VALUE: dict[str, float] = {"root_orient": 1e3, "body_pose": 1e3, "hand_pose": 1e3, "transl": 1e5, "betas": 1e3}


@dataclass
class PoseSequence:
    """One motion sequence of T frames with its provenance.

    ``frame`` holds the index of each frame in the source file (it survives downsampling and
    de-duplication), ``fps`` the source's own frame rate.
    """

    root_orient: np.ndarray  # (T, 3)
    body_pose: np.ndarray  # (T, 21, 3)
    transl: np.ndarray  # (T, 3)
    source: str
    sequence: str
    fps: float
    hand_pose: np.ndarray | None = None  # (T, 30, 3)
    betas: np.ndarray | None = None  # (10,) or (T, 10)
    frame: np.ndarray | None = None  # (T,) int
    file: str = ""
    import_report: dict | None = None  # what a mocap loader found and checked (not stored in pose files)

    def __post_init__(self) -> None:
        t = len(self.root_orient)
        if self.hand_pose is None:
            self.hand_pose = np.zeros((t, NUM_HAND_JOINTS, 3), np.float32)
        if self.betas is None:
            self.betas = np.zeros((t, NUM_BETAS), np.float32)
        betas = np.asarray(self.betas, np.float32)
        if betas.ndim == 1:
            betas = np.broadcast_to(_pad_betas(betas), (t, NUM_BETAS)).copy()
        else:
            betas = np.stack([_pad_betas(b) for b in betas]) if betas.shape[1] != NUM_BETAS else betas
        self.betas = betas
        if self.frame is None:
            self.frame = np.arange(t, dtype=np.int64)
        for name in ("root_orient", "body_pose", "transl", "hand_pose"):
            setattr(self, name, np.asarray(getattr(self, name), np.float32))
        self.frame = np.asarray(self.frame, np.int64)

    def __len__(self) -> int:
        return len(self.root_orient)

    def arrays(self) -> dict[str, np.ndarray]:
        """The pose arrays by field name (see POSE_FIELDS), plus ``frame``."""
        return {name: getattr(self, name) for name in POSE_FIELDS} | {"frame": self.frame}

    def take(self, index: np.ndarray) -> "PoseSequence":
        """A new sequence with only the frames at ``index`` (an int array or boolean mask)."""
        return replace(self, **{k: v[index] for k, v in self.arrays().items()})

    def validate(self) -> None:
        """Check shapes and finiteness; raise PoseDataError naming the file and field."""
        where = self.file or f"{self.source}/{self.sequence}"
        t = len(self)
        if t == 0:
            raise PoseDataError(where, "frames", "at least one frame", "an empty sequence")
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise PoseDataError(where, "fps", "a positive frame rate", repr(self.fps))
        for name, shape in POSE_FIELDS.items():
            value = getattr(self, name)
            if value.shape != (t, *shape):
                raise PoseDataError(where, name, f"shape {(t, *shape)}", f"shape {value.shape}")
            bad = ~np.isfinite(value.reshape(t, -1)).all(axis=1)
            if bad.any():
                raise PoseDataError(
                    where, name, "finite values",
                    f"NaN/Inf in frame {int(self.frame[np.argmax(bad)])} of sequence {self.sequence!r}"
                )
            big = (np.abs(value.reshape(t, -1)) > MAX_ABS_VALUE[name]).any(axis=1)
            if big.any():
                frame = int(np.argmax(big))
                raise PoseDataError(
                    where, name, f"values within +-{MAX_ABS_VALUE[name]:g}",
                    f"{np.abs(value[frame]).max():.3g} in frame {int(self.frame[frame])} of sequence {self.sequence!r}",
                )


def _pad_betas(betas: np.ndarray) -> np.ndarray:
    b = np.asarray(betas, np.float32).reshape(-1)[:NUM_BETAS]
    return np.pad(b, (0, NUM_BETAS - b.size))


@lru_cache(maxsize=1)
def _contact_body():
    """The open convex mannequin (704 surface points on 22 rigid hulls) used to find the ground."""
    from mannequin import Mannequin

    return Mannequin("convex", lod=2)


def surface_min_height(root_orient: np.ndarray, body_pose: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Lowest surface height (N,) of the neutral body posed at the origin (transl = 0)."""
    body = _contact_body()
    rest = body.rest_pose()
    out = np.empty(len(root_orient), np.float64)
    for start in range(0, len(root_orient), chunk):
        stop = min(start + chunk, len(root_orient))
        n = stop - start
        pose = {k: np.broadcast_to(v, (n, *v.shape)) for k, v in rest.items() if k != "shape"}
        pose["pelvis_rotation"] = np.asarray(root_orient[start:stop], np.float32)
        pose["body_pose"] = np.asarray(body_pose[start:stop], np.float32)
        out[start:stop] = body.vertices(pose)[..., 1].min(axis=1)
    return out


def canonicalize(seq: PoseSequence, up: str = "y") -> PoseSequence:
    """Turn a loaded sequence into canonical form, frame by frame.

    Args:
        seq: poses in the source's world; ``up`` names its vertical axis ("y" or "z").

    Returns:
        A new sequence in y-up, heading removed, feet on the ground, ``transl = (0, h, 0)``.
    """
    rot = Rotation.from_rotvec(seq.root_orient.astype(np.float64))
    if up == "z":
        rot = Z_UP_TO_Y_UP * rot
    elif up != "y":
        raise ValueError(f"up must be 'y' or 'z', got {up!r}")
    forward = rot.apply([0.0, 0.0, 1.0])
    yaw = np.arctan2(forward[:, 0], forward[:, 2])
    rot = Rotation.from_euler("y", -yaw[:, None]) * rot
    root_orient = rot.as_rotvec().astype(np.float32)
    ground = surface_min_height(root_orient, seq.body_pose)
    transl = np.zeros((len(seq), 3), np.float32)
    transl[:, 1] = -ground
    return replace(seq, root_orient=root_orient, transl=transl)


def root_height(transl: np.ndarray) -> np.ndarray:
    """Pelvis height above the ground (N,) of canonical poses.

    The ground is found on the neutral body, whose pelvis sits at ``rest[0] + transl``.
    """
    return (np.asarray(transl)[:, 1] + rest_joints()[0, 1]).astype(np.float32)
