"""Human ratings: the ratings CSV, the ground-truth matrix, inter-rater agreement and each
rater's test-retest consistency.

The CSV has the header ``rater,pose_id,text_id,score`` and optionally a fifth column
``repeat`` (0 or 1); ``score`` is in [0, 1]. A row with ``repeat`` = 1 is a second showing of
an item the same rater already rated (the rating page repeats some items): it is not a
duplicate, it stays out of the ground truth and gives the rater's test-retest difference.
Rows are numbered as a spreadsheet shows them: the header is row 1.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy.stats import spearmanr

from pose2clip.eval.csvtext import read_csv_text
from pose2clip.formats.errors import PoseDataError

REQUIRED_COLUMNS = ("rater", "pose_id", "text_id", "score")
OPTIONAL_COLUMNS = ("repeat",)
MIN_COMMON_POSES = 3
"""A rater pair's Spearman correlation on a text needs at least this many poses both rated."""


@dataclass(frozen=True)
class Ratings:
    """The ratings of one CSV file, laid out on the evaluation set's poses and texts.

    Attributes:
        path: the CSV file.
        pose_ids, text_ids: the rows and columns of every matrix (the evaluation set's order).
        raters: the raters, in the order they first appear in the file.
        per_rater: (R, P, T) each rater's first rating of each item; NaN where not rated.
        repeats: (R, P, T) the rating of the item's second showing; NaN where not repeated.
        ground_truth: (P, T) the mean over the raters who rated each item (first showings).
        counts: (P, T) how many raters rated each item.
        rows: (R, P, T) the CSV row of each first rating (the header is row 1); 0 where not rated.
    """

    path: str
    pose_ids: list[str]
    text_ids: list[str]
    raters: list[str]
    per_rater: np.ndarray
    repeats: np.ndarray
    ground_truth: np.ndarray
    counts: np.ndarray
    rows: np.ndarray

    def retest(self) -> dict[str, tuple[float, int]]:
        """Each rater with repeated items -> (mean absolute difference first vs second showing, items)."""
        out = {}
        for r, rater in enumerate(self.raters):
            shown_twice = ~np.isnan(self.repeats[r])
            if shown_twice.any():
                diff = np.abs(self.per_rater[r][shown_twice] - self.repeats[r][shown_twice])
                out[rater] = (float(diff.mean()), int(shown_twice.sum()))
        return out


@dataclass(frozen=True)
class Agreement:
    """Inter-rater agreement of a set of ratings, and each rater's self-consistency.

    Attributes:
        n_raters: how many raters.
        spearman_per_text: (T,) mean Spearman correlation over rater pairs of their ratings of
            the poses for each text (NaN where no pair rated ``MIN_COMMON_POSES`` poses in common
            with both varying).
        mean_spearman: the mean of ``spearman_per_text`` over the texts where it is defined.
        krippendorff_alpha: Krippendorff's alpha, interval metric, over all (pose, text) items.
        retest: rater -> (mean absolute test-retest difference, repeated items); see
            :meth:`Ratings.retest`.
    """

    n_raters: int
    spearman_per_text: np.ndarray
    mean_spearman: float
    krippendorff_alpha: float
    retest: dict[str, tuple[float, int]]


def _fail(path: str, row: int | None, field: str, expected: str, found: str) -> PoseDataError:
    where = f"{path}, row {row}" if row is not None else path
    return PoseDataError(where, field, expected, found)


def _read_header(path: str, reader) -> dict[str, int]:
    header = next(reader, None)
    while header is not None and not any(cell.strip() for cell in header):  # blank lines before the header
        header = next(reader, None)
    expected = f"the header {','.join(REQUIRED_COLUMNS)} (optionally ,{','.join(OPTIONAL_COLUMNS)})"
    if header is None:
        raise _fail(path, None, "header", expected, "an empty file")
    names = [cell.strip().lower() for cell in header]  # a header in capitals (RATER,POSE_ID,...) is the same header
    row = reader.line_num
    for name in names:
        if names.count(name) > 1:
            raise _fail(path, row, name, f"{expected}, each column once", f"column {name!r} {names.count(name)} times")
        if name not in REQUIRED_COLUMNS + OPTIONAL_COLUMNS:
            raise _fail(path, row, name, expected, f"an extra column {name!r}")
    missing = [name for name in REQUIRED_COLUMNS if name not in names]
    if missing:
        raise _fail(path, row, missing[0], expected, f"no column {missing[0]!r} (header {','.join(names)})")
    return {name: i for i, name in enumerate(names)}


def _parse_score(path: str, row: int, text: str) -> float:
    expected = "a number in [0, 1]"
    try:
        value = float(text)
    except ValueError:
        raise _fail(path, row, "score", expected, repr(text)) from None
    if not math.isfinite(value) or not 0.0 <= value <= 1.0:
        raise _fail(path, row, "score", expected, repr(text))
    return value


@dataclass(frozen=True)
class RatingRow:
    """One row of a ratings CSV as written: who rated which item how, on which showing, on which row."""

    rater: str
    pose_id: str
    text_id: str
    score: float
    repeat: bool
    row: int


def read_rating_rows(path: str | os.PathLike) -> list[RatingRow]:
    """The rows of a ratings CSV, each checked on its own (header, cell count, rater, score, repeat).

    Ids are not checked against an evaluation set and duplicates are not looked for here
    (:func:`read_ratings` does both). Errors are :class:`PoseDataError` naming file, row and field.
    """
    path = str(path)
    content = read_csv_text(path, "a readable UTF-8 ratings CSV file")
    reader = csv.reader(io.StringIO(content, newline=""))
    columns = _read_header(path, reader)
    rows = []
    for cells in reader:
        row = reader.line_num
        if not any(cell.strip() for cell in cells):
            continue
        if len(cells) != len(columns):
            raise _fail(path, row, "columns", f"{len(columns)} cells ({','.join(columns)})", f"{len(cells)} cells")
        value = {name: cells[i].strip() for name, i in columns.items()}
        if not value["rater"]:
            raise _fail(path, row, "rater", "a rater's name", "an empty cell")
        score = _parse_score(path, row, value["score"])
        repeat = value.get("repeat", "0")
        if repeat not in ("0", "1"):
            raise _fail(path, row, "repeat", "0 or 1", repr(repeat))
        rows.append(RatingRow(value["rater"], value["pose_id"], value["text_id"], score, repeat == "1", row))
    return rows


def read_ratings(path: str | os.PathLike, pose_ids: Sequence[str], text_ids: Sequence[str]) -> Ratings:
    """Read a ratings CSV onto the evaluation set's ``pose_ids`` x ``text_ids``.

    Every problem raises a :class:`PoseDataError` naming the file, the row and the field: an
    empty file, a missing or extra header column, a row with too few or too many cells, an
    empty rater, an unknown pose or text id, a score that is not a number in [0, 1], a
    ``repeat`` other than 0/1, the same (rater, pose_id, text_id) twice (per showing), a
    repeat without a first showing, and a pose or text, or a (pose, text) item, that nobody rated.
    """
    path = str(path)
    pose_index = {p: i for i, p in enumerate(pose_ids)}
    text_index = {t: i for i, t in enumerate(text_ids)}
    if len(pose_index) != len(pose_ids) or len(text_index) != len(text_ids):
        raise ValueError(f"{path}: expected distinct pose and text ids of the evaluation set, found repeated ids")
    first: dict[tuple[str, int, int], tuple[float, int]] = {}  # (rater, pose, text) -> (score, row)
    second: dict[tuple[str, int, int], tuple[float, int]] = {}
    raters: dict[str, int] = {}
    for r in read_rating_rows(path):
        if r.pose_id not in pose_index:
            raise _fail(path, r.row, "pose_id", f"one of the evaluation set's {len(pose_ids)} pose ids",
                        f"unknown id {r.pose_id!r}")
        if r.text_id not in text_index:
            raise _fail(path, r.row, "text_id", f"one of the evaluation set's {len(text_ids)} text ids",
                        f"unknown id {r.text_id!r}")
        key = (r.rater, pose_index[r.pose_id], text_index[r.text_id])
        seen = second if r.repeat else first
        if key in seen:
            showing = "a repeat (repeat=1)" if r.repeat else "a first rating"
            raise _fail(path, r.row, "rater,pose_id,text_id", f"{showing} of each item once per rater",
                        f"a duplicate of row {seen[key][1]} ({r.rater}, {r.pose_id}, {r.text_id})")
        seen[key] = (r.score, r.row)
        raters.setdefault(r.rater, len(raters))
    if not first:
        raise _fail(path, None, "rows", "at least one rating below the header", "none")
    for key, (_, row) in second.items():
        if key not in first:
            raise _fail(path, row, "repeat", "a repeat of an item the rater also rated with repeat=0",
                        f"no first rating of ({key[0]}, {pose_ids[key[1]]}, {text_ids[key[2]]})")

    shape = (len(raters), len(pose_ids), len(text_ids))
    per_rater, repeats = np.full(shape, np.nan), np.full(shape, np.nan)
    rows = np.zeros(shape, np.int64)
    for target, entries in ((per_rater, first), (repeats, second)):
        for (rater, p, t), (score, _) in entries.items():
            target[raters[rater], p, t] = score
    for (rater, p, t), (_, row) in first.items():
        rows[raters[rater], p, t] = row
    counts = (~np.isnan(per_rater)).sum(axis=0)
    for axis, ids, field in ((1, pose_ids, "pose_id"), (0, text_ids, "text_id")):
        unrated = np.flatnonzero(counts.sum(axis=axis) == 0)
        if len(unrated):
            raise _fail(path, None, field, f"at least one rating of every {field[:-3]} of the evaluation set",
                        f"none of {ids[unrated[0]]!r}"
                        + (f" (and {len(unrated) - 1} more)" if len(unrated) > 1 else ""))
    empty = np.argwhere(counts == 0)
    if len(empty):
        p, t = empty[0]
        raise _fail(path, None, "score", "a rating of every (pose, text) item from at least one rater",
                    f"none of pose {pose_ids[p]!r} with text {text_ids[t]!r}"
                    + (f" (and {len(empty) - 1} more items)" if len(empty) > 1 else ""))
    return Ratings(path, list(pose_ids), list(text_ids), list(raters), per_rater, repeats,
                   np.nanmean(per_rater, axis=0), counts, rows)


def check_ground_truth_varies(ratings: Ratings) -> None:
    """Refuse ratings whose mean rating of some text is the same for every pose.

    The score min-max normalises each text's column over the poses, which a constant column
    cannot be: a ``PoseDataError`` names the file, the text's rows and the field ``score``.
    """
    g = ratings.ground_truth
    constant = np.flatnonzero(np.ptp(g, axis=0) == 0)
    if len(constant):
        t = constant[0]
        rows = np.sort(ratings.rows[:, :, t][ratings.rows[:, :, t] > 0])
        listed = ", ".join(str(r) for r in rows[:6]) + (f", ... ({len(rows)} rows)" if len(rows) > 6 else "")
        raise _fail(ratings.path, None, "score",
                    f"ratings of text {ratings.text_ids[t]!r} that differ between poses (the score min-max "
                    "normalises each text's column over the poses)",
                    f"every pose's mean rating at {g[0, t]:g} (rows {listed})"
                    + (f"; {len(constant) - 1} more such texts" if len(constant) > 1 else ""))


def krippendorff_alpha(data: np.ndarray) -> float:
    """Krippendorff's alpha with the interval metric, from its definition.

    ``data`` is (raters, units) with NaN where a rater gave no value. Only units with two or
    more values are pairable; with n pairable values in all, m_u in unit u,

        D_o = 1/n * sum_u 1/(m_u - 1) * sum_{i != j in u} (v_i - v_j)^2
        D_e = 1/(n (n - 1)) * sum_{c != k over all pairable values} (v_c - v_k)^2
        alpha = 1 - D_o / D_e

    (the pair sums in closed form: sum_{i != j} (v_i - v_j)^2 = 2 (m sum v^2 - (sum v)^2)).
    NaN when fewer than two values are pairable or every pairable value is the same.
    """
    values = np.asarray(data, dtype=np.float64)
    if values.ndim != 2:
        raise ValueError(f"krippendorff_alpha: expected a (raters, units) array, found shape {values.shape}")
    present = ~np.isnan(values)
    m = present.sum(axis=0)
    pairable = m >= 2
    if not pairable.any():
        return float("nan")
    v = np.where(present, values, 0.0)[:, pairable]
    m = m[pairable]
    s1, s2 = v.sum(axis=0), (v**2).sum(axis=0)
    n = m.sum()
    observed = (2.0 * (m * s2 - s1**2) / (m - 1)).sum() / n
    expected = 2.0 * (n * s2.sum() - s1.sum() ** 2) / (n * (n - 1))
    return float(1.0 - observed / expected) if expected > 0 else float("nan")


def pairwise_spearman(per_rater: np.ndarray) -> np.ndarray:
    """(T,) for each text, the mean Spearman correlation over rater pairs of their (R, P, T) ratings.

    A pair counts on a text when both rated at least ``MIN_COMMON_POSES`` of its poses and
    neither gave them all the same score; a text with no such pair is NaN.
    """
    n_raters, _, n_texts = per_rater.shape
    out = np.full(n_texts, np.nan)
    for t in range(n_texts):
        rhos = []
        for a, b in combinations(range(n_raters), 2):
            x, y = per_rater[a, :, t], per_rater[b, :, t]
            both = ~np.isnan(x) & ~np.isnan(y)
            if both.sum() < MIN_COMMON_POSES or np.ptp(x[both]) == 0 or np.ptp(y[both]) == 0:
                continue
            rhos.append(spearmanr(x[both], y[both]).statistic)
        if rhos:
            out[t] = float(np.mean(rhos))
    return out


def agreement(ratings: Ratings) -> Agreement:
    """Inter-rater agreement (pairwise Spearman per text, Krippendorff's alpha) and test-retest."""
    per_text = pairwise_spearman(ratings.per_rater)
    defined = per_text[~np.isnan(per_text)]
    n_raters = len(ratings.raters)
    return Agreement(
        n_raters=n_raters,
        spearman_per_text=per_text,
        mean_spearman=float(defined.mean()) if len(defined) else float("nan"),
        krippendorff_alpha=krippendorff_alpha(ratings.per_rater.reshape(n_raters, -1)),
        retest=ratings.retest(),
    )

