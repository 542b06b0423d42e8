"""Learning demo: Pose2CLIP (fitted on synthetic-teacher shards) teaches the held humanoid to raise both arms.

One run: writes the shards, fits a small Pose2CLIP, trains PPO on ``humanoid15_held`` with R_V
towards the key pose ``arms_raised`` (``grove_rl.demos.goal_pose``), then prints the errors to the
goal of the untrained and the trained policy, the times (wall and CPU) of each stage and the
machine. The figures recorded in docs/grove_rl.md ("Learning demo") come from this script.

    .venv/bin/python benchmarks/bench_grove_learning.py [-o OUT] [--total-steps 400000] [--encoding amp15_rot6d] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_envs import machine  # noqa: E402  (one machine line for every grove benchmark)

from grove_rl.demos.goal_pose import GoalPoseDemo, run_goal_pose_demo  # noqa: E402


def main() -> None:
    """Run the demo once and print its summary."""
    defaults = GoalPoseDemo()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", type=Path, help="keep the shards, checkpoint and run here (default: a temp dir)")
    parser.add_argument("--total-steps", type=int, default=defaults.total_steps)
    parser.add_argument("--encoding", default=defaults.encoding, choices=("amp15_rot6d", "amp15_euler"))
    parser.add_argument("--action-cost", type=float, default=defaults.action_cost)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--smoke", action="store_true",
                        help="tiny sizes (40 motions, a 1-epoch fit, 2 PPO updates): the path runs, in seconds")
    args = parser.parse_args()
    print(machine())
    demo = GoalPoseDemo(total_steps=args.total_steps, encoding=args.encoding, action_cost=args.action_cost,
                        seed=args.seed)
    if args.smoke:
        demo = replace(demo, sequences=40, humanoid_sequences=10, hidden=[32, 64], fit_epochs=1, total_steps=2 * 64 * 32)
    with tempfile.TemporaryDirectory() as tmp:
        summary = run_goal_pose_demo(args.out or tmp, demo)
    for stage, t in summary["timings"].items():
        print(f"{stage:7s} wall {t['wall_s']:7.1f} s   cpu {t['cpu_s']:7.1f} s")
    print(f"Pose2CLIP: val cosine {summary['pose2clip']['val/cosine']:.4f} (mean-feature baseline "
          f"{summary['pose2clip']['baseline_mean/cosine']:.4f}), {summary['pose2clip']['parameters']} parameters")
    ppo = summary["ppo"]
    print(f"PPO: {ppo['global_step']} steps at {ppo['steps_per_s']:.0f} steps/s; R_V per step {ppo['first_r_v']:.3f} -> "
          f"{ppo['last_r_v']:.3f}; wrists above the head per step (stochastic) {ppo['first_expert_per_step']:.3f} -> "
          f"{ppo['last_expert_per_step']:.3f}")
    for name in summary["untrained"]:
        print(f"{name:26s} untrained {summary['untrained'][name]:7.2f}   trained {summary['trained'][name]:7.2f}")
    print(json.dumps(summary["ratios"]))


if __name__ == "__main__":
    main()
