"""The `pose2clip` command: one subcommand per stage of the data flow.

Each module below lists its commands in ``COMMANDS``: a dataclass (its fields are the flags)
and a run function (see :mod:`pose2clip.cli_app`). Adding a command is writing those two and,
for a new module, naming it here. Importing this module imports no torch, Lightning,
open_clip, MuJoCo or Ray: the run functions do, when they run.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

from pose2clip.cli_app import Command, run_app

COMMAND_MODULES: tuple[str, ...] = (
    "pose2clip.dataset.cli",  # data scan, data build
    "pose2clip.render.cli",  # render, shards verify
    "pose2clip.model.cli",  # cluster, fit, import-reference
    "pose2clip.demo",  # demo
    "pose2clip.eval.rate",  # rate
    "pose2clip.eval.ratings_merge",  # ratings merge
    "pose2clip.eval.pairwise",  # ratings from-pairwise
    "pose2clip.eval.cli",  # eval
)

DESCRIPTION = ("GROVE's Pose2CLIP: motion files -> canonical poses -> five-view renders + CLIP features "
               "-> Pose2CLIP model.")


def commands() -> tuple[Command, ...]:
    """Every `pose2clip` command, in the order of the data flow."""
    return tuple(c for name in COMMAND_MODULES for c in importlib.import_module(name).COMMANDS)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `pose2clip` console script; returns the exit status."""
    return run_app("pose2clip", DESCRIPTION, commands(), argv)


if __name__ == "__main__":
    sys.exit(main())
