"""The ``grove`` command end to end: train with the expert reward, play to a video, errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import imageio.v3 as iio
import pytest

from grove_rl.cli import main


def _grove(*commands: list[str]) -> subprocess.CompletedProcess:
    """Run ``grove`` commands one after another in one fresh interpreter (MuJoCo's GL is chosen at import)."""
    script = "import sys\nfrom grove_rl.cli import main\n" + "".join(
        f"code = main({command!r})\nif code: sys.exit(code)\n" for command in commands)
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")}
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)


@pytest.mark.heavy
def test_train_then_play_writes_logs_checkpoint_and_video(tmp_path):
    run, video = tmp_path / "run", tmp_path / "out.gif"
    done = _grove(
        ["train", "--env", "cartpole", "--reward", "expert", "--total-steps", "2048", "--num-envs", "8",
         "--seed", "3", "--no-progress", "-o", str(run)],
        ["play", str(run), "-o", str(video), "--max-steps", "15", "--width", "160", "--height", "120"],
    )
    assert done.returncode == 0, done.stderr
    assert "reward distance" in done.stdout and "frames" in done.stdout
    for name in ("progress.csv", "summary.json", "curve.png", "policy/config.json", "policy/model.safetensors"):
        assert (run / name).is_file(), name
    assert json.loads((run / "summary.json").read_text())["global_step"] == 2048
    again = _grove(["train", "--env", "cartpole", "--total-steps", "2048", "--num-envs", "8", "-o", str(run)])
    assert again.returncode == 2 and "holds an earlier run" in again.stderr and "--overwrite" in again.stderr
    assert json.loads((run / "summary.json").read_text())["global_step"] == 2048  # the earlier run is kept

    frames = iio.imread(video, index=None)
    assert frames.shape[1:3] == (120, 160) and 2 <= frames.shape[0] <= 16
    assert frames.std() > 1.0  # an actual picture, not a blank frame


@pytest.fixture(autouse=True)
def _keep_gl_choice(monkeypatch):
    """``main`` picks a default MUJOCO_GL; keep that from leaking into other tests."""
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "osmesa"))


def test_errors_name_the_problem(tmp_path, capsys):
    assert main(["play", str(tmp_path / "nope"), "-o", str(tmp_path / "v.gif")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("grove play: error: ") and "no policy checkpoint" in err and err.count("\n") == 1
    assert main(["train", "--env", "spot", "-o", str(tmp_path / "r")]) == 2
    assert "grove train: error: unknown embodiment 'spot'" in capsys.readouterr().err
    assert main(["train", "--env", "ant", "--task", "bow", "--total-steps", "64", "-o", str(tmp_path / "r")]) == 2
    assert "is for 'humanoid15'" in capsys.readouterr().err
    assert main(["train", "--env", "ant", "--reward", "vlm", "-o", str(tmp_path / "r")]) == 2
    assert "--reward 'vlm': expected one of ('expert', " in capsys.readouterr().err
    assert main(["train", "--num-envs", "0", "-o", str(tmp_path / "r")]) == 2  # PPOConfig's own check
    assert "PPOConfig.num_envs must be >= 1, got 0" in capsys.readouterr().err


def test_envs_lists_bodies_in_order(capsys):
    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    assert "bodies (15): 0 pelvis, 1 torso, 2 head, 3 right_upper_arm" in out
    assert "embodiment humanoid15: world frame z up" in out and "control step 0.02 s" in out
    assert "expert tasks: walk_sideways, jump_up (default walk_sideways)" in out
    assert "bodies (13): 0 torso, 1 lwaist, 2 pelvis, 3 right_thigh" in out
    assert "embodiment humanoid_v5: world frame z up" in out and "control step 0.015 s" in out
    assert "expert tasks: walk_forward (default walk_forward)" in out


def test_train_humanoid_v5_with_the_expert_reward(tmp_path, capsys):
    run = tmp_path / "run"
    args = ["train", "--env", "humanoid_v5", "--reward", "expert", "--total-steps", "256", "--num-envs", "4",
            "--no-progress", "-o", str(run)]
    assert main(args) == 0, capsys.readouterr().err
    summary = json.loads((run / "summary.json").read_text())
    assert summary["global_step"] == 256
    config = json.loads((run / "policy" / "config.json").read_text())
    assert (config["env"], config["task"], config["obs_dim"], config["act_dim"]) == ("humanoid_v5", "walk_forward", 45, 17)
