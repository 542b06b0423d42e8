"""`pose2clip ratings merge A.csv B.csv ... -o all.csv`: join the raters' exported files into one.

Each file is read as a ratings CSV (:func:`pose2clip.eval.ratings.read_rating_rows`: header,
cells, rater, score, repeat checked row by row). The same item (rater, pose_id, text_id) on the
same showing (``repeat``) twice, in one file or across files, is a conflict: every conflict is
printed, one line each, naming both places, and nothing is written (exit 2). Otherwise the rows
are written in file order under one header ``rater,pose_id,text_id,score,repeat``, atomically.
"""

from __future__ import annotations

import csv
import io
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

from tyro.conf import Positional, arg

from pose2clip.cli_app import Command

MERGED_HEADER = ("rater", "pose_id", "text_id", "score", "repeat")


def merge_conflicts(paths: list[Path]) -> tuple[list, list[str]]:
    """The rows of every file in order and the conflicts (one line each) among them."""
    from pose2clip.eval.ratings import read_rating_rows

    rows, conflicts = [], []
    seen: dict[tuple[str, str, str, bool], tuple[Path, int, float]] = {}
    for path in paths:
        for r in read_rating_rows(path):
            key = (r.rater, r.pose_id, r.text_id, r.repeat)
            if key in seen:
                where, row, score = seen[key]
                same = "the same score" if score == r.score else f"score {score:g} there, {r.score:g} here"
                conflicts.append(f"{path}, row {r.row}: field 'rater,pose_id,text_id': expected each item once per "
                                 f"rater and showing, found ({r.rater}, {r.pose_id}, {r.text_id}"
                                 f"{', repeat' if r.repeat else ''}) already at {where}, row {row} ({same})")
                continue
            seen[key] = (path, r.row, r.score)
            rows.append(r)
    return rows, conflicts


def merged_csv(rows: list) -> str:
    """The merged file's text: one header, the rows (scores as read, ``repeat`` 0/1)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(MERGED_HEADER)
    writer.writerows([r.rater, r.pose_id, r.text_id, repr(r.score), int(r.repeat)] for r in rows)
    return out.getvalue()


@dataclass
class MergeArgs:
    """Join raters' ratings CSVs into one; every conflict is one line and nothing is written."""

    files: Annotated[Positional[list[Path]], arg(metavar="RATINGS")]
    """the ratings CSVs to join (rater,pose_id,text_id,score[,repeat], as the rating page exports them)"""
    out: Annotated[Path, arg(aliases=("-o",))]
    """the merged ratings CSV"""
    overwrite: bool = False
    """replace an existing OUT"""


def run_merge(args: MergeArgs) -> int:
    """Run `pose2clip ratings merge`: check, print conflicts or write OUT."""
    from pose2clip.formats.atomic import write_text_atomic

    out = Path(args.out)
    if not args.files:
        raise ValueError("RATINGS: expected one or more ratings CSVs to join, found none")
    if out.is_dir():
        raise ValueError(f"-o {out}: expected a file, found a folder")
    if out.exists() and not args.overwrite:
        raise FileExistsError(f"-o {out}: exists; pass --overwrite to replace it")
    if any(Path(p).resolve() == out.resolve() for p in args.files):
        raise ValueError(f"-o {out}: expected a new file, found one of the inputs")
    rows, conflicts = merge_conflicts([Path(p) for p in args.files])
    for line in conflicts:
        print(f"pose2clip ratings merge: conflict: {line}", file=sys.stderr)
    if conflicts:
        raise ValueError(f"{len(conflicts)} conflicting rows (above); nothing written to {out}")
    os.makedirs(out.parent, exist_ok=True)
    write_text_atomic(out, merged_csv(rows))
    raters = len({r.rater for r in rows})
    print(f"wrote {out}: {len(rows)} ratings of {raters} raters from {len(args.files)} files")
    return 0


COMMANDS = (Command("ratings merge", MergeArgs, run_merge),)
