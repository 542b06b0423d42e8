"""Headless OpenGL set-up shared by the ``grove`` command and the package import."""

from __future__ import annotations

import os


def prepare_gl(default_backend: str | None = None) -> None:
    """Pick MuJoCo's GL backend (``MUJOCO_GL``, if unset and a default is given) before mujoco loads.

    libOSMesa and triton each bundle LLVM. If OSMesa loads first (``import mujoco`` does with
    ``MUJOCO_GL=osmesa``, PyOpenGL with ``PYOPENGL_PLATFORM=osmesa``), triton's import, pulled in
    by the first torch optimiser, segfaults. Loading torch's compiler stack (and with it
    triton) first avoids the clash, so that is done whenever OSMesa is selected.
    """
    if default_backend is not None:
        os.environ.setdefault("MUJOCO_GL", default_backend)
    if "osmesa" in (os.environ.get("MUJOCO_GL", ""), os.environ.get("PYOPENGL_PLATFORM", "")):
        import torch._dynamo  # noqa: F401
