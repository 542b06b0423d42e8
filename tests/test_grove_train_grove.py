"""Training on the GROVE reward: the weighted sum and its logs, the held humanoid, rollout poses, the
command line end to end with a fitted Pose2CLIP, the loopback LLM and a sandbox refusal."""

from __future__ import annotations

import csv
import json
import math

import mujoco
import numpy as np
import pytest
import torch

from grove_rl.envs.humanoid15 import canonical_to_qpos
from grove_rl.factory import make_vector_env
from grove_rl.ppo.config import PPOConfig
from grove_rl.runs.train import train_from_config
from grove_rl.rewards.expert import arms_raised, crown_height
from grove_rl.rewards.grove import TERM_NAMES, GroveReward, LLMReward
from grove_rl.rewards.options import GroveOptions
from grove_rl.rewards.semantic import Pose2ClipReward, load_goal_pose
from grove_rl.rollouts.poses import RolloutPoseRecorder
from pose2clip.formats.posefile import load_pose_file
from pose2clip.humanoid.body_map import hinges
from pose2clip.model.config import Pose2CLIPConfig
from pose2clip.model.encodings import encode_poses_torch
from pose2clip.model.network import Pose2CLIP

torch.set_num_threads(1)


def random_pose2clip(seed: int = 0) -> Pose2CLIP:
    torch.manual_seed(seed)
    return Pose2CLIP(Pose2CLIPConfig(encoding="amp15_euler", hidden=[32, 64], output_dim=16, clip_pretrained="random",
                                     clip_random_seed=0))


def hands_height(state, action):
    """A hand-written R_L: the mean wrist height, with one component per hand."""
    right, left = state.pos[:, state.index("right_hand"), 2], state.pos[:, state.index("left_hand"), 2]
    return right + left


class WithComponents:
    """An R_L reporting components the way the sandbox's compiled rewards do (``evaluate``)."""

    code = "def compute_reward(...): ..."

    def evaluate(self, state, action):
        right, left = state.pos[:, state.index("right_hand"), 2], state.pos[:, state.index("left_hand"), 2]
        return right + left, {"right": right, "left": left}

    def __call__(self, state, action):
        return self.evaluate(state, action)[0]


def test_the_grove_sum_weights_each_term_and_records_it():
    env = make_vector_env("humanoid15_held", 4)
    env.reset(seed=0)
    state, action = env.body_state(), torch.zeros(4, 26)
    semantic = Pose2ClipReward.from_goal_pose(random_pose2clip(), load_goal_pose("arms_raised"))
    reward = GroveReward(semantic, LLMReward(WithComponents(), "code"), GroveOptions(w_v=2.0, w_l=0.5, alive_bonus=0.25))
    total = reward(state, action)
    r_v, r_l = semantic(state, action), hands_height(state, action)
    assert torch.allclose(total, 2.0 * r_v + 0.5 * r_l + 0.25, atol=1e-6)
    terms = reward.last_terms
    assert set(TERM_NAMES) <= set(terms) and {"r_l/right", "r_l/left"} <= set(terms)
    assert terms["r_v"] == pytest.approx(float(r_v.mean()), abs=1e-6)
    assert terms["weighted_r_l"] == pytest.approx(0.5 * float(r_l.mean()), abs=1e-6)
    assert terms["alive"] == 0.25
    assert torch.equal(reward.last_r_v, r_v)
    # "LLM only with RDP": R_V computed for F, left out of the total
    llm_only = GroveReward(semantic, LLMReward(hands_height, "code"), use_semantic=False)
    assert torch.allclose(llm_only(state, action), r_l) and not math.isnan(llm_only.last_terms["r_v"])
    assert math.isnan(llm_only.last_terms["weighted_r_v"])
    with pytest.raises(ValueError, match="needs a semantic reward"):
        GroveReward(None, None)
    env.close()


def test_a_failing_llm_reward_falls_back_to_the_previous_one_then_to_r_v_alone():
    env = make_vector_env("humanoid15_held", 3)
    env.reset(seed=0)
    state, action = env.body_state(), torch.zeros(3, 26)
    semantic = Pose2ClipReward.from_goal_pose(random_pose2clip(), load_goal_pose("arms_raised"))
    reward = GroveReward(semantic, LLMReward(hands_height, "good"))
    reward.set_llm(LLMReward(lambda s, a: torch.full((3,), float("inf")), "non-finite"))
    assert torch.allclose(reward(state, action), semantic(state, action) + hands_height(state, action))
    assert reward.llm.code == "good"
    reward.set_llm(LLMReward(lambda s, a: torch.zeros(2), "wrong shape"))
    reward(state, action)
    reward.history.pop(0)  # only the broken one left: next it drops to R_V alone
    reward.set_llm(LLMReward(lambda s, a: 1 / 0, "raises"))
    assert torch.allclose(reward(state, action), semantic(state, action))
    assert reward.llm is None and math.isnan(reward.last_terms["r_l"])
    reasons = [(e["dropped_code"], e["now"]) for e in reward.events]
    assert reasons == [("non-finite", "the previous R_L"), ("wrong shape", "the previous R_L"), ("raises", "R_V alone")]
    assert "ZeroDivisionError" in reward.events[-1]["reason"]
    env.close()


def test_the_held_humanoid_keeps_its_pelvis_in_place_and_shows_poses_like_humanoid15():
    env = make_vector_env("humanoid15_held", 8)
    free = make_vector_env("humanoid15", 1)
    assert env.model.nq == free.model.nq == 33 and env.embodiment.body_names == free.embodiment.body_names
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    start = env.body_state().pos[:, 0].clone()
    fell = False
    for _ in range(150):  # 3 s of random servo targets over the joints' whole ranges
        _, _, terminated, _, _ = env.step(rng.uniform(-1, 1, (8, 26)))
        fell |= terminated.any()
        pelvis = env.body_state().pos[:, 0]
        assert (pelvis - start).norm(dim=1).max() < 0.005  # metres
    assert not fell
    quat = env.body_state().quat[:, 0]
    assert (2 * torch.rad2deg(torch.acos(quat[:, 0].abs().clamp(max=1)))).max() < 3.0  # degrees of tilt
    # action 0 holds the rest pose: every hinge near 0 after 2 s (the servos hold the limbs against gravity)
    env.reset(seed=1)
    for _ in range(100):
        env.step(np.zeros((8, 26)))
    hinge_qpos = [h.qpos for h in hinges()]
    assert np.degrees(np.abs(env.qpos[:, hinge_qpos])).max() < 3.0
    # the expert task: wrists above the crown, none at rest, both with the arms raised
    goal = canonical_to_qpos(load_goal_pose("arms_raised")).qpos[0]
    env.reset(seed=0)
    env.set_state(1, goal)
    state = env.body_state()
    assert arms_raised(state, None)[0] == 0 and arms_raised(state, None)[1] == 1
    data = mujoco.MjData(env.model)
    data.qpos[:] = env.qpos[0]
    mujoco.mj_forward(env.model, data)
    head = env.model.geom("head")
    assert crown_height(state)[0] == pytest.approx(data.geom_xpos[head.id][2] + head.size[0], abs=1e-5)
    env.close()
    free.close()


def test_training_logs_every_term_and_saves_rollout_poses(tmp_path):
    semantic = Pose2ClipReward.from_goal_pose(random_pose2clip(), load_goal_pose("arms_raised"))
    reward = GroveReward(semantic, LLMReward(WithComponents(), "def compute_reward(...): ...  # saved"))
    recorder = RolloutPoseRecorder(tmp_path / "rollout_poses", every=4, flush_updates=2, prefix="t", fps=50.0)
    config = PPOConfig(env="humanoid15_held", reward="grove", total_steps=3 * 8 * 16, num_envs=8, num_steps=16,
                       progress_bar=False, max_episode_steps=20)
    result = train_from_config(config, tmp_path, reward_fn=reward, callbacks=[recorder])
    rows = list(csv.DictReader((tmp_path / "progress.csv").open()))
    assert len(rows) == 3 and set(TERM_NAMES) <= set(rows[0])
    for row, history in zip(rows, result.history):
        # the CSV's total per step is R = w_V R_V + w_L R_L, the two weighted terms' sum
        assert float(row["reward_per_step"]) == pytest.approx(history["weighted_r_v"] + history["weighted_r_l"],
                                                              abs=1e-4)
    terms = [json.loads(line) for line in (tmp_path / "reward_terms.jsonl").read_text().splitlines()]
    assert [t["update"] for t in terms] == [1, 2, 3] and "r_l/right" in terms[0] and "r_l/left" in terms[-1]
    setup = json.loads((tmp_path / "config.json").read_text())["reward_setup"]
    assert setup["target"] == "pose: key/arms_raised" and setup["w_v"] == 1.0 and setup["semantic"] == "pose2clip"
    assert (tmp_path / "reward_code.py").read_text().endswith("# saved")
    # rollout poses: every 4th of 48 steps, 8 envs, none on a reset step (episodes of 20 steps end at 20 and 40)
    files = sorted((tmp_path / "rollout_poses").glob("poses_*.npz"))
    assert [f.name for f in files] == ["poses_00000.npz", "poses_00001.npz"] == [p.name for p in recorder.files]
    sequences = [s for f in files for s in load_pose_file(f)]
    frames = np.concatenate([s.frame for s in sequences])
    assert recorder.poses_written == len(frames) == 8 * 12 - 2 * 8
    assert set(np.unique(frames) // 8) == {4 * k for k in range(1, 13)} - {20, 40}
    assert sequences[0].sequence == "t/env000/00000" and sequences[0].source == "grove_rl"
    assert len({s.sequence for s in sequences}) == 16  # one per env and file
    # the saved poses are canonical and encode back to what the simulator showed (up to the wrap at +-pi)
    assert np.isfinite(encode_poses_torch(sequences[0], "amp15_euler").numpy()).all()


GOOD_CODE = '''def compute_reward(pos, quat, lin_vel, ang_vel, qpos, qvel, action):
    """Both hands above the head, the body upright (written as the paper's examples are)."""
    head_z = pos[:, BODY["head"], 2]
    hands_z = 0.5 * (pos[:, BODY["left_hand"], 2] + pos[:, BODY["right_hand"], 2])
    temperature_hands = 0.2
    hands_up = torch.exp(-torch.clamp(head_z + 0.2 - hands_z, min=0.0) / temperature_hands)
    temperature_upright = 0.5
    upright = torch.exp(-torch.abs(pos[:, BODY["pelvis"], 2] - 0.95) / temperature_upright)
    total = hands_up + 0.5 * upright
    return total, {"hands_up": hands_up, "upright": upright}
'''
HOSTILE_CODE = '''def compute_reward(pos, quat, lin_vel, ang_vel, qpos, qvel, action):
    return pos.__class__.__subclasses__()
'''


def fenced(code: str) -> str:
    return f"Here is the reward:\n```python\n{code}```\n"


@pytest.fixture(scope="module")
def fitted_pose2clip(tmp_path_factory):
    """A small Pose2CLIP on the amp15_euler encoding, fitted on synthetic-teacher shards (a few seconds)."""
    from pose2clip.model.fit import fit
    from pose2clip.model.options import FitOptions
    from pose2clip.testing.synthetic import write_synthetic_shards

    root = tmp_path_factory.mktemp("p2c")
    shards = write_synthetic_shards(root / "shards", sequences=40, frames=20, shard_rows=400, dim=32)
    summary = fit(shards, root / "ckpt", FitOptions(encoding="amp15_euler", hidden=[64, 128], clusters=20, max_epochs=4,
                                                  batch_size=128, lr=2e-3, progress_bar=False, eval_poses=100))
    assert summary["best"]["val/cosine"] > summary["baselines"]["baseline_mean/cosine"]  # it learned something
    return root / "ckpt" / "best"


def test_grove_train_end_to_end_with_the_loopback_llm_and_a_refusal_it_survives(fitted_pose2clip, tmp_path, capsys):
    from llm_server import scripted_server

    from grove_rl.cli import main

    out = tmp_path / "run"
    # initial R_L: a hostile answer (refused), then a good one; the one regeneration: two other hostile answers
    # (the same refused code again would make the same correction request, which the cache answers)
    walk_to_os = HOSTILE_CODE.replace("return ", "return [c for c in ").replace("()\n", "() if c.__name__ == 'os']\n")
    answers = [fenced(HOSTILE_CODE), fenced(GOOD_CODE), fenced(walk_to_os), fenced("import os\n" + GOOD_CODE)]
    with scripted_server(answers) as server:
        code = main([
            "train", "--env", "humanoid15", "--reward", "grove", "--instruction", "raise both arms",
            "--goal-pose", "arms_raised", "--pose2clip", str(fitted_pose2clip),
            "--llm", "test-model", "--llm-base-url", server.base_url, "--llm-cache-dir", str(tmp_path / "cache"),
            "--llm-max-attempts", "1", "--rdp-drops", "1", "--rdp-threshold", "2", "--rdp-cooldown-steps", "0",
            "--rdp-max-regenerations", "1", "--alive-bonus", "1", "--total-steps", "512", "--num-envs", "8",
            "--num-steps", "16", "--save-poses-every", "4", "--no-progress", "-o", str(out)])
        requests = len(server.requests)
    printed = capsys.readouterr()
    assert code == 0, printed.err
    assert requests == 4  # bounded: one initial request and its correction, one regeneration of two tries
    assert "first R_L from the LLM at step 0: accepted" in printed.err  # every event said on the console
    assert "RDP regeneration at step" in printed.err and ": refused, in use: previous R_L; reasons: " in printed.err
    assert "R_L: from the LLM" in printed.out and "RDP on" in printed.out and "R_V: pose2clip, pose: key/arms_raised" \
        in printed.out
    events = [json.loads(line) for line in (out / "reward_events.jsonl").read_text().splitlines()]
    initial, regeneration = events
    assert initial["event"] == "initial_llm_reward" and initial["status"] == "accepted"
    assert "_" in initial["reasons"][0] and "not allowed" in initial["reasons"][0]
    assert regeneration["event"] == "rdp_regeneration" and regeneration["status"] == "refused"
    assert len(regeneration["reasons"]) == 2 and regeneration["in_use"] == "previous R_L"
    assert regeneration["old_code"].strip() == GOOD_CODE.strip() and "import os" in regeneration["new_code"]
    assert "import os is not allowed" in regeneration["reasons"][1]
    assert (out / "reward_code.py").read_text().strip() == GOOD_CODE.strip()  # the last good R_L, kept
    rows = list(csv.DictReader((out / "progress.csv").open()))
    assert len(rows) == 4 and all(float(r["r_l"]) > 0 and 0 < float(r["r_v"]) <= 1 for r in rows)
    assert all(float(r["alive"]) == 1.0 for r in rows)
    terms = json.loads((out / "reward_terms.jsonl").read_text().splitlines()[-1])
    assert {"r_l/hands_up", "r_l/upright"} <= set(terms)
    setup = json.loads((out / "config.json").read_text())["reward_setup"]
    assert setup["llm_code"].strip() == GOOD_CODE.strip() and setup["alive_bonus"] == 1.0
    assert list((out / "rollout_poses").glob("poses_*.npz"))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["global_step"] == 512 and summary["reward"] == "grove"


def test_grove_train_runs_a_reward_file_without_an_llm_and_refuses_bad_flag_sets(fitted_pose2clip, tmp_path, capsys):
    from grove_rl.cli import main

    good, hostile = tmp_path / "good.py", tmp_path / "hostile.py"
    good.write_text(GOOD_CODE)
    hostile.write_text(HOSTILE_CODE)
    common = ["--env", "humanoid15_held", "--total-steps", "256", "--num-envs", "8", "--num-steps", "16", "--no-progress"]
    assert main(["train", "--reward", "llm", "--instruction", "raise both arms", "--reward-code", str(good), *common,
                 "-o", str(tmp_path / "llm_only")]) == 0
    printed = capsys.readouterr().out
    assert "RDP off: it needs an LLM" in printed and "R_V" not in printed.split("RDP off")[1]
    rows = list(csv.DictReader((tmp_path / "llm_only" / "progress.csv").open()))
    assert rows[0]["r_v"] == "nan" and float(rows[0]["r_l"]) > 0  # LLM only: no R_V at all
    cases = [
        (["--reward", "llm", "--instruction", "x", "--reward-code", str(hostile)], "refused by the sandbox"),
        (["--reward", "grove", "--pose2clip", str(fitted_pose2clip), "--goal-pose", "arms_raised"],
         "needs --instruction"),
        (["--reward", "semantic", "--goal-pose", "arms_raised"], "needs --pose2clip CKPT"),
        (["--reward", "semantic", "--pose2clip", str(fitted_pose2clip)], "needs a target"),
        (["--reward", "semantic", "--pose2clip", str(fitted_pose2clip), "--goal-pose", "no_such_pose"],
         "neither a key pose"),
        (["--pose2clip", str(fitted_pose2clip)], "add --reward grove, semantic or llm"),
        (["--reward", "semantic", "--pose2clip", str(fitted_pose2clip), "--goal-pose", "arms_raised",
          "--reward-code", str(good)], "R_L is not part of --reward semantic"),
        (["--reward", "semantic", "--rv", "render", "--pose2clip", str(fitted_pose2clip), "--goal-pose",
          "arms_raised"], "drop one"),
        (["--reward", "semantic", "--pose2clip", str(fitted_pose2clip), "--instruction", "x", "--vlm-baseline", "y"],
         "for --rv render with a text target"),
        (["--reward", "vlm"], "--reward 'vlm': expected one of ('expert', 'grove', 'semantic', 'llm')"),
        (["--reward", "semantic", "--pose2clip", "nope/ckpt", "--goal-pose", "arms_raised"],
         "--pose2clip nope/ckpt: no such directory (a Hugging Face Hub checkpoint is asked for as hf:owner/name)"),
    ]
    for flags, message in cases:
        assert main(["train", *common, *flags, "-o", str(tmp_path / "bad")]) == 2, flags
        err = capsys.readouterr().err
        assert err.startswith("grove train: error: ") and message in err and err.count("\n") == 1, (flags, err)
    assert not (tmp_path / "bad" / "progress.csv").exists()


def test_humanoid_motions_hold_the_bodies_they_draw_still_at_rest():
    """The demo's humanoid motions: ``still`` is the share of bodies held at the rest pose for a whole motion."""
    from grove_rl.demos.goal_pose import humanoid_motions
    from pose2clip.humanoid.body_map import hinge_angles_to_poses

    rest = hinge_angles_to_poses(np.zeros((1, len(hinges()))))
    held = humanoid_motions(3, frames=4, still=1.0)
    assert all(np.allclose(m.body_pose, rest.body_pose, atol=1e-9) for m in held)

    def joints_at_rest(motion):  # (21,) SMPL body joints at rest on every frame
        return np.isclose(motion.body_pose, rest.body_pose, atol=1e-9).all(axis=(0, 2))

    moving = [joints_at_rest(m) for m in humanoid_motions(40, frames=2, still=0.0)]
    driven = ~np.logical_and.reduce(moving)  # the joints humanoid15's hinges turn (not toes, collars, ...)
    assert driven.sum() >= 10 and not np.any([r[driven].any() for r in moving])  # still=0: none at rest
    held_share = np.mean([joints_at_rest(m)[driven].mean() for m in humanoid_motions(40, frames=2, still=0.5)])
    assert 0.3 < held_share < 0.7


@pytest.mark.heavy
def test_pose2clip_r_v_teaches_the_held_humanoid_to_raise_both_arms(tmp_path):
    """The learning demo, shortened (about 3.5 CPU minutes): half the shards' motions, 512-D teacher features, a
    12-epoch fit on one thread, 300k PPO steps, rollouts.

    Measured over seeds 0-3 (docs/grove_rl.md, "Learning demo"): R_V per step 0.16-0.29 -> 0.91-0.92, hinge error
    0.37-0.52x, body-rotation error 0.29-0.37x, segment error 0.12-0.22x over the last steps, wrists above the
    head on all of the last steps. 200k PPO steps left seed 1 at 0.99x hinge error, hence 300k. The full demo
    (800k steps, 20 epochs, twice the motions and features) takes the hinge error to 0.20x with seed 0.
    """
    from grove_rl.demos.goal_pose import GoalPoseDemo, run_goal_pose_demo

    short = GoalPoseDemo(sequences=500, humanoid_sequences=500, feature_dim=512, fit_epochs=12, fit_threads=1,
                         total_steps=300_000)
    summary = run_goal_pose_demo(tmp_path, short)
    before, after = summary["untrained"], summary["trained"]
    assert before["wrists_above_head"] == 0.0  # the untrained policy holds about the rest pose
    # the joints get closer to the goal's, the limbs point closer to it, and the wrists go above the head
    assert after["hinge_error_deg"] < 0.8 * before["hinge_error_deg"]
    assert after["body_error_deg"] < 0.6 * before["body_error_deg"]
    assert after["tail_segment_error_deg"] < 0.45 * before["tail_segment_error_deg"]
    assert after["tail_wrists_above_head"] >= 0.5
    assert summary["ppo"]["last_expert_per_step"] > 0.5  # the training episodes' steps, stochastic actions
    assert summary["ppo"]["last_r_v"] > summary["ppo"]["first_r_v"] + 0.4


@pytest.mark.heavy
def test_ppo_makes_anymal_walk_sideways(tmp_path):
    """A learning test for ANYmal (35-50 s on 2 cores): its base's sideways speed goes from ~0 to ~1 m/s.

    Measured 22 Dec 2026 (mujoco 4.2.0): speeds 0.03 -> 1.07 m/s over the last three updates, final expert
    return 160.6, reward distance 0.658."""
    config = PPOConfig(env="anymal_c", task="walk_sideways", total_steps=200_000, seed=0, progress_bar=False)
    result = train_from_config(config, tmp_path)
    speeds = [row["expert_reward_per_step"] for row in result.history]
    assert np.mean(speeds[:3]) < 0.2  # m/s: the untrained policy barely moves sideways
    assert np.mean(speeds[-3:]) > 0.8
    assert result.final_expert_return > 150  # of 300 for a whole episode at 1 m/s
    assert result.reward_distance < 0.7


def test_the_grove_command_picks_headless_gl_before_mujoco_loads():
    """``grove play`` and ``grove train --rv render`` render; without MUJOCO_GL, grove must choose OSMesa itself."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    code = "import os, grove_rl.cli, mujoco; print(os.environ['MUJOCO_GL'], mujoco.GLContext.__module__)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["osmesa", "mujoco.osmesa"]


def test_llm_only_without_accepted_code_stops_before_training_and_semantic_records_its_kind(fitted_pose2clip,
                                                                                           tmp_path, capsys):
    """Issue 23: --reward llm whose LLM never gives code is exit 2 (R_V only feeds F there); config.json's kind."""
    from llm_server import scripted_server

    from grove_rl.cli import main

    common = ["--env", "humanoid15_held", "--total-steps", "128", "--num-envs", "8", "--num-steps", "16",
              "--no-progress", "--pose2clip", str(fitted_pose2clip)]
    with scripted_server(["I cannot write rewards."] * 2) as server:
        code = main(["train", "--reward", "llm", "--instruction", "raise both arms", "--llm", "m", "--llm-base-url",
                     server.base_url, "--llm-cache-dir", str(tmp_path / "cache"), "--llm-max-attempts", "1",
                     "--goal-pose", "arms_raised", *common, "-o", str(tmp_path / "none")])
    err = capsys.readouterr().err
    assert code == 2 and "the LLM gave no usable reward code (llm_failed)" in err and err.count("\n") == 1, err
    assert not (tmp_path / "none" / "progress.csv").exists()
    assert main(["train", "--reward", "semantic", "--goal-pose", "arms_raised", *common,
                 "-o", str(tmp_path / "semantic")]) == 0
    setup = json.loads((tmp_path / "semantic" / "config.json").read_text())["reward_setup"]
    assert setup["reward"] == "semantic" and setup["llm_code"] is None


def test_an_r_l_that_goes_wrong_in_training_is_dropped_and_the_run_ends_normally(fitted_pose2clip, tmp_path, capsys):
    """Issue 23: 3e38 per element once the actions move (zero in the dry run): dropped for R_V alone, said, logged."""
    from grove_rl.cli import main

    code = tmp_path / "huge.py"
    code.write_text("def compute_reward(pos, quat, lin_vel, ang_vel, qpos, qvel, action):\n"
                    "    moving = torch.abs(action).sum(dim=1)\n"
                    "    return torch.where(moving > 0.0, 3.0e38, 0.5)\n")
    out = tmp_path / "run"
    assert main(["train", "--env", "humanoid15_held", "--reward", "grove", "--instruction", "raise both arms",
                 "--goal-pose", "arms_raised", "--pose2clip", str(fitted_pose2clip), "--reward-code", str(code),
                 "--total-steps", "256", "--num-envs", "8", "--num-steps", "16", "--no-progress", "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "R_L failed while training and was dropped, now R_V alone; reasons: " in err and "3e+38" in err
    events = [json.loads(line) for line in (out / "reward_events.jsonl").read_text().splitlines()]
    assert [e["event"] for e in events] == ["llm_reward_failed"] and "|r| <= 10000" in events[0]["reason"]
    rows = list(csv.DictReader((out / "progress.csv").open()))
    assert len(rows) == 2 and all(math.isfinite(float(r["value_loss"])) for r in rows)
