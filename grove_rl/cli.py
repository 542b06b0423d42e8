"""The ``grove`` command: ``grove train``, ``grove play``, ``grove envs``.

    grove train --env ant --reward expert [--task T] [--steps N] [--num-envs N] [--seed S] -o RUN_DIR
    grove play RUN_DIR --video out.mp4
    grove envs
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pose2clip.gl import prepare_gl

REWARDS = ("expert",)


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``grove``."""
    from grove_rl.envs.embodiments import EMBODIMENTS

    parser = argparse.ArgumentParser(prog="grove", description="GROVE rewards and PPO in MuJoCo")
    sub = parser.add_subparsers(dest="command", required=True)

    train = sub.add_parser("train", help="train a policy with PPO")
    train.add_argument("--env", required=True, choices=sorted(EMBODIMENTS), help="embodiment")
    train.add_argument("--reward", default="expert", choices=REWARDS, help="the optimised reward")
    train.add_argument("--task", default=None, help="expert task (default: the embodiment's)")
    train.add_argument("--steps", type=_positive, default=1_000_000, help="environment steps in total")
    train.add_argument("--num-envs", type=_positive, default=64, help="parallel environments")
    train.add_argument("--num-steps", type=_positive, default=32, help="steps per env per rollout")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--lr", type=float, default=None, help="initial learning rate (default: per embodiment)")
    train.add_argument("--threads", type=_positive, default=1, help="torch threads")
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument("-o", "--output", type=Path, required=True, help="run directory")

    play = sub.add_parser("play", help="render a rollout of a saved policy")
    play.add_argument("run_dir", type=Path)
    play.add_argument("--video", type=Path, required=True, help="output .mp4 or .gif")
    play.add_argument("--steps", type=_positive, default=300, help="maximum steps")
    play.add_argument("--width", type=_positive, default=480)
    play.add_argument("--height", type=_positive, default=360)
    play.add_argument("--seed", type=int, default=0)
    play.add_argument("--stochastic", action="store_true", help="sample actions instead of the mean")

    sub.add_parser("envs", help="list embodiments, their bodies and expert tasks")
    return parser


def _train(args: argparse.Namespace) -> None:
    import torch

    from grove_rl.ppo import PPOConfig, train

    torch.set_num_threads(args.threads)
    config = PPOConfig(
        env=args.env, task=args.task, reward=args.reward, total_steps=args.steps, num_envs=args.num_envs,
        num_steps=args.num_steps, seed=args.seed, learning_rate=args.lr, progress_bar=not args.no_progress,
    )
    result = train(config, args.output)
    print(f"{args.output}: {result.global_step} steps, reward distance {result.reward_distance:.3f}, "
          f"final expert return {result.final_expert_return:.2f}")


def _play(args: argparse.Namespace) -> None:
    import torch

    from grove_rl.video import play

    torch.set_num_threads(1)
    result = play(args.run_dir, args.video, max_steps=args.steps, width=args.width, height=args.height,
                  seed=args.seed, deterministic=not args.stochastic)
    ending = "fell" if result.fell else "did not fall"
    print(f"{args.video}: {result.frames} frames, return {result.episode_return:.2f}, "
          f"expert return {result.expert_return:.2f}, {ending}")


def _envs() -> None:
    from grove_rl.envs.describe import describe_embodiment
    from grove_rl.envs.embodiments import EMBODIMENTS

    print("\n\n".join(describe_embodiment(name) for name in EMBODIMENTS))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``grove``; returns the exit status."""
    prepare_gl(default_backend="osmesa")  # headless rendering unless MUJOCO_GL says otherwise
    args = build_parser().parse_args(argv)
    try:
        if args.command == "train":
            _train(args)
        elif args.command == "play":
            _play(args)
        else:
            _envs()
    except (FileNotFoundError, ValueError, KeyError) as error:
        print(f"grove {args.command}: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
