"""The learning demo: a Pose2CLIP fitted on synthetic-teacher shards teaches the held humanoid a goal pose.

Three stages, each an arrow of the project's data flow, all on the CPU in minutes:

1. shards: smooth random SMPL motions and motions of humanoid15 with "CLIP features" a known
   function of the body's points seen from the five views (``pose2clip.testing.synthetic``'s
   kernel teacher: their cosine falls with the distance between two poses' points);
2. ``pose2clip.model.fit.fit``: a small Pose2CLIP on an ``amp15_*`` encoding;
3. PPO on ``humanoid15_held`` (pelvis held, PD servos) with the GROVE reward's R_V alone, its
   target the goal pose's Pose2CLIP feature (``--goal-pose``), and a control cost (the mean
   squared action: PD targets away from the rest pose) so that joints R_V cannot see stay put.

Then the untrained and the trained policy are rolled out (their mean actions) and compared with
the goal as the humanoid shows it (:mod:`grove_rl.rollouts.pose_eval`): hinge, body-rotation and segment
errors and the share of wrists above the head. ``benchmarks/bench_grove_learning.py`` runs it
in full and prints the figures; a heavy test runs a shorter version.
"""

from __future__ import annotations

import json
import os
import resource
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from grove_rl.ppo.agent import ActorCritic
from grove_rl.ppo.config import PPOConfig
from grove_rl.rewards.options import GroveOptions, RewardArgs
from grove_rl.rewards.semantic import load_goal_pose
from grove_rl.rollouts.pose_eval import GoalPose, rollout_pose_errors
from grove_rl.runs.reward_setup import build_reward
from grove_rl.runs.train import train_from_config
from pose2clip.formats.canonical import PoseSequence
from pose2clip.humanoid.body_map import hinge_angles_to_poses, hinges


@dataclass
class GoalPoseDemo:
    """The demo's settings (defaults: the measured run of docs/grove_rl.md)."""

    goal_pose: str = "arms_raised"
    """the key pose to imitate (``pose2clip.sources.key_poses``)"""
    sequences: int = 1000
    """synthetic motions in the shards (50 frames each)"""
    humanoid_sequences: int = 1000
    """further motions of 50 frames in the shards: humanoid15 moving between random joint angles within its
    ranges (:func:`humanoid_motions`), the poses PPO visits; the synthetic motions keep human ranges, which
    leave out e.g. an arm swung back and twisted, where Pose2CLIP then guessed R_V 0.04 above the teacher"""
    humanoid_still: float = 0.5
    """share of the bodies held at rest in each humanoid motion (:func:`humanoid_motions`); with all hinges
    moving, Pose2CLIP ranked an arm raised forward above one raised sideways early in the raise, against the
    teacher, and PPO raised the right arm forward (docs/grove_rl.md, "Learning demo")"""
    teacher: str = "kernel"
    """the synthetic teacher (``pose2clip.testing.synthetic.TEACHERS``, or a Pose2CLIP checkpoint directory, e.g.
    one of the GROVE authors' models converted by ``pose2clip import-reference``, for real CLIP geometry): "kernel",
    whose cosine falls with the distance between two poses' body points; "smooth"'s is nearly flat among arms-up
    poses and blind to a limb's twist, and PPO then settled in whichever arms-up pose it met first
    (docs/grove_rl.md, "Learning demo")"""
    feature_dim: int = 1024
    """width of the synthetic teacher's features (random features: their noise on a cosine is about
    1/sqrt(2 * width))"""
    encoding: str = "amp15_rot6d"
    """Pose2CLIP's input encoding (amp15_euler jumps at +-pi, which an elbow bent past 90 degrees sits on)"""
    hidden: list[int] = field(default_factory=lambda: [256, 1024])
    """Pose2CLIP's hidden widths"""
    fit_epochs: int = 20
    """Pose2CLIP training epochs"""
    total_steps: int = 800_000
    """PPO environment steps"""
    num_envs: int = 64
    """parallel environments"""
    action_cost: float = 1.0
    """weight of the mean squared action in the reward: joints R_V barely sees stay near rest (with the
    kernel teacher the goal outweighs its cost, 2/26 for two shoulders at full reach)"""
    init_log_std: float = -0.5
    """initial log standard deviation of the policy (servo targets: std 0.6 of the range)"""
    min_learning_rate: float = 1e-4
    """floor of PPO's adaptive learning rate (the KL rule drives it to 1e-5 on this task otherwise)"""
    kl_threshold: float = 0.008
    """target KL of PPO's adaptive learning rate"""
    seed: int = 0
    """seed of the shards' motions, Pose2CLIP's fit and PPO"""
    threads: int = 1
    """torch CPU threads of PPO (its small networks lose on more)"""
    fit_threads: int = 2
    """torch CPU threads of the Pose2CLIP fit (the same weights as on one thread, bit for bit; 161 s against
    271 s here on two)"""


def humanoid_motions(sequences: int, frames: int = 50, seed: int = 0, still: float = 0.0) -> list[PoseSequence]:
    """Canonical motions of humanoid15: each from one random joint configuration to another (linear in the joint
    angles), the pelvis upright (:func:`pose2clip.humanoid.body_map.hinge_angles_to_poses`). Each body's hinges are uniform
    within their ranges or, with probability ``still`` per body and motion, at rest throughout: the poses of a
    policy that moves some limbs and holds the rest (arms raised, legs and trunk still), which uniform
    configurations of all 26 hinges almost never show."""
    rng = np.random.default_rng(seed + 7_000_003)
    low, high = np.array([h.low for h in hinges()]), np.array([h.high for h in hinges()])
    body_of = np.array([h.body for h in hinges()])
    bodies = np.unique(body_of)
    blend = np.linspace(0.0, 1.0, frames)[:, None]
    out = []
    for i in range(sequences):
        start, end = rng.uniform(low, high, (2, len(low)))
        if still:
            moving = np.isin(body_of, bodies[rng.random(len(bodies)) >= still])
            start, end = start * moving, end * moving
        out.append(hinge_angles_to_poses(start + blend * (end - start), sequence=f"humanoid15-{i:05d}"))
    return out


def _cpu_seconds() -> float:
    """CPU time of this process and its finished children (user + system)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def run_goal_pose_demo(out: str | os.PathLike, demo: GoalPoseDemo | None = None, progress: bool = False) -> dict:
    """Run the three stages into ``out`` (replaced) and return (and write ``out/summary.json``) the figures."""
    from pose2clip.model.fit import fit
    from pose2clip.model.options import FitOptions
    from pose2clip.testing.synthetic import write_synthetic_shards

    demo = demo or GoalPoseDemo()
    out = Path(out)
    torch.set_num_threads(demo.threads)
    timings: dict[str, dict[str, float]] = {}

    def timed(name: str, fn):
        wall, cpu = time.perf_counter(), _cpu_seconds()
        result = fn()
        timings[name] = {"wall_s": time.perf_counter() - wall, "cpu_s": _cpu_seconds() - cpu}
        return result

    shards = timed("shards", lambda: write_synthetic_shards(
        out / "shards", sequences=demo.sequences, frames=50, shard_rows=10_000, dim=demo.feature_dim, seed=demo.seed,
        motions=humanoid_motions(demo.humanoid_sequences, 50, demo.seed, demo.humanoid_still), teacher=demo.teacher))
    fitted = timed("fit", lambda: fit(shards, out / "pose2clip", FitOptions(
        encoding=demo.encoding, hidden=list(demo.hidden), clusters=100, max_epochs=demo.fit_epochs, batch_size=512,
        lr=2e-3, seed=demo.seed, progress_bar=progress, threads=demo.fit_threads, eval_poses=1000, overwrite=True)))
    torch.set_num_threads(demo.threads)  # the fit set its own
    config = PPOConfig(env="humanoid15_held", reward="semantic", total_steps=demo.total_steps, num_envs=demo.num_envs,
                       num_steps=32, seed=demo.seed, init_log_std=demo.init_log_std, kl_threshold=demo.kl_threshold,
                       min_learning_rate=demo.min_learning_rate, progress_bar=progress)
    args = RewardArgs(goal_pose=demo.goal_pose, pose2clip=str(out / "pose2clip" / "best"),
                      weights=GroveOptions(action_cost=demo.action_cost))
    setup = build_reward(args, config, out / "run")
    result = timed("ppo", lambda: train_from_config(config, out / "run", reward_fn=setup.reward, overwrite=True))

    goal = GoalPose(load_goal_pose(demo.goal_pose))
    from grove_rl.ppo.checkpoint import load_policy

    trained, meta = load_policy(out / "run" / "policy")
    torch.manual_seed(demo.seed)  # the policy train() starts from
    untrained = ActorCritic(meta["obs_dim"], meta["act_dim"], tuple(meta["policy_widths"]), demo.init_log_std)
    before = rollout_pose_errors(untrained, goal, seed=demo.seed + 1).as_dict()
    after = rollout_pose_errors(trained, goal, seed=demo.seed + 1).as_dict()
    summary = {
        "demo": asdict(demo), "timings": timings, "load_average": os.getloadavg(),
        "pose2clip": {k: fitted["best"][k] for k in ("val/cosine", "val/top1")}
        | {"baseline_mean/cosine": fitted["baselines"]["baseline_mean/cosine"], "parameters": fitted["parameters"]},
        "ppo": {"global_step": result.global_step, "steps_per_s": result.history[-1]["steps_per_s"],
                "first_r_v": result.history[0]["r_v"], "last_r_v": result.history[-1]["r_v"],
                "first_expert_per_step": result.history[0]["expert_reward_per_step"],
                "last_expert_per_step": result.history[-1]["expert_reward_per_step"]},
        "untrained": before, "trained": after,
        "ratios": {name: after[name] / before[name] for name in before if "error" in name and before[name]},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


__all__ = ["GoalPoseDemo", "humanoid_motions", "run_goal_pose_demo"]
