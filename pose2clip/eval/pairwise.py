"""Pairwise judgements ("which of the two poses fits the text better?") turned into per-text scores.

The pairwise page (``pose2clip rate --pairwise``) exports a CSV with the header
``rater,text_id,pose_a,pose_b,choice`` (``choice`` ``a`` or ``b``: the pose that fits better).
For each text a Bradley-Terry model is fitted to all raters' judgements of it
(``choix.ilsr_pairwise``, iterative Luce spectral ranking, with a small ridge ``alpha`` so that a
pose that always wins or never wins keeps a finite strength): the pose's log-strength is its
score on that text. ``pose2clip ratings from-pairwise`` writes those scores, min-max scaled to
[0, 1] per text, as a ratings CSV of one rater (``bradley-terry``), which ``pose2clip eval``
reads as its ground truth like any other ratings file (a scale and shift per text leave the
matrix score unchanged).
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
from tyro.conf import Positional, arg

from pose2clip.cli_app import Command

PAIR_HEADER = ("rater", "text_id", "pose_a", "pose_b", "choice")
BT_RATER = "bradley-terry"
DEFAULT_ALPHA = 0.01


def read_pairwise(path: str | os.PathLike, pose_ids: Sequence[str], text_ids: Sequence[str]) -> dict[int, list]:
    """Each text's judgements (text index -> [(winner, loser) pose indices]); ``PoseDataError`` naming
    file, row and field for a bad header, cell count, rater, id, a pose against itself or a choice not a/b."""
    from pose2clip.eval.csvtext import read_csv_text
    from pose2clip.formats.errors import PoseDataError

    path = str(path)
    pose_index = {p: i for i, p in enumerate(pose_ids)}
    text_index = {t: i for i, t in enumerate(text_ids)}
    reader = csv.reader(io.StringIO(read_csv_text(path, "a readable UTF-8 pairwise CSV file"), newline=""))
    header = [c.strip().lower() for c in next(reader, [])]
    if tuple(header) != PAIR_HEADER:
        found = repr(",".join(header)) if header else "an empty file"
        raise PoseDataError(f"{path}, row 1", "header", ",".join(PAIR_HEADER), found)
    out: dict[int, list] = {t: [] for t in range(len(text_ids))}
    for cells in reader:
        row = reader.line_num
        if not any(c.strip() for c in cells):
            continue
        if len(cells) != len(PAIR_HEADER):
            raise PoseDataError(f"{path}, row {row}", "columns", f"{len(PAIR_HEADER)} cells", f"{len(cells)} cells")
        rater, text, a, b, choice = (c.strip() for c in cells)
        if not rater:
            raise PoseDataError(f"{path}, row {row}", "rater", "a rater's name", "an empty cell")
        if text not in text_index:
            raise PoseDataError(f"{path}, row {row}", "text_id", f"one of the {len(text_ids)} text ids",
                                f"unknown id {text!r}")
        for field, pose in (("pose_a", a), ("pose_b", b)):
            if pose not in pose_index:
                raise PoseDataError(f"{path}, row {row}", field, f"one of the {len(pose_ids)} pose ids",
                                    f"unknown id {pose!r}")
        if a == b:
            raise PoseDataError(f"{path}, row {row}", "pose_b", "a pose other than pose_a", repr(b))
        if choice not in ("a", "b"):
            raise PoseDataError(f"{path}, row {row}", "choice", "a or b (the pose that fits better)", repr(choice))
        winner, loser = (a, b) if choice == "a" else (b, a)
        out[text_index[text]].append((pose_index[winner], pose_index[loser]))
    return out


def check_every_text(judgements: dict[int, list], text_ids: Sequence[str], where: str) -> None:
    """Refuse judgements that leave a text without any (its scores would be undefined)."""
    from pose2clip.formats.errors import PoseDataError

    empty = [text_ids[t] for t, pairs in judgements.items() if not pairs]
    if empty:
        raise PoseDataError(where, "text_id", "judgements of every text of the evaluation set",
                            f"none of {empty[0]!r}" + (f" (and {len(empty) - 1} more)" if len(empty) > 1 else ""))


def bradley_terry(judgements: dict[int, list], n_poses: int, alpha: float = DEFAULT_ALPHA) -> np.ndarray:
    """(P, T) each pose's Bradley-Terry log-strength on each text (``choix.ilsr_pairwise``, mean 0 per text)."""
    import choix

    return np.stack([choix.ilsr_pairwise(n_poses, pairs, alpha=alpha) for _, pairs in sorted(judgements.items())],
                    axis=1)


def pairwise_ratings_csv(strengths: np.ndarray, pose_ids: Sequence[str], text_ids: Sequence[str]) -> str:
    """A ratings CSV (one rater, ``bradley-terry``) of the strengths min-max scaled to [0, 1] per text."""
    low, high = strengths.min(axis=0), strengths.max(axis=0)
    scaled = np.where(high > low, (strengths - low) / np.where(high > low, high - low, 1.0), 0.5)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["rater", "pose_id", "text_id", "score"])
    for p, pose in enumerate(pose_ids):
        for t, text in enumerate(text_ids):
            writer.writerow([BT_RATER, pose, text, repr(float(scaled[p, t]))])
    return out.getvalue()


@dataclass
class FromPairwiseArgs:
    """Fit Bradley-Terry scores per text to pairwise judgements and write them as a ratings CSV for `eval`."""

    pairs: Annotated[Positional[list[Path]], arg(metavar="PAIRS")]
    """the pairwise CSVs (rater,text_id,pose_a,pose_b,choice), as the pairwise page exports them"""
    poses: Annotated[Path, arg(metavar="POSES")]
    """evaluation poses (their ids)"""
    texts: Annotated[Path, arg(metavar="TEXTS")]
    """evaluation texts (their ids)"""
    out: Annotated[Path, arg(aliases=("-o",))]
    """the ratings CSV to write"""
    alpha: float = DEFAULT_ALPHA
    """ridge of the Bradley-Terry fit (keeps an always-winning pose finite)"""
    overwrite: bool = False
    """replace an existing OUT"""


def run_from_pairwise(args: FromPairwiseArgs) -> int:
    """Run `pose2clip ratings from-pairwise`."""
    from pose2clip.eval.evalset import load_eval_poses, load_texts
    from pose2clip.formats.atomic import write_text_atomic

    if not args.pairs:
        raise ValueError("PAIRS: expected one or more pairwise CSVs, found none")
    if Path(args.out).exists() and not args.overwrite:
        raise FileExistsError(f"-o {args.out}: exists; pass --overwrite to replace it")
    poses, texts = load_eval_poses(args.poses), load_texts(args.texts)
    judgements: dict[int, list] = {t: [] for t in range(len(texts))}
    for path in args.pairs:
        for t, pairs in read_pairwise(path, poses.ids, texts.ids).items():
            judgements[t] += pairs
    check_every_text(judgements, texts.ids, ", ".join(str(p) for p in args.pairs))
    strengths = bradley_terry(judgements, len(poses), args.alpha)
    write_text_atomic(Path(args.out), pairwise_ratings_csv(strengths, poses.ids, texts.ids))
    print(f"wrote {args.out}: Bradley-Terry scores of {len(poses)} poses x {len(texts)} texts from "
          f"{sum(len(p) for p in judgements.values())} judgements")
    return 0


COMMANDS = (Command("ratings from-pairwise", FromPairwiseArgs, run_from_pairwise),)
