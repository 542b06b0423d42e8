"""Headless OpenGL set-up, shared by the renderers, the ``grove`` command and grove_rl's import.

Measured here: Mesa's llvmpipe (behind OSMesa and EGL) and triton each bundle LLVM. Once
libOSMesa/libEGL has loaded, importing triton (which the first torch optimiser, open_clip and
Lightning pull in) crashes the process with a segfault; loaded in the other order, both work.
So everything that is about to load a GL library calls ``load_triton_first`` beforehand.
"""

from __future__ import annotations

import os

SOFTWARE_GL = ("osmesa", "egl")


def load_triton_first() -> None:
    """Load triton's LLVM before a GL library loads Mesa's (a no-op when triton is absent)."""
    try:
        import triton._C.libtriton  # noqa: F401
    except ImportError:
        pass


def prepare_gl(default_backend: str | None = None) -> None:
    """Pick MuJoCo's GL backend (``MUJOCO_GL``, if unset and a default is given) before mujoco loads.

    When either ``MUJOCO_GL`` or ``PYOPENGL_PLATFORM`` selects OSMesa or EGL, triton is loaded
    first (see the module docstring).
    """
    if default_backend is not None:
        os.environ.setdefault("MUJOCO_GL", default_backend)
    if {os.environ.get("MUJOCO_GL", ""), os.environ.get("PYOPENGL_PLATFORM", "")} & set(SOFTWARE_GL):
        load_triton_first()
