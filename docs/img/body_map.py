"""Make docs/img/body_map.png and print the body map's round-trip errors (docs/grove_rl.md).

The picture: one frame of the shipped CMU take as Pose2CLIP's training renders show it (the
mannequin, front view of the five-view rig) beside grove_rl's humanoid15 posed by
``grove_rl.envs.humanoid15.canonical_to_qpos`` (the body map ``pose2clip.humanoid.body_map``; MuJoCo's
renderer, the same camera distance, height and field of view, looking at the humanoid's front). The printout: per body, the angle between
the SMPL rotation and what the simulated humanoid shows (canonical pose -> qpos -> MuJoCo ->
BodyState), on the CMU take and on random poses within the generator's joint limits.

Run from the repository root (headless: OSMesa)::

    .venv/bin/python docs/img/body_map.py [--frame N] [--out docs/img/body_map.png]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
os.environ.setdefault("MUJOCO_GL", "osmesa")

from pose2clip.gl import prepare_gl  # noqa: E402  (before any GL library loads)

prepare_gl()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image, ImageDraw  # noqa: E402

from grove_rl.envs.humanoid15 import body_state_rotations, canonical_to_qpos  # noqa: E402
from grove_rl.factory import make_vector_env  # noqa: E402
from pose2clip.formats.canonical import PoseSequence  # noqa: E402
from pose2clip.formats.posefile import load_pose_file  # noqa: E402
from pose2clip.humanoid.body import HUMANOID15_BODIES  # noqa: E402
from pose2clip.humanoid.body_map import humanoid15_model  # noqa: E402
from pose2clip.model.encodings import pose_rotations  # noqa: E402
from pose2clip.render import rig  # noqa: E402
from pose2clip.render.views import RenderSpec, ViewRenderer  # noqa: E402
from pose2clip.rotations import rotation_angle  # noqa: E402
from pose2clip.testing.generator import random_poses  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CMU = ROOT / "datasets" / "sample" / "cmu_test.npz"
DEFAULT_FRAME = 22  # the left hand at the face: asymmetric, so left and right can be told apart


def print_errors(poses: PoseSequence, label: str) -> None:
    """Per-body angle (degrees) between the SMPL rotation and the simulated one, and the clipping."""
    fit = canonical_to_qpos(poses)
    env = make_vector_env("humanoid15", len(poses))
    for row, q in enumerate(fit.qpos):
        env.set_state(row, q)
    shown = body_state_rotations(env.body_state()).numpy()
    error = np.degrees(rotation_angle(np.swapaxes(shown, -1, -2) @ pose_rotations(poses, "amp15", "cpu").numpy()))
    clipped = fit.was_clipped
    print(f"{label}: {len(poses)} poses, any joint clipped in {clipped.any(1).mean():.1%}; "
          f"clipped by at most {np.degrees(fit.clipped.max()):.1f} deg")
    print(f"{'body':16s} {'mean':>6s} {'p95':>6s} {'max':>6s} {'max unclipped':>14s} {'clipped':>8s}")
    for b, body in enumerate(HUMANOID15_BODIES):
        free = error[~clipped[:, b], b]
        worst_free = f"{free.max():.2g}" if len(free) else "-"
        print(f"{body:16s} {error[:, b].mean():6.2f} {np.percentile(error[:, b], 95):6.2f} {error[:, b].max():6.2f} "
              f"{worst_free:>14s} {clipped[:, b].mean():8.1%}")


def humanoid_image(qpos: np.ndarray, size: int) -> np.ndarray:
    """humanoid15 at ``qpos`` from the front, framed like the rig's front view."""
    model = humanoid15_model()
    model.vis.global_.fovy = float(np.degrees(rig.YFOV))
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    camera = mujoco.MjvCamera()
    camera.lookat[:] = (0.0, 0.0, rig.CAMERA_TARGET[1])
    camera.distance, camera.azimuth, camera.elevation = rig.CAMERA_DISTANCE, 180.0, 0.0  # from +x, level
    with mujoco.Renderer(model, size, size) as renderer:
        renderer.update_scene(data, camera)
        return renderer.render()


def main() -> None:
    """Print the errors and write the picture."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frame", type=int, default=DEFAULT_FRAME, help="frame of the CMU take to show")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "body_map.png", help="PNG to write")
    args = parser.parse_args()
    [take] = load_pose_file(CMU)
    print_errors(take, "CMU take")
    print_errors(random_poses(1000, seed=0), "random poses within the joint limits")

    pose = take.take(np.array([args.frame]))
    renderer = ViewRenderer(RenderSpec())
    mannequin = renderer.render(pose.arrays())[0, 0]
    renderer.close()
    humanoid = humanoid_image(canonical_to_qpos(pose).qpos[0], mannequin.shape[0])
    size, strip = mannequin.shape[0], 16
    canvas = Image.new("RGB", (2 * size, size + strip), "white")
    canvas.paste(Image.fromarray(mannequin), (0, 0))
    canvas.paste(Image.fromarray(humanoid), (size, 0))
    draw = ImageDraw.Draw(canvas)
    draw.text((4, size + 2), f"SMPL pose (CMU frame {args.frame})", fill="black")
    draw.text((size + 4, size + 2), "humanoid15 (pose2clip.humanoid body map)", fill="black")
    canvas.save(args.out, optimize=True)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.0f} KB)")


if __name__ == "__main__":
    main()
