"""The evaluation set: poses and texts to rate, their files, loaders and the shipped set's build.

Two files (docs/eval.md, "The evaluation set"):

- POSES: a canonical pose file (``pose2clip.formats.posefile``) in which every pose is its own
  one-frame sequence; the pose id is the sequence name (``key/arms_raised``, ``cmu/test@0115``).
- TEXTS: a UTF-8 CSV with the header ``text_id,text,group``, one text a row (group ``paper``,
  ``challenge`` or another name).

Ids (pose and text) are at most ``MAX_ID_LENGTH`` characters of letters, digits and
``_ . - @ / : +``, starting with a letter or digit, unique in their file: they appear in the
ratings CSV and the rating page. Bad files raise ``PoseDataError`` naming the file, the field
and, for the CSV, the line.

The shipped set (``datasets/eval/`` of the checkout) is written by ``build_eval_set``
(``python -m pose2clip.eval.evalset``): the key poses of ``pose2clip.sources.key_poses``, then
``CMU_FRAMES`` frames of the shipped CMU take, and the texts of ``EVAL_TEXTS``.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import re
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pose2clip.checkout import find_in_checkout
from pose2clip.eval.csvtext import has_visible_character, read_csv_text
from pose2clip.formats.atomic import write_text_atomic
from pose2clip.formats.canonical import POSE_FIELDS, PoseSequence, root_height
from pose2clip.formats.errors import PoseDataError
from pose2clip.formats.posefile import load_pose_file, save_pose_file
from pose2clip.sources.key_poses import key_poses

TEXT_HEADER = ("text_id", "text", "group")
MAX_ID_LENGTH = 64
_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-@/:+]*")
ID_RULE = f"an id of at most {MAX_ID_LENGTH} letters, digits and _.-@/:+ starting with a letter or digit"

EVAL_DIR = Path("datasets") / "eval"
"""Where the shipped evaluation set lies in a source checkout (the wheel does not carry datasets/)."""
POSES_FILE, TEXTS_FILE = "poses.npz", "texts.csv"
CMU_SAMPLE = Path("datasets") / "sample" / "cmu_test.npz"
"""The shipped CMU take (canonical pose file), the source of the set's CMU frames."""
CMU_FRAMES = 24
"""How many frames of the CMU take the shipped set holds (see ``spread_frames``)."""

EVAL_TEXTS: tuple[tuple[str, str, str], ...] = (
    # The instructions of the paper's tasks that a person can act out (grove_rl's expert tasks,
    # grove_rl/rewards/expert.py, less the cart-pole's), and its humanoid's "raise both arms".
    ("raise_both_arms", "a person raising both arms", "paper"),
    ("bow", "a person bowing at a right angle", "paper"),
    ("walk_forward", "a person walking forward", "paper"),
    ("run_forward", "a person running forward", "paper"),
    ("walk_sideways", "a person walking sideways", "paper"),
    ("jump_up", "a person jumping up", "paper"),
    # The paper's challenge set as issue 10 lists it ...
    ("jump_rope", "a person jumping rope", "challenge"),
    ("walk_sipping_water", "a person walking while sipping water", "challenge"),
    ("swim", "a person swimming with two arms", "challenge"),
    ("throw_ball", "a person throwing a ball", "challenge"),
    ("hurrah", "a person cheering hurrah with two arms", "challenge"),
    ("jump_in_place", "a person jumping in place", "challenge"),
    # ... and ours: one text per kind of key pose, and near pairs that only a pose's detail separates.
    ("kick_ball", "a person kicking a ball", "challenge"),
    ("squat", "a person squatting down", "challenge"),
    ("stand_on_one_leg", "a person standing on one leg", "challenge"),
    ("cross_arms", "a person crossing their arms over the chest", "challenge"),
    ("hands_on_hips", "a person putting their hands on their hips", "challenge"),
    ("t_pose", "a person standing in a T-pose", "challenge"),
    ("wave", "a person waving hello", "challenge"),
    ("sit_on_ground", "a person sitting on the ground", "challenge"),
    ("lunge", "a person doing a lunge", "challenge"),
    ("reach_forward", "a person reaching forward", "challenge"),
    ("raise_one_arm", "a person raising one arm", "challenge"),
)
"""The shipped texts ``(text_id, text, group)``: each says what a picture shows, "a person" + an -ing phrase."""


@dataclass
class EvalPoses:
    """The poses of an evaluation set, in file order.

    Attributes:
        ids: the pose ids (the sequence names).
        poses: canonical fields ``root_orient (P,3)``, ``body_pose (P,21,3)``, ``hand_pose
            (P,30,3)``, ``transl (P,3)``, ``betas (P,10)`` (float32) and ``root_height (P,)``.
        path: the file they were read from (None when built in memory).
    """

    ids: list[str]
    poses: dict[str, np.ndarray]
    path: Path | None = None

    def __len__(self) -> int:
        return len(self.ids)


@dataclass
class EvalTexts:
    """The texts of an evaluation set, in file order: ``ids``, ``texts`` and ``groups`` (lists of str), and
    where they were read (``path``, ``lines``)."""

    ids: list[str]
    texts: list[str]
    groups: list[str]
    path: Path | None = None
    lines: list[int] | None = None
    """the line of the file each text stands on (None when built in memory)"""

    def __len__(self) -> int:
        return len(self.ids)


def check_id(path: str | os.PathLike, field: str, value: str, where: str) -> None:
    """Refuse an id that breaks ``ID_RULE``; ``where`` says where it stands (``"on line 3"``)."""
    if not (len(value) <= MAX_ID_LENGTH and _ID.fullmatch(value)):
        raise PoseDataError(str(path), field, ID_RULE, f"{value!r} {where}")


def _check_unique(path: str | os.PathLike, field: str, ids: Sequence[str], where: Sequence[str]) -> None:
    """Refuse an id that appears twice; ``where[i]`` says where ``ids[i]`` stands."""
    first: dict[str, int] = {}
    for i, value in enumerate(ids):
        if value in first:
            raise PoseDataError(str(path), field, "unique ids", f"{value!r} {where[i]}, already {where[first[value]]}")
        first[value] = i


def _check_sequences(path: str | os.PathLike, ids: Sequence[str], sequences: Sequence[PoseSequence]) -> None:
    """Every id well-formed and unique, every sequence one frame."""
    where = [f"in sequence {i}" for i in range(len(ids))]
    for value, place in zip(ids, where):
        check_id(path, "sequence_names", value, place)
    _check_unique(path, "sequence_names", ids, where)
    for i, seq in enumerate(sequences):
        if len(seq) != 1:
            raise PoseDataError(str(path), "sequence_index", "one frame per pose (sequence)",
                                f"{len(seq)} frames in sequence {i} ({ids[i]!r})")


def write_eval_poses(path: str | os.PathLike, ids: Sequence[str], sequences: Sequence[PoseSequence]) -> Path:
    """Write one-frame canonical sequences as an evaluation POSES file, ``ids[i]`` naming ``sequences[i]``."""
    if len(ids) != len(sequences):
        raise ValueError(f"{path}: {len(ids)} ids for {len(sequences)} sequences")
    if not ids:
        raise ValueError(f"{path}: no poses to write")
    _check_sequences(path, ids, sequences)
    return save_pose_file(path, [replace(seq, sequence=name) for name, seq in zip(ids, sequences)])


def load_eval_poses(path: str | os.PathLike) -> EvalPoses:
    """Read an evaluation POSES file; raise PoseDataError on a bad file, id or sequence length."""
    path = Path(path)
    sequences = load_pose_file(path)
    ids = [seq.sequence for seq in sequences]
    _check_sequences(path, ids, sequences)
    poses = {name: np.concatenate([getattr(seq, name) for seq in sequences]) for name in POSE_FIELDS}
    poses["root_height"] = root_height(poses["transl"])
    return EvalPoses(ids, poses, path)


def _check_texts(path: str | os.PathLike, rows: Sequence[tuple[str, str, str]], lines: Sequence[int]) -> None:
    """Every text id well-formed and unique, every text and group non-empty (groups are ids too)."""
    if not rows:
        raise PoseDataError(str(path), "rows", "at least one text", "none")
    where = [f"on line {n}" for n in lines]
    for (text_id, text, group), place in zip(rows, where):
        check_id(path, "text_id", text_id, place)
        if not text.strip():
            raise PoseDataError(str(path), "text", "a non-empty text", f"{text!r} {place}")
        if text != text.strip() or "\n" in text or "\r" in text:
            raise PoseDataError(str(path), "text", "one line, no spaces around it", f"{text!r} {place}")
        if not has_visible_character(text):
            raise PoseDataError(str(path), "text", "a text with a visible character (not only zero-width or "
                                "format characters)", f"{text!r} {place}")
        if any(unicodedata.category(c) == "Cc" for c in text):
            raise PoseDataError(str(path), "text", "a text without control characters", f"{text!r} {place}")
        check_id(path, "group", group, place)
    _check_unique(path, "text_id", [r[0] for r in rows], where)


def write_texts(path: str | os.PathLike, ids: Sequence[str], texts: Sequence[str], groups: Sequence[str]) -> Path:
    """Write an evaluation TEXTS file (``text_id,text,group``; quoted where a text needs it), atomically."""
    path = Path(path)
    if not len(ids) == len(texts) == len(groups):
        raise ValueError(f"{path}: {len(ids)} ids, {len(texts)} texts and {len(groups)} groups")
    rows = list(zip(ids, texts, groups))
    _check_texts(path, rows, range(2, len(rows) + 2))
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(TEXT_HEADER)
    writer.writerows(rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, out.getvalue())
    return path


def load_texts(path: str | os.PathLike) -> EvalTexts:
    """Read an evaluation TEXTS file; raise PoseDataError naming the file, the field and the line."""
    path = Path(path)
    content = read_csv_text(path, "a texts CSV file")
    reader = csv.reader(io.StringIO(content, newline=""), strict=True)
    try:
        header = next(reader, None)
        if header is None:
            raise PoseDataError(str(path), "header", ",".join(TEXT_HEADER), "an empty file")
        if tuple(h.strip().lower() for h in header) != TEXT_HEADER:  # TEXT_ID,TEXT,GROUP is the same header
            raise PoseDataError(str(path), "header", ",".join(TEXT_HEADER), f"{','.join(header)!r} on line 1")
        rows, lines = [], []
        for row in reader:
            if not any(cell.strip() for cell in row):
                continue  # a blank line
            if len(row) != len(TEXT_HEADER):
                raise PoseDataError(str(path), "row", f"{len(TEXT_HEADER)} fields ({','.join(TEXT_HEADER)})",
                                    f"{len(row)} on line {reader.line_num}")
            rows.append(tuple(cell.strip() for cell in row))
            lines.append(reader.line_num)
    except csv.Error as error:
        raise PoseDataError(str(path), "row", "well-formed CSV", f"{error} on line {reader.line_num}") from None
    _check_texts(path, rows, lines)
    return EvalTexts([r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows], path, lines)


def spread_frames(length: int, count: int) -> np.ndarray:
    """Indices of ``count`` frames spread over ``length``: the middle frame of each of ``count`` equal parts.

    Frame ``floor((k + 1/2) * length / count)`` for k = 0 .. count-1 (all frames when ``count >= length``).
    """
    if length < 1 or count < 1:
        raise ValueError(f"need at least one frame and one pick, got length {length}, count {count}")
    count = min(count, length)
    return ((np.arange(count) + 0.5) * length / count).astype(np.int64)


def frame_id(seq: PoseSequence, row: int) -> str:
    """The pose id ``SOURCE/SEQUENCE@FRAME`` of one row of a sequence (FRAME: its original index, 4+ digits)."""
    return f"{seq.source}/{seq.sequence}@{int(seq.frame[row]):04d}"


def build_eval_set(out_dir: str | os.PathLike, sample: str | os.PathLike | None = None,
                   cmu_frames: int = CMU_FRAMES) -> dict[str, Path]:
    """Write the evaluation set into ``out_dir``: ``poses.npz`` and ``texts.csv``; return their paths.

    Poses: every key pose (``key/NAME``, in ``KEY_POSE_NAMES`` order), then ``cmu_frames``
    frames of the CMU take ``sample`` (default: the checkout's ``datasets/sample/cmu_test.npz``)
    picked by ``spread_frames`` (``cmu/test@FRAME``). Texts: ``EVAL_TEXTS``. The same inputs give
    the same bytes.
    """
    out_dir = Path(out_dir)
    sample = Path(sample) if sample is not None else find_in_checkout(
        CMU_SAMPLE, __file__, "the CMU sample", "pass --sample PATH")
    sequences = key_poses()
    ids = [seq.sequence for seq in sequences]
    for take in load_pose_file(sample):
        for row in spread_frames(len(take), cmu_frames):
            sequences.append(take.take(np.array([row])))
            ids.append(frame_id(take, row))
    poses = write_eval_poses(out_dir / POSES_FILE, ids, sequences)
    text_ids, texts, groups = (list(column) for column in zip(*EVAL_TEXTS))
    return {"poses": poses, "texts": write_texts(out_dir / TEXTS_FILE, text_ids, texts, groups)}


def shipped_eval_set(start: str | os.PathLike | None = None) -> tuple[Path, Path]:
    """The POSES and TEXTS files of the source checkout's ``datasets/eval/`` (see ``find_in_checkout``)."""
    start = None if start is None else Path(start)
    where = find_in_checkout(EVAL_DIR / POSES_FILE, __file__, "the evaluation set", "pass POSES and TEXTS", start)
    return where, where.with_name(TEXTS_FILE)


def main(argv: list[str] | None = None) -> None:
    """Command line: (re)write the shipped evaluation set and print what it holds."""
    parser = argparse.ArgumentParser(description="Write the evaluation set (poses.npz, texts.csv).")
    parser.add_argument("-o", "--out", type=Path, default=None,
                        help="output folder (default: datasets/eval of the checkout)")
    parser.add_argument("--sample", type=Path, default=None, help=f"the CMU take (default: {CMU_SAMPLE})")
    args = parser.parse_args(argv)
    out = args.out or find_in_checkout(Path("datasets"), __file__, "the datasets folder", "pass --out DIR") / "eval"
    paths = build_eval_set(out, args.sample)
    poses, texts = load_eval_poses(paths["poses"]), load_texts(paths["texts"])
    groups = {g: texts.groups.count(g) for g in dict.fromkeys(texts.groups)}
    print(f"wrote {paths['poses']} ({len(poses)} poses, {paths['poses'].stat().st_size / 1024:.0f} KiB) and "
          f"{paths['texts']} ({len(texts)} texts: {', '.join(f'{n} {g}' for g, n in groups.items())})")


if __name__ == "__main__":
    main()
