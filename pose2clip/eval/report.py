"""The evaluation report: ``report.md``, ``report.json``, ``matrices.png``, ``scores.csv``,
``scores.tex`` and ``forest.png`` in one folder.

``report.md`` opens with a warning when the CLIP weights are random, then has the score table
(method, the paper's score with its 95% interval, chance, the normalised score, and the GROVE
paper's own published score beside it, labelled as the paper's), the human ceiling, the
ranking with every pair's test, the rank agreement, the per-text scores, the raters' agreement
and the render-realism figures when given; every text from the inputs is escaped.
``report.json`` holds every value of it, the matrices included. ``matrices.png`` shows the
ground truth and every method's column-normalised matrix as heatmaps, poses (with thumbnails
when given) on the rows and texts on the columns (``pose2clip.eval.figures``); ``forest.png``
each score with its interval and chance band; ``scores.csv`` and ``scores.tex`` the table for
a paper (``pose2clip.eval.tables``).
"""

from __future__ import annotations

import html
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pose2clip.clip.options import RANDOM
from pose2clip.eval.bounds import Ceiling, Chance
from pose2clip.eval.figures import plot_forest, plot_matrices
from pose2clip.eval.methods.registry import paper_scores
from pose2clip.eval.rank_agreement import RankAgreement
from pose2clip.eval.ranking import Ranking
from pose2clip.eval.ratings import Agreement
from pose2clip.eval.score import Comparison, Interval, MethodScore, normalize_columns
from pose2clip.eval.tables import write_tables
from pose2clip.formats.atomic import write_text_atomic

REPORT_FILES = ("report.md", "report.json", "matrices.png", "scores.csv", "scores.tex", "forest.png")
"""What :func:`write_report` writes, in :class:`ReportFiles`' order."""
REPORT_SCHEMA = "pose2clip.eval.report/1"
PAPER_SCORES = paper_scores()
"""The matrix scores GROVE (CVPR 2025) published for its six methods, on its own poses and raters (each
method's ``MethodSpec.paper_score``)."""
PAPER_SOURCE = "GROVE (CVPR 2025), published table: the paper's poses, texts and raters, not measured here"



@dataclass(frozen=True)
class ReportFiles:
    """The files :func:`write_report` wrote."""

    markdown: Path
    json: Path
    png: Path
    csv: Path
    tex: Path
    forest: Path


def _plain(value: Any) -> Any:
    """JSON-ready: numpy values and arrays as Python ones, NaN/Inf as null, tuples as lists."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _fmt(value: float | None, digits: int = 3) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


_MARKDOWN_SPECIAL = re.compile(r"([\\`*\[\]|#])|(?<!\w)_|_(?!\w)")


def _cell(text: str) -> str:
    """``text`` as literal markdown: HTML escaped, markdown's emphasis, code, link and table characters
    backslash-escaped (an underscore inside a word, ``sim_render``, is left as it is), on one line."""
    escaped = html.escape(" ".join(str(text).split()), quote=False)
    return _MARKDOWN_SPECIAL.sub(lambda m: "\\" + m.group(0), escaped)


def _check_inputs(results: Sequence[MethodScore], ground_truth: np.ndarray, pose_ids: Sequence[str],
                  text_ids: Sequence[str], texts: Sequence[str], thumbnails: np.ndarray | None) -> None:
    shape = (len(pose_ids), len(text_ids))
    if len(texts) != len(text_ids):
        raise ValueError(f"report: field 'texts': expected {len(text_ids)} texts (one per text id), found {len(texts)}")
    if np.shape(ground_truth) != shape:
        raise ValueError(f"report: field 'ground_truth': expected shape {shape} (poses, texts), "
                         f"found {np.shape(ground_truth)}")
    names = [r.name for r in results]
    for r in results:
        if r.matrix.shape != shape or r.per_text.shape != (shape[1],):
            raise ValueError(f"report: method {r.name!r}: expected a {shape} matrix and {shape[1]} per-text scores, "
                             f"found {r.matrix.shape} and {r.per_text.shape}")
        if names.count(r.name) > 1:
            raise ValueError(f"report: field 'results': expected each method once, found {r.name!r} twice")
    if thumbnails is not None and (np.ndim(thumbnails) != 4 or np.shape(thumbnails)[0] != shape[0]
                                   or np.shape(thumbnails)[3] != 3):
        raise ValueError(f"report: field 'thumbnails': expected ({shape[0]}, h, w, 3) images, "
                         f"found shape {np.shape(thumbnails)}")


def _chance_data(chance: Chance | None) -> dict[str, Any] | None:
    return None if chance is None else {
        "mean": chance.mean, "range": [chance.low, chance.high], "p_value": chance.p_value,
        "n_permutations": chance.n_permutations, "confidence_level": chance.confidence_level}


def _interval_data(interval: Interval | None) -> dict[str, Any] | None:
    return None if interval is None else {
        "value": interval.value, "interval": [interval.low, interval.high],
        "confidence_level": interval.confidence_level, "n_resamples": interval.n_resamples,
        "interval_method": interval.method}


def _rank_agreement_data(agreement: RankAgreement | None, text_ids: Sequence[str]) -> dict[str, Any] | None:
    return None if agreement is None else {
        "spearman": _interval_data(agreement.spearman), "kendall_tau_b": _interval_data(agreement.kendall),
        "preference_accuracy": _interval_data(agreement.preference_accuracy),
        "spearman_per_text": dict(zip(text_ids, agreement.spearman_per_text)),
        "kendall_per_text": dict(zip(text_ids, agreement.kendall_per_text))}


def _ranking_data(ranking: Ranking | None) -> dict[str, Any] | None:
    return None if ranking is None else {
        "order": ranking.order, "resampling": ranking.resampling, "n_resamples": ranking.n_resamples,
        "confidence_level": ranking.confidence_level, "interval_method": "percentile",
        "scores": {n: {"score": i.value, "interval": [i.low, i.high]} for n, i in ranking.scores.items()},
        "better_than": {n: ranking.better_than(n) for n in ranking.order},
        "pairs": [{"a": p.a, "b": p.b, "difference": p.difference.value,
                   "interval": [p.difference.low, p.difference.high], "p_value": p.p_value, "p_holm": p.p_holm,
                   "holds": p.holds, "holm_interval": list(p.holm_interval), "holm_level": p.holm_level}
                  for p in ranking.pairs]}


def _ceiling_data(ceiling: Ceiling | None) -> dict[str, Any] | None:
    return None if ceiling is None else {
        "value": ceiling.value, "interval": [ceiling.low, ceiling.high], "method": ceiling.method,
        "leave_one_rater_out": ceiling.leave_one_out, "per_rater": ceiling.per_rater,
        "split_half": ceiling.split_half, "n_splits": ceiling.n_splits,
        "confidence_level": ceiling.confidence_level, "n_resamples": ceiling.n_resamples}


def report_data(results: Sequence[MethodScore], ground_truth: np.ndarray, pose_ids: Sequence[str],
                text_ids: Sequence[str], texts: Sequence[str], agreement: Agreement | None = None,
                comparisons: Sequence[Comparison] = (), realism: Mapping[str, Any] | None = None,
                run: Mapping[str, Any] | None = None, chance: Mapping[str, Chance] | None = None,
                ceiling: Ceiling | None = None, normalized: Mapping[str, Interval | None] | None = None,
                ranking: Ranking | None = None, rank_agreement: Mapping[str, RankAgreement] | None = None,
                per_text_interval: Mapping[str, np.ndarray] | None = None) -> dict[str, Any]:
    """Everything the report says, as the JSON-ready dict that ``report.json`` holds."""
    per_text_interval = per_text_interval or {}
    chance, normalized, rank_agreement = chance or {}, normalized or {}, rank_agreement or {}
    data: dict[str, Any] = {
        "schema": REPORT_SCHEMA,
        "pose_ids": list(pose_ids),
        "texts": [{"text_id": t, "text": s} for t, s in zip(text_ids, texts)],
        "ground_truth": {"matrix": ground_truth,
                         "normalized": normalize_columns(ground_truth, "ground truth", text_ids)},
        "methods": {
            r.name: {
                "score": r.score.value, "interval": [r.score.low, r.score.high],
                "confidence_level": r.score.confidence_level, "n_resamples": r.score.n_resamples,
                "interval_method": r.score.method, "per_text": dict(zip(text_ids, r.per_text)),
                "per_text_interval": None if r.name not in per_text_interval else dict(
                    zip(text_ids, np.asarray(per_text_interval[r.name]).tolist())),
                "paper_score": PAPER_SCORES.get(r.name),
                "chance": _chance_data(chance.get(r.name)),
                "normalized_score": _interval_data(normalized.get(r.name)),
                "rank_agreement": _rank_agreement_data(rank_agreement.get(r.name), text_ids),
                "matrix": r.matrix, "normalized": r.normalized,
            } for r in results
        },
        "ceiling": _ceiling_data(ceiling),
        "ranking": _ranking_data(ranking),
        "paper_scores": {"source": PAPER_SOURCE, "scores": PAPER_SCORES},
        "comparisons": [
            {"a": c.a, "b": c.b, "difference": c.difference.value, "interval": [c.difference.low, c.difference.high],
             "confidence_level": c.difference.confidence_level, "n_resamples": c.difference.n_resamples,
             "interval_method": c.difference.method, "p_value": c.p_value, "sign_flip_share": c.sign_flip_share}
            for c in comparisons
        ],
        "agreement": None if agreement is None else {
            "n_raters": agreement.n_raters, "krippendorff_alpha_interval": agreement.krippendorff_alpha,
            "mean_pairwise_spearman": agreement.mean_spearman,
            "pairwise_spearman_per_text": dict(zip(text_ids, agreement.spearman_per_text)),
            "retest": {rater: {"mean_abs_difference": d, "items": n} for rater, (d, n) in agreement.retest.items()},
        },
        "realism": realism,
        "run": run,
    }
    return _plain(data)


def _bounds_lines(ceiling: Mapping[str, Any] | None, first: Mapping[str, Any] | None) -> list[str]:
    """How chance, ceiling and the normalised score were found, and the ceiling's figures."""
    chance = first.get("chance") if first else None
    lines = []
    if chance:
        lines.append(f"Chance: each method's own column-normalised values with the poses permuted within each text, "
                     f"{chance['n_permutations']} times, scored against the ground truth; mean and central "
                     f"{chance['confidence_level']:.0%} range; p = (1 + #(null >= score)) / (1 + permutations).")
    if ceiling:
        per_rater = ", ".join(f"{_cell(r)} {_fmt(v)}" for r, v in ceiling["per_rater"].items())
        lines += ["", f"Human ceiling ({ceiling['method']}, used for the normalised score): "
                  f"{_fmt(ceiling['value'])} [{_fmt(ceiling['interval'][0])}, {_fmt(ceiling['interval'][1])}] "
                  f"({ceiling['confidence_level']:.0%} percentile interval over {ceiling['n_resamples']} pose "
                  f"resamples). Leave-one-rater-out (each rater against the mean of the others): "
                  f"{_fmt(ceiling['leave_one_rater_out'])} ({per_rater}); split-half (half the raters against the "
                  f"other half, {ceiling['n_splits']} splits): {_fmt(ceiling['split_half'])}. Normalised score = "
                  "(score - chance) / (ceiling - chance); its interval: the same pose resamples for score and "
                  "ceiling, chance at its mean."]
    elif chance:
        lines += ["", "Human ceiling: n/a (it needs two or more raters with items in common); no normalised score."]
    return lines + ([""] if lines else [])


def _p(value: float, n: int) -> str:
    """A bootstrap p-value: ``< 1/n`` where every resample fell on one side."""
    return f"< {1 / n:.2g}" if value == 0 else _fmt(value, 4)


def _ranking_lines(ranking: Mapping[str, Any] | None) -> list[str]:
    """The ranking table (best first, whom each beats) and every pair's test."""
    if not ranking:
        return []
    n, level = ranking["n_resamples"], ranking["confidence_level"]
    alpha = 1 - level
    lines = ["## Ranking", "",
             f"One procedure for every number of this section: a paired bootstrap over {ranking['resampling']} "
             f"({n} resamples, every method scored on the same ones); {level:.0%} percentile intervals; p = the "
             f"smallest alpha whose 1 - alpha percentile interval of the same resampled differences leaves 0 out "
             f"(so p < {alpha:.2g} exactly when the {level:.0%} interval excludes 0); Holm's correction over all "
             f"{len(ranking['pairs'])} pairs; a difference holds when Holm's p < {alpha:.2g}, and then its "
             "interval at its Holm level excludes 0 too."
             + (" With few raters the two-level interval of a single score lies mostly below it: a resample's "
                "ground truth is the mean of fewer distinct raters, noisier than the full mean; the differences, "
                "scored on the same resamples, are what the tests use." if "raters" in ranking["resampling"] else ""),
             "",
             f"| rank | method | score | {level:.0%} interval ({_cell(ranking['resampling'])}) | "
             "better than (holds after Holm) |", "|---|---|---|---|---|"]
    for rank, name in enumerate(ranking["order"], 1):
        score = ranking["scores"][name]
        beats = ", ".join(_cell(b) for b in ranking["better_than"][name]) or "—"
        lines.append(f"| {rank} | {_cell(name)} | {_fmt(score['score'])} | [{_fmt(score['interval'][0])}, "
                     f"{_fmt(score['interval'][1])}] | {beats} |")
    lines += ["", f"| a | b | score(a) - score(b) | {level:.0%} interval | p | Holm's p | interval at the Holm level "
              "| holds |", "|---|---|---|---|---|---|---|---|"]
    for pair in ranking["pairs"]:
        lines.append(f"| {_cell(pair['a'])} | {_cell(pair['b'])} | {_fmt(pair['difference'], 4)} | "
                     f"[{_fmt(pair['interval'][0], 4)}, {_fmt(pair['interval'][1], 4)}] | {_p(pair['p_value'], n)} | "
                     f"{_p(pair['p_holm'], n)} | [{_fmt(pair['holm_interval'][0], 4)}, "
                     f"{_fmt(pair['holm_interval'][1], 4)}] ({pair['holm_level']:.2%}) | "
                     f"{'yes' if pair['holds'] else 'no'} |")
    return lines + [""]


def _rank_agreement_lines(methods: Mapping[str, Any]) -> list[str]:
    """Spearman, Kendall and pairwise preference accuracy per method, with intervals."""
    rows = [(name, m["rank_agreement"]) for name, m in methods.items() if m.get("rank_agreement")]
    if not rows:
        return []
    first = rows[0][1]["spearman"]
    lines = ["## Rank agreement", "",
             "Per text, over the poses, against the mean ratings: Spearman's rho and Kendall's tau-b, averaged over "
             "the texts; pairwise preference accuracy: of all pose pairs the raters order (their mean ratings "
             "differ), the share the method orders the same way (a tie counts one half). "
             f"{first['confidence_level']:.0%} percentile intervals over {first['n_resamples']} pose resamples.", "",
             "| method | Spearman | Kendall tau-b | pairwise preference accuracy |", "|---|---|---|---|"]
    for name, r in rows:
        cells = [f"{_fmt(r[k]['value'])} [{_fmt(r[k]['interval'][0])}, {_fmt(r[k]['interval'][1])}]"
                 for k in ("spearman", "kendall_tau_b", "preference_accuracy")]
        lines.append(f"| {_cell(name)} | " + " | ".join(cells) + " |")
    return lines + [""]


REALISM_COLUMNS = (("images", "images"), ("detected", "detected"), ("detection_rate", "detection rate"),
                   ("visibility", "mean visibility"), ("pck", "PCK"), ("swap_rate", "left/right swapped"))
"""The figures of :func:`pose2clip.eval.realism.probe_realism` shown per view, in order."""


def _realism_lines(realism: Mapping[str, Any]) -> list[str]:
    """One table per method of :func:`pose2clip.eval.realism.probe_realism`'s dict: a row per view."""
    lines = ["## Render realism", "",
             "A pose detector trained on natural photos, run on each render-based method's images "
             "(no ratings or CLIP weights involved).", ""]
    for method, probe in realism.items():
        threshold = probe.get("pck_threshold")
        lines += [f"### {_cell(method)}", "",
                  f"Detector: {_cell(probe.get('detector', 'n/a'))}; PCK threshold: "
                  f"{_fmt(threshold, 2)} x the larger side of the true joints' box.", "",
                  "| view | " + " | ".join(title for _, title in REALISM_COLUMNS) + " |",
                  "|---|" + "---|" * len(REALISM_COLUMNS)]
        rows = [(f"{v['yaw_deg']:g}°", v) for v in probe.get("views", [])]
        if probe.get("all_views"):
            rows.append(("all views", probe["all_views"]))
        for label, figures in rows:
            cells = [str(figures[key]) if isinstance(figures.get(key), int) else _fmt(figures.get(key))
                     for key, _ in REALISM_COLUMNS]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def report_markdown(data: Mapping[str, Any], png_name: str = "matrices.png") -> str:
    """The markdown report of :func:`report_data`'s dict."""
    methods, texts = data["methods"], data["texts"]
    n_poses, n_texts = len(data["pose_ids"]), len(texts)
    agreement = data["agreement"]
    first = next(iter(methods.values()), None)
    lines = ["# Evaluation report", ""]
    clip = (data.get("run") or {}).get("clip") or {}
    if clip.get("clip_pretrained") == RANDOM:
        lines += [f"> **Warning: the CLIP weights are random** ({_cell(clip.get('clip_model', 'CLIP'))}, "
                  "--clip-pretrained random). Every score below is a smoke test of the pipeline: it says nothing "
                  "about CLIP, Pose2CLIP or the renders.", ""]
    lines += [f"{n_poses} poses x {n_texts} texts; ground truth: the mean of "
             f"{agreement['n_raters'] if agreement else 'the'} raters' scores. Each column of every matrix is "
             "min-max normalised to [0, 1]; score = 1 - sqrt(sum((M - G)^2)) / sqrt(sum(M^2 + G^2)) "
             "(1 = identical)."
             + (f" Intervals: {first['confidence_level']:.0%} bootstrap ({first['interval_method']}) over poses, "
                f"{first['n_resamples']} resamples." if first else ""), ""]
    if data.get("run"):
        lines += ["Run:", ""] + [f"- {_cell(k)}: {_cell(str(v))}" for k, v in data["run"].items()] + [""]
    lines += ["## Scores", "",
              "| method | score (ours; the paper's measure) | 95% interval (ours) | chance: permutation mean "
              "[95% range] | p (score vs chance) | normalised score (0 = chance, 1 = human ceiling) [95% interval] "
              "| GROVE paper's score (not ours) |", "|---|---|---|---|---|---|---|"]
    for name, m in methods.items():
        paper = "—" if m["paper_score"] is None else f"{m['paper_score']:.2f}"
        c, z = m.get("chance"), m.get("normalized_score")
        chance = "n/a" if c is None else f"{_fmt(c['mean'])} [{_fmt(c['range'][0])}, {_fmt(c['range'][1])}]"
        p_chance = "n/a" if c is None else _fmt(c["p_value"], 4)
        norm = "n/a" if z is None else f"{_fmt(z['value'])} [{_fmt(z['interval'][0])}, {_fmt(z['interval'][1])}]"
        lines.append(f"| {_cell(name)} | {_fmt(m['score'])} | [{_fmt(m['interval'][0])}, {_fmt(m['interval'][1])}] "
                     f"| {chance} | {p_chance} | {norm} | {paper} |")
    lines += ["", f"The paper's score column: {data['paper_scores']['source']}.", ""]
    lines += _bounds_lines(data.get("ceiling"), first)
    lines += _ranking_lines(data.get("ranking"))
    lines += _rank_agreement_lines(methods)
    if data["comparisons"]:
        lines += ["## Paired comparisons", "",
                  "Both methods scored on the same pose resamples.", "",
                  "| a | b | score(a) - score(b) | 95% interval | p (two-sided) | resamples with the sign flipped |",
                  "|---|---|---|---|---|---|"]
        for c in data["comparisons"]:
            lines.append(f"| {_cell(c['a'])} | {_cell(c['b'])} | {_fmt(c['difference'])} | "
                         f"[{_fmt(c['interval'][0])}, {_fmt(c['interval'][1])}] | {_fmt(c['p_value'], 4)} | "
                         f"{_fmt(c['sign_flip_share'], 4)} |")
        lines.append("")
    intervals = any(m.get("per_text_interval") for m in methods.values())
    lines += ["## Per text", ""]
    if intervals:
        lines += ["Each method's score on each text alone, with its 95% percentile interval over pose resamples.", ""]
    lines += ["| text_id | text | raters' Spearman | " + " | ".join(_cell(n) for n in methods) + " |",
              "|---|---|---|" + "---|" * len(methods)]
    spearman = agreement["pairwise_spearman_per_text"] if agreement else {}

    def per_text(m: Mapping[str, Any], tid: str) -> str:
        bounds = (m.get("per_text_interval") or {}).get(tid)
        return _fmt(m["per_text"][tid]) + ("" if bounds is None else f" [{_fmt(bounds[0])}, {_fmt(bounds[1])}]")

    for t in texts:
        tid = t["text_id"]
        lines.append(f"| {_cell(tid)} | {_cell(t['text'])} | {_fmt(spearman.get(tid))} | "
                     + " | ".join(per_text(m, tid) for m in methods.values()) + " |")
    lines.append("")
    if agreement:
        lines += ["## Rater agreement", "",
                  f"- raters: {agreement['n_raters']}",
                  f"- Krippendorff's alpha (interval): {_fmt(agreement['krippendorff_alpha_interval'])}",
                  f"- mean pairwise Spearman over texts: {_fmt(agreement['mean_pairwise_spearman'])}", ""]
        if agreement["retest"]:
            lines += ["Test-retest (items shown twice):", "",
                      "| rater | items shown twice | mean absolute difference |", "|---|---|---|"]
            lines += [f"| {_cell(r)} | {v['items']} | {_fmt(v['mean_abs_difference'])} |"
                      for r, v in agreement["retest"].items()]
            lines.append("")
    if data["realism"]:
        lines += _realism_lines(data["realism"])
    lines += ["## Matrices", "", f"![ground truth and each method's normalised matrix]({png_name})", ""]
    return "\n".join(lines)


def write_report(out_dir: str | os.PathLike, results: Sequence[MethodScore], ground_truth: np.ndarray,
                 pose_ids: Sequence[str], text_ids: Sequence[str], texts: Sequence[str], *,
                 thumbnails: np.ndarray | None = None, agreement: Agreement | None = None,
                 comparisons: Sequence[Comparison] = (), realism: Mapping[str, Any] | None = None,
                 run: Mapping[str, Any] | None = None, chance: Mapping[str, Chance] | None = None,
                 ceiling: Ceiling | None = None, normalized: Mapping[str, Interval | None] | None = None,
                 ranking: Ranking | None = None, rank_agreement: Mapping[str, RankAgreement] | None = None,
                 per_text_interval: Mapping[str, np.ndarray] | None = None) -> ReportFiles:
    """Write ``report.md``, ``report.json`` and ``matrices.png`` into ``out_dir`` (created if needed).

    Args:
        results: one :class:`MethodScore` per method (``score_method``), in the table's order.
        ground_truth: the raw (P, T) ground truth (``Ratings.ground_truth``).
        pose_ids, text_ids, texts: the rows, the columns and the columns' texts.
        thumbnails: optional (P, h, w, 3) pose images (uint8, or floats in [0, 1]) for the rows.
        agreement: the raters' agreement (``ratings.agreement``).
        comparisons: paired comparisons (``compare_methods``/``compare_all``).
        realism: method -> its :func:`pose2clip.eval.realism.probe_realism` dict (written to the
            JSON as it is; ``report.md`` shows its per-view figures).
        run: what produced the matrices (CLIP model, checkpoint, seed, ...), shown as given.
        chance: method -> its permutation null (``bounds.chance_level``).
        ceiling: the human ceiling (``bounds.human_ceiling``).
        normalized: method -> its normalised score (``bounds.normalized_score``).
        ranking: every pair tested and the methods ranked (``ranking.rank_methods``).
        rank_agreement: method -> its Spearman, Kendall and preference accuracy (``rank_agreement``).
        per_text_interval: method -> (T, 2) its per-text scores' intervals (``score.per_text_intervals``).
    """
    _check_inputs(results, ground_truth, pose_ids, text_ids, texts, thumbnails)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = report_data(results, ground_truth, pose_ids, text_ids, texts, agreement, comparisons, realism, run,
                       chance, ceiling, normalized, ranking, rank_agreement, per_text_interval)
    files = ReportFiles(*(out / name for name in REPORT_FILES))
    n_raters = f"mean of {agreement.n_raters} raters" if agreement else "mean rating"
    panels = [(f"ground truth\n({n_raters})", np.asarray(data["ground_truth"]["normalized"], dtype=np.float64))]
    panels += [(f"{r.name}\n{r.score.value:.3f} [{r.score.low:.3f}, {r.score.high:.3f}]", r.normalized)
               for r in results]
    plot_matrices(files.png, panels, pose_ids, texts, thumbnails)
    plot_forest(files.forest, data)
    write_tables(out, data)
    write_text_atomic(files.json, json.dumps(data, indent=1, allow_nan=False) + "\n")
    write_text_atomic(files.markdown, report_markdown(data, files.png.name))
    return files
