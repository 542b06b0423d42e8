"""R_V with the GROVE authors' models: humanoid15 states into the SMPL-joint encodings through the body map, and
`grove train --reward semantic` on a checkpoint converted by `pose2clip import-reference` from a file written
the authors' way (tests/reference_files.py)."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch
from humanoid_states import random_hinge_qpos, show
from reference_files import relocate, write_reference_files

from grove_rl.envs.humanoid15 import (
    body_state_smpl_rotations,
    body_state_to_poses,
    canonical_to_qpos,
    encode_body_state,
)
from grove_rl.factory import make_vector_env
from grove_rl.rewards.semantic import Pose2ClipReward, load_goal_pose
from pose2clip.model.encodings import ENCODINGS, encode_poses, pose_rotations
from pose2clip.model.network import Pose2CLIP
from pose2clip.model.reference import import_reference

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """Checkpoints converted from authors'-layout files of both widths (small hidden layers, 32 outputs)."""
    root = tmp_path_factory.mktemp("authors")
    specs = [{"path": str(root / f"w{w}.pth"), "input": w, "hidden": [32, 64], "output": 32, "seed": w}
             for w in (45, 73)]
    write_reference_files(root, specs)
    return {w: import_reference(relocate(root / f"w{w}.pth"), root / f"ckpt{w}")[0] for w in (45, 73)}


def shown_states(n: int, seed: int):
    """humanoid15 at random hinge angles, its feet on the floor, and the canonical poses of those states."""
    env = make_vector_env("humanoid15", n)
    env.reset(seed=0)
    show(env, random_hinge_qpos(env.model.qpos0, n, seed))
    poses = body_state_to_poses(env.body_state())
    show(env, canonical_to_qpos(poses).qpos)  # the same poses, lifted so that the lowest geom touches the floor
    state = env.body_state()
    env.close()
    return state, poses


def test_states_give_the_smpl_encodings_of_their_canonical_poses():
    state, poses = shown_states(48, seed=2)
    smpl = body_state_smpl_rotations(state)
    assert smpl.shape == (48, 24, 3, 3) and smpl.dtype == torch.float64
    assert (smpl - pose_rotations(poses, "smpl24")).abs().max() < 1e-5  # the body map's shares, in torch
    for name in ("grove_calm15_euler", "grove_smpl24_euler_height", "smpl24_euler_height"):
        got, want = encode_body_state(state, name).numpy(), encode_poses(poses, name)
        angles = 45 if ENCODINGS[name].dim == 45 else 72
        diff = np.abs(got[:, :angles] - want[:, :angles])
        diff = np.minimum(diff, 2 * np.pi - diff)
        lock = (np.pi / 2 - np.abs(want[:, 1:angles:3])).min(1) < 1e-3  # outer angles trade at gimbal lock
        assert diff[~lock].max() < 1e-4 and (~lock).sum() >= 40, (name, diff[~lock].max())
        if ENCODINGS[name].uses_height:
            # the pelvis height scaled to SMPL's (measured: 0.027 m mean, 0.09 max off the canonical pose's,
            # whose SMPL body has its lowest point on the floor; correlation 0.99)
            assert np.abs(got[:, -1] - want[:, -1]).max() < 0.12 and np.corrcoef(got[:, -1], want[:, -1])[0, 1] > 0.95


@pytest.mark.parametrize("width", [45, 73])
def test_goal_pose_reward_with_an_imported_checkpoint(imported, width):
    model = Pose2CLIP.from_pretrained(imported[width])
    reward = Pose2ClipReward.from_goal_pose(model, load_goal_pose("arms_raised"))
    env = make_vector_env("humanoid15", 2)
    env.reset(seed=0)
    env.set_state(0, canonical_to_qpos(load_goal_pose("arms_raised")).qpos[0])
    values = reward(env.body_state(), torch.zeros(2, 26))
    assert values[0] == pytest.approx(1.0, abs=1e-5) and values[1] < values[0] - 1e-3
    env.close()


def test_grove_train_semantic_on_an_imported_checkpoint(imported, tmp_path, capsys):
    from grove_rl.cli import main

    out = tmp_path / "run"
    code = main(["train", "--env", "humanoid15", "--reward", "semantic", "--pose2clip", str(imported[73]),
                 "--goal-pose", "arms_raised", "--total-steps", "64", "--num-envs", "4", "--num-steps", "16",
                 "--no-progress", "-o", str(out)])
    printed = capsys.readouterr()
    assert code == 0, printed.err
    assert "R_V: pose2clip, pose: key/arms_raised" in printed.out
    rows = list(csv.DictReader((out / "progress.csv").open()))
    assert rows and all(-1 <= float(r["r_v"]) <= 1 for r in rows)
