"""The report's outputs for a paper: scores.csv and scores.tex load back and agree with report.json,
forest.png, a bounded matrices.png with whole texts and CJK glyphs, an escaped report.md with the
random-weights warning first; all from a ratings file with a known ranking."""

from __future__ import annotations

import csv
import io
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pose2clip.eval import figures
from pose2clip.eval.bounds import chance_level, human_ceiling, normalized_score
from pose2clip.eval.figures import font_families, plot_matrices, wrap_label
from pose2clip.eval.rank_agreement import rank_agreement
from pose2clip.eval.ranking import rank_methods
from pose2clip.eval.ratings import agreement, read_ratings
from pose2clip.eval.report import write_report
from pose2clip.eval.score import per_text_intervals, score_method
from pose2clip.eval.tables import CSV_COLUMNS, latex_escape

P, T, R = 10, 3, 4
POSE_IDS = [f"cmu/test@{i:04d}" for i in range(P)]
TEXT_IDS = ["t0", "t1", "t2"]
TEXTS = ["a person <script>alert(1)</script> *jumping* [rope](http://x) | high", "一个人举起双手",
         "a person walking forward while sipping water from a bottle held in the left hand"]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    rng = np.random.default_rng(5)
    root = tmp_path_factory.mktemp("outputs")
    truth = rng.random((P, T))
    path = root / "ratings.csv"
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["rater", "pose_id", "text_id", "score"])
        for r in range(R):
            noisy = np.clip(truth + rng.normal(0, 0.1, truth.shape), 0, 1)
            for p in range(P):
                for t in range(T):
                    writer.writerow([f"r{r}", POSE_IDS[p], TEXT_IDS[t], f"{noisy[p, t]:.4f}"])
    ratings = read_ratings(path, POSE_IDS, TEXT_IDS)
    g = ratings.ground_truth
    matrices = {"truth_like": g + rng.normal(0, 0.05, g.shape), "my_method": g + rng.normal(0, 0.3, g.shape),
                "shuffled": np.stack([g[rng.permutation(P), t] for t in range(T)], axis=1)}
    results = [score_method(n, m, g, TEXT_IDS, n_resamples=300) for n, m in matrices.items()]
    chance = {r.name: chance_level(matrices[r.name], g, r.score.value, n_permutations=500) for r in results}
    files = write_report(root / "out", results, g, POSE_IDS, TEXT_IDS, TEXTS, agreement=agreement(ratings),
                         run={"clip": {"clip_model": "tiny", "clip_pretrained": "random"}, "seed": 0},
                         chance=chance, ceiling=human_ceiling(ratings, 300),
                         normalized={n: normalized_score(m, g, chance[n], ratings, n_resamples=300)
                                     for n, m in matrices.items()},
                         ranking=rank_methods(matrices, ratings, TEXT_IDS, n_resamples=500),
                         rank_agreement={n: rank_agreement(m, g, n_resamples=100) for n, m in matrices.items()},
                         per_text_interval={n: per_text_intervals(m, g, n_resamples=200) for n, m in matrices.items()})
    return files, json.loads(files.json.read_text())


def test_scores_csv_loads_back_in_rank_order_and_equals_the_json(report):
    files, data = report
    rows = list(csv.DictReader(io.StringIO(files.csv.read_text())))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert [r["method"] for r in rows] == data["ranking"]["order"] == ["truth_like", "my_method", "shuffled"]
    for row in rows:
        m = data["methods"][row["method"]]
        assert float(row["score"]) == m["score"] and float(row["chance_mean"]) == m["chance"]["mean"]
        assert float(row["normalized"]) == m["normalized_score"]["value"]
        assert float(row["ceiling"]) == data["ceiling"]["value"]
        beaten = row["better_than"].split(";") if row["better_than"] else []
        assert beaten == data["ranking"]["better_than"][row["method"]]
        assert row["paper_score"] == ""  # none of these is a paper method
    assert rows[0]["better_than"] == "my_method;shuffled"


def test_scores_tex_is_a_booktabs_table_with_escaped_names(report):
    files, data = report
    tex = files.tex.read_text()
    for command in (r"\toprule", r"\midrule", r"\bottomrule", r"\begin{tabular}", r"\end{table}"):
        assert tex.count(command) == 1
    assert r"\texttt{my\_method}" in tex and "my_method}" not in tex
    assert tex.count("{") - tex.count(r"\{") == tex.count("}") - tex.count(r"\}")
    rows = [line for line in tex.splitlines() if line.endswith(r"\\") and line[0].isdigit()]
    assert len(rows) == 3 and all(line.count(" & ") == 7 for line in rows)
    held = {(p["a"], p["b"]) for p in data["ranking"]["pairs"] if p["holds"]}
    order = data["ranking"]["order"]
    daggers = [r"$^\dagger$" in line for line in rows]
    assert daggers == [(a, b) in held for a, b in zip(order, order[1:])] + [False]
    assert latex_escape("a_b & 50% #1 {x} ~^\\") == r"a\_b \& 50\% \#1 \{x\} \textasciitilde{}\textasciicircum{}" \
                                                     r"\textbackslash{}"


def test_report_md_is_escaped_and_warns_first(report):
    files, _ = report
    md = files.markdown.read_text()
    lines = [line for line in md.splitlines() if line]
    assert lines[1].startswith("> **Warning: the CLIP weights are random**")
    assert "<script>" not in md and "&lt;script&gt;alert(1)&lt;/script&gt;" in md
    assert r"\*jumping\*" in md and r"\[rope\](http://x)" in md and r"\| high" in md
    assert "| my_method |" in md  # an underscore inside a word is not emphasis: left as it is
    assert "- seed: 0" in md  # the run, one line per field
    assert "## Ranking" in md and "## Rank agreement" in md
    per_text = next(line for line in md.splitlines() if line.startswith("| t1 |"))
    assert per_text.count("[") == 3  # each method's per-text score with its interval


def test_forest_plot_is_written(report):
    files, _ = report
    with Image.open(files.forest) as im:
        assert im.format == "PNG" and im.size[0] >= 800 and im.size[1] > 400


def test_labels_keep_the_whole_text():
    long = "a person walking forward while sipping water from a bottle held in the left hand"
    wrapped = wrap_label(long)
    assert wrapped.replace("\n", " ") == long and max(len(line) for line in wrapped.split("\n")) <= 24


def test_matrices_png_is_bounded(tmp_path, monkeypatch):
    monkeypatch.setattr(figures, "MAX_PX", 900)
    rng = np.random.default_rng(0)
    panels = [(f"m{k}", rng.random((30, 12))) for k in range(6)]
    path = plot_matrices(tmp_path / "m.png", panels, [f"p{i}" for i in range(30)], [f"text {j}" for j in range(12)])
    with Image.open(path) as im:
        assert max(im.size) <= 900 and min(im.size) > 300  # panels wrapped into rows, not one long strip


@pytest.mark.skipif(not any(Path(p).is_file() for p in figures.CJK_FONT_FILES),
                    reason="Debian's fonts-noto-cjk is not installed")
def test_cjk_texts_have_glyphs(tmp_path):
    assert figures.CJK_FAMILY in font_families()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # matplotlib warns "Glyph ... missing from font(s)" for a box
        plot_matrices(tmp_path / "cjk.png", [("m", np.eye(3))], ["a", "b", "c"], ["一个人举起双手", "한국어", "ジャンプ"])
