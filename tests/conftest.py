"""Test-session set-up shared by every test module."""

import os

from pose2clip.gl import prepare_gl

# Headless rendering everywhere (as `make test` selects), chosen before any test module
# imports mujoco or OpenGL; triton loads first (see pose2clip.gl) whatever order the test
# modules import mujoco, pyrender and torch in.
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
prepare_gl(default_backend="osmesa")


#: The suite's longest test (the learning demo: about 190 s, a quarter of the suite's CPU time). Under
#: ``-n 2 --dist worksteal`` the first process starts with it while the second works through the rest and steals
#: the first's queue.
LONGEST_TEST = "test_pose2clip_r_v_teaches_the_held_humanoid_to_raise_both_arms"


def pytest_collection_modifyitems(config, items):
    """Start the longest test, then the other ``heavy`` checks (stable order otherwise), so that with ``-n 2``
    they run beside the short tests on the other process instead of both processes waiting on one at the end."""
    items.sort(key=lambda item: (item.name != LONGEST_TEST, item.get_closest_marker("heavy") is None))
