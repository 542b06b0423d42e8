"""Headless GL and triton: every order in which a project import comes before the first optimiser step.

Each order runs in a fresh subprocess (a crash would take the test session with it); it must exit
0, not -11. Loading Mesa (OSMesa, or an EGL context) before triton and then importing triton
segfaults; see pose2clip.gl.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

STEP = """
import torch
p = torch.nn.Parameter(torch.ones(3))
opt = torch.optim.Adam([p], lr=0.1)
p.square().sum().backward()
opt.step()
assert float(p[0]) < 1.0
"""
MUJOCO_RENDER = """
import mujoco
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><light pos="0 0 2"/><geom type="sphere" size=".2"/></worldbody></mujoco>')
d = mujoco.MjData(m)
r = mujoco.Renderer(m, 16, 16)
r.update_scene(d)
assert r.render().shape == (16, 16, 3)
r.close()
"""
PYRENDER_RENDER = """
import numpy as np, pyrender, trimesh
scene = pyrender.Scene()
scene.add(pyrender.Mesh.from_trimesh(trimesh.creation.box()))
scene.add(pyrender.PerspectiveCamera(yfov=1.0), pose=np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 3], [0, 0, 0, 1.0]]))
r = pyrender.OffscreenRenderer(16, 16)
colors, depth = r.render(scene)
assert (depth > 0).any()
r.delete()
"""
REPORT = """
import sys
print("triton:", "kept out" if sys.modules.get("triton", 0) is None else ("loaded" if "triton" in sys.modules else "absent"))
"""

# name -> (code run in that order, how triton ends up: "kept out" when Mesa came first)
ORDERS = {
    "mujoco, grove_rl, step": (["import mujoco", "import grove_rl", STEP], "kept out"),
    "mujoco render, grove_rl, step": ([MUJOCO_RENDER, "import grove_rl", STEP], "kept out"),
    "pyrender render, pose2clip.render, step": ([PYRENDER_RENDER, "import pose2clip.render", STEP], "kept out"),
    "OpenGL, pose2clip.render.bodies, step": (["import OpenGL.GL", "import pose2clip.render.bodies", STEP], "kept out"),
    "grove_rl, mujoco render, step": (["import grove_rl", MUJOCO_RENDER, STEP], "loaded"),
    "pose2clip.render, pyrender render, step": (["import pose2clip.render", PYRENDER_RENDER, STEP], "loaded"),
}
WARNING = "triton is disabled for this process"
#: The inner loop (``make test-fast``) runs one order of each outcome under OSMesa; ``make test`` runs them all.
FAST_ORDERS = ("mujoco render, grove_rl, step", "grove_rl, mujoco render, step")


def _run(platform: str, code: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": platform, "PYOPENGL_PLATFORM": platform}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=timeout)


def _egl_works() -> bool:
    probe = "import mujoco; c = mujoco.GLContext(8, 8); c.make_current(); c.free()"
    return _run("egl", probe, timeout=120).returncode == 0


@pytest.fixture(scope="module")
def platforms_checked() -> dict[str, bool]:
    return {"osmesa": True, "egl": _egl_works()}


@pytest.mark.parametrize("platform", ["osmesa", pytest.param("egl", marks=pytest.mark.heavy)])
@pytest.mark.parametrize("order", [order if order in FAST_ORDERS else pytest.param(order, marks=pytest.mark.heavy)
                                   for order in ORDERS])
def test_project_import_before_the_first_optimiser_step_never_crashes(order, platform, platforms_checked):
    if not platforms_checked[platform]:
        pytest.skip(f"{platform} cannot make a GL context on this machine")
    steps, triton = ORDERS[order]
    result = _run(platform, "\n".join(textwrap.dedent(s) for s in [*steps, REPORT]))
    assert result.returncode == 0, f"{order} under {platform}: exit {result.returncode}\n{result.stderr[-3000:]}"
    if platform == "osmesa" and triton is not None:  # EGL maps Mesa's LLVM only with its first context
        assert f"triton: {triton}" in result.stdout
    assert result.stderr.count(WARNING) == (1 if "triton: kept out" in result.stdout else 0)


@pytest.mark.heavy
def test_without_triton_open_clip_and_lightning_still_train():
    code = textwrap.dedent("""
        import mujoco
        import grove_rl
        import sys
        assert sys.modules["triton"] is None
        import torch, open_clip, lightning as L
        model = open_clip.create_model("ViT-B-32", pretrained=None)
        with torch.no_grad():
            assert model.encode_image(torch.zeros(1, 3, 224, 224)).shape == (1, 512)

        class Tiny(L.LightningModule):
            def __init__(self):
                super().__init__()
                self.layer = torch.nn.Linear(2, 1)

            def training_step(self, batch, index):
                return self.layer(batch[0]).square().mean()

            def configure_optimizers(self):
                return torch.optim.Adam(self.parameters())

        data = torch.utils.data.DataLoader(torch.utils.data.TensorDataset(torch.randn(8, 2)), batch_size=4)
        trainer = L.Trainer(max_epochs=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                            enable_model_summary=False, accelerator="cpu")
        trainer.fit(Tiny(), data)
        assert trainer.global_step == 2
        print("trained")
    """)
    result = _run("osmesa", code, timeout=600)
    assert result.returncode == 0, f"exit {result.returncode}\n{result.stderr[-3000:]}"
    assert "trained" in result.stdout and result.stderr.count(WARNING) == 1
