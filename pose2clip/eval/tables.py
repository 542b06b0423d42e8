"""The score table for a paper: ``scores.csv`` (every figure, one row per method) and ``scores.tex``
(a booktabs table: score with interval, chance, normalised score, rank agreement, rank), both made
from the report's data (:func:`pose2clip.eval.report.report_data`), so ``report.json`` alone can
make them again."""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pose2clip.formats.atomic import write_text_atomic

CSV_COLUMNS = (
    "rank", "method", "score", "score_low", "score_high", "score_interval_method",
    "two_level_low", "two_level_high", "chance_mean", "chance_low", "chance_high", "p_vs_chance",
    "normalized", "normalized_low", "normalized_high", "ceiling", "ceiling_method",
    "spearman", "spearman_low", "spearman_high", "kendall_tau_b", "kendall_low", "kendall_high",
    "preference_accuracy", "preference_low", "preference_high", "better_than", "paper_score",
)
"""The columns of ``scores.csv``; an empty cell is a figure the run has not got (no ceiling with one rater)."""

_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def latex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters escaped (``sim_render`` -> ``sim\\_render``)."""
    return "".join(_LATEX_SPECIAL.get(c, c) for c in str(text))


def _get(data: Mapping[str, Any] | None, *keys: Any) -> Any:
    for key in keys:
        if data is None:
            return None
        data = data[key] if isinstance(key, int) else data.get(key)
    return data


def score_rows(data: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One dict per method (``CSV_COLUMNS``), in rank order when the run has a ranking, else as scored."""
    ranking, ceiling = data.get("ranking"), data.get("ceiling")
    order = ranking["order"] if ranking else list(data["methods"])
    rows = []
    for rank, name in enumerate(order, 1):
        m = data["methods"][name]
        chance, norm, ra = m.get("chance"), m.get("normalized_score"), m.get("rank_agreement")
        rows.append({
            "rank": rank if ranking else None, "method": name, "score": m["score"],
            "score_low": m["interval"][0], "score_high": m["interval"][1],
            "score_interval_method": m["interval_method"],
            "two_level_low": _get(ranking, "scores", name, "interval", 0),
            "two_level_high": _get(ranking, "scores", name, "interval", 1),
            "chance_mean": _get(chance, "mean"), "chance_low": _get(chance, "range", 0),
            "chance_high": _get(chance, "range", 1), "p_vs_chance": _get(chance, "p_value"),
            "normalized": _get(norm, "value"), "normalized_low": _get(norm, "interval", 0),
            "normalized_high": _get(norm, "interval", 1), "ceiling": _get(ceiling, "value"),
            "ceiling_method": _get(ceiling, "method"),
            "spearman": _get(ra, "spearman", "value"), "spearman_low": _get(ra, "spearman", "interval", 0),
            "spearman_high": _get(ra, "spearman", "interval", 1),
            "kendall_tau_b": _get(ra, "kendall_tau_b", "value"),
            "kendall_low": _get(ra, "kendall_tau_b", "interval", 0),
            "kendall_high": _get(ra, "kendall_tau_b", "interval", 1),
            "preference_accuracy": _get(ra, "preference_accuracy", "value"),
            "preference_low": _get(ra, "preference_accuracy", "interval", 0),
            "preference_high": _get(ra, "preference_accuracy", "interval", 1),
            "better_than": ";".join(_get(ranking, "better_than", name) or []),
            "paper_score": m.get("paper_score"),
        })
    return rows


def _csv_cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return repr(value) if isinstance(value, float) else str(value)


def scores_csv(data: Mapping[str, Any]) -> str:
    """The text of ``scores.csv``: the header ``CSV_COLUMNS``, one row per method, full precision."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row in score_rows(data):
        writer.writerow([_csv_cell(row[c]) for c in CSV_COLUMNS])
    return out.getvalue()


def _num(value: float | None, digits: int = 3) -> str:
    return "--" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _with_interval(value, low, high) -> str:
    return "--" if value is None else f"{_num(value)} [{_num(low)}, {_num(high)}]"


def scores_tex(data: Mapping[str, Any]) -> str:
    """The text of ``scores.tex``: a booktabs ``table`` (needs ``\\usepackage{booktabs}``).

    Columns: rank, method, the paper's score with its interval, chance (permutation mean),
    the normalised score with its interval, Spearman, pairwise preference accuracy, and the
    GROVE paper's own published score (labelled as the paper's). A dagger marks a method whose
    difference from the next one down holds after Holm (whom each method beats: the CSV's
    ``better_than``, the report's ranking).
    """
    ranking = data.get("ranking")
    rows = score_rows(data)
    held = {(p["a"], p["b"]) for p in (ranking["pairs"] if ranking else []) if p["holds"]}
    level = next(iter(data["methods"].values()))["confidence_level"] if data["methods"] else 0.95
    ceiling = data.get("ceiling")
    lines = [r"\begin{table}[t]", r"\centering", r"\small", r"\begin{tabular}{rlcccccc}", r"\toprule",
             r"Rank & Method & Score [" + f"{level:.0%}".replace("%", r"\%") + r" CI] & Chance & Normalised & "
             r"Spearman & Pref.\ acc. & Paper \\", r"\midrule"]
    for i, row in enumerate(rows):
        below = rows[i + 1]["method"] if i + 1 < len(rows) else None
        mark = r"$^\dagger$" if below is not None and (row["method"], below) in held else ""
        paper = "--" if row["paper_score"] is None else f"{row['paper_score']:.2f}"
        lines.append(" & ".join([
            "--" if row["rank"] is None else str(row["rank"]), r"\texttt{" + latex_escape(row["method"]) + "}" + mark,
            _with_interval(row["score"], row["score_low"], row["score_high"]), _num(row["chance_mean"]),
            _with_interval(row["normalized"], row["normalized_low"], row["normalized_high"]),
            _num(row["spearman"]), _num(row["preference_accuracy"]), paper]) + r" \\")
    caption = ("Matrix score (the GROVE paper's measure) of each method against the mean human rating, with its "
               "bootstrap interval over poses; chance: the mean score of the method's own values permuted over the "
               "poses of each text; normalised: (score $-$ chance) / (ceiling $-$ chance)")
    if ceiling:
        caption += f", human ceiling {_num(ceiling['value'])} ({latex_escape(ceiling['method'])})"
    if ranking:
        caption += (r"; $^\dagger$: better than the next method after Holm's correction (paired bootstrap over "
                    + latex_escape(ranking["resampling"]) + ")")
    caption += ". Paper: the score GROVE (CVPR 2025) published on its own poses and raters, not measured here."
    lines += [r"\bottomrule", r"\end{tabular}", r"\caption{" + caption + "}", r"\label{tab:pose2clip-eval}",
              r"\end{table}", ""]
    return "\n".join(lines)


def write_tables(out_dir: str | os.PathLike, data: Mapping[str, Any]) -> tuple[Path, Path]:
    """Write ``scores.csv`` and ``scores.tex`` (atomically) into ``out_dir``; return their paths."""
    out = Path(out_dir)
    paths = out / "scores.csv", out / "scores.tex"
    write_text_atomic(paths[0], scores_csv(data))
    write_text_atomic(paths[1], scores_tex(data))
    return paths
