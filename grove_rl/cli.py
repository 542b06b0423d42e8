"""The ``grove`` command: ``grove train``, ``grove play``, ``grove envs``.

    grove train --env ant --reward expert [--task T] [--total-steps N] [--num-envs N] [--seed S] -o RUN_DIR
    grove train --env humanoid15 --reward grove --instruction "raise both arms" --pose2clip CKPT --llm MODEL -o RUN_DIR
    grove train --env humanoid15_held --reward semantic --goal-pose arms_raised --pose2clip CKPT -o RUN_DIR
    grove train --env humanoid15 --physics warp [--physics-device cuda] --num-envs 4096 -o RUN_DIR   # MuJoCo Warp
    grove play RUN_DIR -o out.mp4
    grove envs

``grove train``'s flags are ``PPOConfig``'s fields and ``RewardArgs``'s (``grove_rl.rewards.options``:
the GROVE reward, the LLM, the RDP, the ablations); flags, ``--config FILE``, ``--debug`` and
the exit codes are those of ``pose2clip`` (see :mod:`pose2clip.cli_app`).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

from tyro.conf import Positional, arg

from pose2clip.gl import prepare_gl

# Headless rendering unless MUJOCO_GL says otherwise, chosen before the imports below load mujoco
# (grove_rl.ppo does): `grove play` and `grove train --rv render` render through it.
prepare_gl(default_backend="osmesa")

from grove_rl.ppo.config import PPOConfig  # noqa: E402
from grove_rl.rewards.options import RewardArgs  # noqa: E402
from pose2clip.cli_app import Command, run_app  # noqa: E402

DESCRIPTION = "GROVE rewards and PPO in MuJoCo."


@dataclass
class TrainArgs:
    """Train a policy with PPO; writes progress.csv, curve.png, summary.json and policy/."""

    out: Annotated[Path, arg(aliases=("-o",))]
    """run directory"""
    config: Annotated[PPOConfig, arg(name="")] = field(default_factory=PPOConfig)
    reward_args: Annotated[RewardArgs, arg(name="")] = field(default_factory=RewardArgs)
    threads: int = 1
    """torch CPU threads"""
    overwrite: bool = False
    """replace a run already in OUT (without it, train refuses to write over one)"""


@dataclass
class PlayArgs:
    """Render one episode of a saved policy to a video with MuJoCo's renderer."""

    run_dir: Annotated[Positional[Path], arg(metavar="RUN_DIR")]
    """run directory of `grove train` (or its policy/ folder)"""
    out: Annotated[Path, arg(aliases=("-o",))]
    """video to write (.mp4 or .gif)"""
    max_steps: int | None = None
    """most steps to play (None: the episode length the policy was trained with)"""
    width: int = 480
    """video width in pixels"""
    height: int = 360
    """video height in pixels"""
    seed: int = 0
    """seed of the environment (and of the actions with --stochastic)"""
    stochastic: bool = False
    """sample actions from the policy instead of taking its mean"""
    threads: int = 1
    """torch CPU threads"""


@dataclass
class EnvsArgs:
    """List the embodiments: frames, state tensors, bodies in order, expert tasks."""


def run_train(args: TrainArgs) -> int:
    """Train with PPO and print the run's headline figures."""
    import torch

    from grove_rl.ppo.run_log import check_run_dir
    from grove_rl.runs.reward_setup import build_reward
    from grove_rl.runs.train import train_from_config

    torch.set_num_threads(args.threads)
    check_run_dir(args.out, args.overwrite)  # before any LLM request
    setup = build_reward(args.reward_args, args.config, args.out)
    for note in setup.notes:
        print(f"grove train: {note}")
    result = train_from_config(args.config, args.out, setup.reward, overwrite=args.overwrite, callbacks=setup.callbacks)
    print(f"{args.out}: {result.global_step} steps, reward distance {result.reward_distance:.3f}, "
          f"final expert return {result.final_expert_return:.2f}")
    return 0


def run_play(args: PlayArgs) -> int:
    """Play a saved policy to a video and print what happened."""
    import torch

    from grove_rl.rollouts.video import play

    torch.set_num_threads(args.threads)
    result = play(args.run_dir, args.out, max_steps=args.max_steps, width=args.width, height=args.height,
                  seed=args.seed, deterministic=not args.stochastic)
    ending = "fell" if result.fell else "did not fall"
    print(f"{args.out}: {result.frames} frames, return {result.episode_return:.2f}, "
          f"expert return {result.expert_return:.2f}, {ending}")
    return 0


def run_envs(args: EnvsArgs) -> int:
    """Print every embodiment's description."""
    from grove_rl.envs.embodiments import EMBODIMENTS
    from grove_rl.rewards.describe import describe_embodiment

    print("\n\n".join(describe_embodiment(name) for name in EMBODIMENTS))
    return 0


COMMANDS = (
    Command("train", TrainArgs, run_train),
    Command("play", PlayArgs, run_play),
    Command("envs", EnvsArgs, run_envs),
)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``grove``; returns the exit status."""
    return run_app("grove", DESCRIPTION, COMMANDS, argv)


if __name__ == "__main__":
    sys.exit(main())
