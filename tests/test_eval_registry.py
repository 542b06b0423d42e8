"""The registry of evaluation methods: one new module with ``METHODS`` is a method of the CLI, the report and the bench."""

import subprocess
import sys

import numpy as np
import pytest

import pose2clip.eval.methods as methods_package
from pose2clip.eval.methods import registry
from pose2clip.eval.methods.registry import (
    MethodParts,
    MethodSpec,
    build_method,
    method_names,
    method_specs,
    methods_help,
    paper_scores,
    parse_method_names,
)

NEW_METHOD = '''
import numpy as np

from pose2clip.eval.methods.registry import MethodSpec


class RootHeight:
    """Scores a pose by its root height, whatever the text."""

    name = "root_height"

    def similarity(self, poses, texts):
        return np.repeat(np.asarray(poses["transl"], np.float32)[:, 1:2], len(texts), axis=1)


METHODS = (MethodSpec("root_height", 3.5, "the root's height above the ground", lambda parts: RootHeight()),)
'''


@pytest.fixture
def new_method_module(tmp_path, monkeypatch):
    """A method module dropped into the package's path (as a new file in pose2clip/eval/methods/ would be)."""
    (tmp_path / "root_height_method.py").write_text(NEW_METHOD)
    monkeypatch.setattr(methods_package, "__path__", [*methods_package.__path__, str(tmp_path)])
    registry._discover.cache_clear()
    yield
    registry._discover.cache_clear()
    sys.modules.pop("pose2clip.eval.methods.root_height_method", None)


def test_the_papers_six_methods_in_table_order():
    assert method_names() == ("sim_render", "image_prompt", "text_prompt", "vlm_rm", "hq_render", "pose2clip")
    assert paper_scores() == {"sim_render": 0.37, "image_prompt": 0.38, "text_prompt": 0.38, "vlm_rm": 0.36,
                              "hq_render": 0.49, "pose2clip": 0.48}
    specs = method_specs()
    assert {n for n, s in specs.items() if "sim" in s.needs} == {"sim_render", "image_prompt", "text_prompt", "vlm_rm"}
    assert specs["pose2clip"].needs == ("checkpoint",) and specs["pose2clip"].probe_images is None
    assert all(f"{name}: " in methods_help() for name in specs)


def test_one_new_module_is_a_method_everywhere(new_method_module):
    assert method_names() == ("sim_render", "image_prompt", "text_prompt", "root_height", "vlm_rm", "hq_render",
                              "pose2clip")
    assert parse_method_names("pose2clip,root_height") == ("root_height", "pose2clip")
    assert "root_height: the root's height above the ground" in methods_help()
    assert "root_height" not in paper_scores()
    method = build_method("root_height", MethodParts(clip=None))
    poses = {"transl": np.array([[0, 0.9, 0], [0, 0.5, 0]])}
    assert np.array_equal(method.similarity(poses, ["a", "b", "c"]), np.array([[0.9] * 3, [0.5] * 3], np.float32))


def test_missing_parts_and_unknown_names_are_named():
    with pytest.raises(ValueError, match="method 'sim_render' needs the simulator renders"):
        build_method("sim_render", MethodParts(clip=None))
    with pytest.raises(ValueError, match="method 'pose2clip' needs a checkpoint: pass --pose2clip CKPT"):
        build_method("pose2clip", MethodParts(clip=None))
    with pytest.raises(KeyError, match="unknown method 'blender'"):
        build_method("blender", MethodParts(clip=None))
    with pytest.raises(ValueError, match="needs.*'gpu'"):
        MethodSpec("x", 1, "x", lambda parts: None, needs=("gpu",))


def test_a_name_declared_twice_is_refused(tmp_path, monkeypatch):
    (tmp_path / "twice_method.py").write_text(NEW_METHOD.replace('"root_height", 3.5', '"sim_render", 9'))
    monkeypatch.setattr(methods_package, "__path__", [*methods_package.__path__, str(tmp_path)])
    registry._discover.cache_clear()
    try:
        with pytest.raises(ValueError, match="'sim_render' is declared twice"):
            method_names()
    finally:
        registry._discover.cache_clear()
        sys.modules.pop("pose2clip.eval.methods.twice_method", None)


def test_reading_the_names_imports_no_model_code():
    code = ("import sys; from pose2clip.eval.methods import METHOD_NAMES; assert len(METHOD_NAMES) == 6; "
            "print(sorted(m for m in ('torch', 'mujoco', 'open_clip') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
