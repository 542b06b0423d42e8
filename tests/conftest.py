"""Test-session set-up shared by every test module."""

import os

from pose2clip.gl import prepare_gl

# Headless rendering everywhere (as `make test` selects), chosen before any test module
# imports mujoco or OpenGL; triton loads first (see pose2clip.gl) whatever order the test
# modules import mujoco, pyrender and torch in.
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
prepare_gl(default_backend="osmesa")


def pytest_collection_modifyitems(config, items):
    """Start the long ``heavy`` checks first (stable order otherwise): with ``-n 2`` each then runs beside
    the short tests on the other process, instead of both processes waiting on one at the end."""
    items.sort(key=lambda item: item.get_closest_marker("heavy") is None)
