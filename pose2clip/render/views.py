"""One body plus one renderer: canonical pose batches in, five-view images out.

``RenderSpec`` names the body and renderer (picklable, so it can be sent to worker processes
and Ray actors); ``ViewRenderer`` builds them once and is reused for every pose.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Annotated, Literal

import numpy as np
from tyro.conf import arg

from pose2clip.checks import within
from pose2clip.clip.options import DEFAULT_INPUT_SIZE
from pose2clip.gl import SOFTWARE_GL
from pose2clip.render import rig
from pose2clip.render.bodies import BODY_NAMES, SMPLX_GENDERS, SMPLX_MODEL_TYPES, make_body

RENDERER_NAMES = ("pyrender", "mujoco")
MIN_IMAGE_SIZE, MAX_IMAGE_SIZE = 16, 4096  # pixels; OSMesa asserts on an empty framebuffer


@dataclass(frozen=True)
class RenderSpec:
    """What to render with: body, renderer backend, GL platform and image size."""

    body: Literal[BODY_NAMES] = "mannequin"
    """body mesh: the mannequin (no licensed files), or SMPL/SMPL-H/SMPL-X from --body-model-dir"""
    body_model_dir: str | None = None
    """folder holding smpl/, smplh/ or smplx/ model files (--body smplx)"""
    body_model_type: Literal[SMPLX_MODEL_TYPES] = "smplx"
    """model family of --body smplx"""
    body_gender: Literal[SMPLX_GENDERS] = "neutral"
    """body model gender of --body smplx"""
    renderer: Literal[RENDERER_NAMES] = "pyrender"
    """renderer backend"""
    gl_platform: Annotated[Literal[SOFTWARE_GL], arg(aliases=("--gl",))] = "osmesa"
    """OpenGL platform for offscreen rendering"""
    image_size: int | None = None
    """image width and height in pixels (None: the CLIP model's input size); CLIP gets another size resized
    to its input size on the device, pixel for pixel as its own transform resizes"""

    def __post_init__(self) -> None:
        if self.image_size is not None:
            within(self, "image_size", MIN_IMAGE_SIZE, MAX_IMAGE_SIZE)

    def sized(self, input_size: int | None = None) -> "RenderSpec":
        """This spec with an unset ``image_size`` set to the CLIP model's ``input_size`` (None: the default
        model's, ``DEFAULT_INPUT_SIZE``); a set one is kept."""
        if self.image_size is not None:
            return self
        return replace(self, image_size=DEFAULT_INPUT_SIZE if input_size is None else int(input_size))


class ViewRenderer:
    """A body and a renderer built once from a ``RenderSpec`` and reused for every pose."""

    def __init__(self, spec: RenderSpec) -> None:
        if spec.renderer not in RENDERER_NAMES:
            raise ValueError(f"unknown renderer {spec.renderer!r}; expected one of {RENDERER_NAMES}")
        self.spec = spec = spec.sized()
        self.body = make_body(spec.body, spec.body_model_dir, spec.body_model_type, spec.body_gender)
        if spec.renderer == "pyrender":
            from pose2clip.render.pyrender_backend import PyrenderRenderer

            self.renderer = PyrenderRenderer(self.body.faces, self.body.num_vertices, spec.image_size, spec.gl_platform)
        else:
            from pose2clip.render.mujoco_backend import MujocoMeshRenderer

            self.renderer = MujocoMeshRenderer(self.body.faces, self.body.num_vertices, spec.image_size, spec.gl_platform)

    def render(self, poses: Mapping[str, np.ndarray]) -> np.ndarray:
        """Images (N, 5, H, W, 3) uint8 of a batch of canonical poses."""
        vertices = self.body.vertices(poses)
        return np.stack([self.renderer.render_views(v) for v in vertices])

    def close(self) -> None:
        """Free the renderer's GL context."""
        self.renderer.close()


def render_provenance(spec: RenderSpec) -> dict:
    """Body, renderer and rig settings for shard attributes (builds the body, so bad model files fail here)."""
    spec = spec.sized()
    body = make_body(spec.body, spec.body_model_dir, spec.body_model_type, spec.body_gender)
    if spec.renderer == "pyrender":
        from pose2clip.render.pyrender_backend import backend_provenance
    elif spec.renderer == "mujoco":
        from pose2clip.render.mujoco_backend import backend_provenance
    else:
        raise ValueError(f"unknown renderer {spec.renderer!r}; expected one of {RENDERER_NAMES}")
    return body.provenance() | backend_provenance(spec.gl_platform) | rig.rig_provenance(spec.image_size)


_WORKER: ViewRenderer | None = None


def init_worker(spec: RenderSpec) -> None:
    """Process-pool initializer: one thread (llvmpipe, torch), one ViewRenderer for the process's life."""
    os.environ.setdefault("LP_NUM_THREADS", "1")
    if spec.body == "smplx":
        import torch

        torch.set_num_threads(1)
    global _WORKER
    if _WORKER is not None and _WORKER.spec == spec.sized():
        return
    if _WORKER is not None:
        _WORKER.close()
    _WORKER = ViewRenderer(spec)


def render_in_worker(poses: Mapping[str, np.ndarray]) -> np.ndarray:
    """Render a pose batch with this process's ViewRenderer (see ``init_worker``)."""
    if _WORKER is None:
        raise RuntimeError("render worker used before init_worker")
    return _WORKER.render(poses)
