"""The evaluation report: report.md, report.json and matrices.png load back and say what was scored."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from pose2clip.eval.ratings import Agreement
from pose2clip.eval.figures import CELL_IN, DPI, THUMB_ROW_IN, crop_thumbnails
from pose2clip.eval.report import PAPER_SCORES, write_report
from pose2clip.eval.score import compare_all, score_method

P, T = 8, 4
POSE_IDS = [f"key/pose_{i}" for i in range(P)]
TEXT_IDS = [f"t{j}" for j in range(T)]
TEXTS = ["raise both arms", "bow at a right angle", "jump rope", "walk while sipping water"]


@pytest.fixture(scope="module")
def scored():
    rng = np.random.default_rng(0)
    g = rng.random((P, T))
    names = ["pose2clip", "sim_render", "my_method"]
    return g, [score_method(n, g + rng.normal(0, s, g.shape), g, TEXT_IDS, n_resamples=300)
               for n, s in zip(names, (0.1, 0.4, 0.8))]


def _agreement():
    return Agreement(3, np.array([0.5, np.nan, 0.25, 0.75]), 0.5, 0.62, {"ann": (0.1, 4)})


def test_report_files_load_back(tmp_path, scored):
    g, results = scored
    comparisons = compare_all({r.name: r.matrix for r in results}, g, TEXT_IDS, reference="pose2clip",
                              n_resamples=300)
    # the shape of pose2clip.eval.realism.probe_realism's dict: per view and over all views
    views = [{"yaw_deg": yaw, "images": 10, "detected": d, "detection_rate": d / 10, "visibility": 0.9 if d else None,
              "pck": 0.8 if d else None, "swap_rate": 0.25 if d else None} for yaw, d in zip((0, 45, 90), (10, 8, 0))]
    realism = {"sim_render": {"detector": "mediapipe-pose 0.10.14", "pck_threshold": 0.1, "joints": ["l_hip"],
                              "views": views, "all_views": views[0] | {"yaw_deg": None, "images": 30, "detected": 18,
                                                                       "detection_rate": 0.6}}}
    files = write_report(tmp_path / "out", results, g, POSE_IDS, TEXT_IDS, TEXTS, agreement=_agreement(),
                         comparisons=comparisons, realism=realism, run={"clip_model": "ViT-B-32 random"})
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["forest.png", "matrices.png", "report.json",
                                                                    "report.md", "scores.csv", "scores.tex"]

    data = json.loads(files.json.read_text())
    assert list(data["methods"]) == ["pose2clip", "sim_render", "my_method"]
    for r in results:
        m = data["methods"][r.name]
        assert m["score"] == r.score.value and m["interval"] == [r.score.low, r.score.high]
        assert m["per_text"] == dict(zip(TEXT_IDS, r.per_text.tolist()))
        np.testing.assert_array_equal(m["matrix"], r.matrix)
        np.testing.assert_array_equal(m["normalized"], r.normalized)
    assert data["methods"]["pose2clip"]["paper_score"] == 0.48
    assert data["methods"]["my_method"]["paper_score"] is None
    assert data["paper_scores"]["scores"] == PAPER_SCORES
    assert [(c["a"], c["b"]) for c in data["comparisons"]] == [("pose2clip", "sim_render"), ("pose2clip", "my_method")]
    assert data["agreement"]["pairwise_spearman_per_text"]["t1"] is None  # NaN becomes null
    assert data["agreement"]["retest"] == {"ann": {"mean_abs_difference": 0.1, "items": 4}}
    assert data["realism"] == realism and data["run"] == {"clip_model": "ViT-B-32 random"}
    np.testing.assert_allclose(data["ground_truth"]["matrix"], g)

    md = files.markdown.read_text()
    pose2clip = results[0]
    assert (f"| pose2clip | {pose2clip.score.value:.3f} | [{pose2clip.score.low:.3f}, {pose2clip.score.high:.3f}] "
            "| n/a | n/a | n/a | 0.48 |") in md  # no chance, ceiling or normalised score given
    assert "| my_method |" in md and "| — |" in md and "not measured here" in md
    assert "| t1 | bow at a right angle | n/a |" in md
    assert "Krippendorff's alpha (interval): 0.620" in md
    assert "Detector: mediapipe-pose 0.10.14; PCK threshold: 0.10" in md
    assert "| 0° | 10 | 10 | 1.000 | 0.900 | 0.800 | 0.250 |" in md
    assert "| 90° | 10 | 0 | 0.000 | n/a | n/a | n/a |" in md
    assert "| all views | 30 | 18 | 0.600 | 0.900 | 0.800 | 0.250 |" in md
    assert "![" in md and "(matrices.png)" in md

    with Image.open(files.png) as im:
        assert im.format == "PNG" and im.mode in ("RGB", "RGBA")


def _png_size(tmp_path, name, g, results, **kwargs):
    files = write_report(tmp_path / name, results, g, POSE_IDS, TEXT_IDS, TEXTS, **kwargs)
    with Image.open(files.png) as im:
        return im.size


def test_png_grows_with_methods_and_poses(tmp_path, scored):
    g, results = scored
    w1, h1 = _png_size(tmp_path, "one", g, results[:1])
    w3, h3 = _png_size(tmp_path, "three", g, results)
    panel_px = T * CELL_IN * DPI
    assert h3 == h1 and w3 - w1 == pytest.approx(2 * (panel_px + 0.25 * DPI), abs=2)  # one panel + gap a method
    rows = results[0].matrix[:5]
    fewer = score_method("pose2clip", rows, g[:5], TEXT_IDS, n_resamples=50)
    files = write_report(tmp_path / "fewer", [fewer], g[:5], POSE_IDS[:5], TEXT_IDS, TEXTS)
    with Image.open(files.png) as im:
        assert im.size[1] == pytest.approx(h1 - 3 * CELL_IN * DPI, abs=2)


def test_png_shows_the_thumbnails_beside_the_rows(tmp_path, scored):
    g, results = scored
    thumbs = np.full((P, 40, 40, 3), 255, np.uint8)
    thumbs[:, 8:32, 14:26] = (230, 20, 20)  # a red figure on white
    w0, h0 = _png_size(tmp_path, "plain", g, results[:1])
    files = write_report(tmp_path / "thumbs", results[:1], g, POSE_IDS, TEXT_IDS, TEXTS, thumbnails=thumbs)
    with Image.open(files.png) as im:
        pixels = np.asarray(im.convert("RGB")).astype(int)
    h, w = pixels.shape[:2]
    assert h == pytest.approx(h0 + P * (THUMB_ROW_IN - CELL_IN) * DPI, abs=2) and w > w0
    red = (pixels[..., 0] > 180) & (pixels[..., 1] < 80) & (pixels[..., 2] < 80)
    rows_with_red = np.flatnonzero(red.any(axis=1))
    assert red.any(axis=0).nonzero()[0].max() < w * 0.4  # the thumbnails sit at the left
    runs = np.count_nonzero(np.diff(rows_with_red) > 1) + 1
    assert runs == P  # one red figure per pose row, separated


def test_crop_thumbnails_keeps_one_box_for_all():
    images = np.zeros((2, 50, 60, 3), np.uint8)
    images[0, 10:20, 30:34] = 200
    images[1, 15:30, 28:31] = 150
    crop = crop_thumbnails(images, pad=1)
    assert crop.shape == (2, 22, 22, 3)  # rows 10..29 (20) + 2 padding, made square
    assert crop[0].max() == 200 and crop[1].max() == 150  # both figures kept
    floats = crop_thumbnails(images / 255.0, pad=1)
    assert floats.dtype == np.uint8 and floats.shape == crop.shape
    blank = np.zeros((1, 8, 8, 3), np.uint8)
    assert crop_thumbnails(blank).shape == blank.shape


def test_bad_report_inputs(tmp_path, scored):
    g, results = scored
    with pytest.raises(ValueError, match="field 'texts': expected 4 texts"):
        write_report(tmp_path, results, g, POSE_IDS, TEXT_IDS, TEXTS[:3])
    with pytest.raises(ValueError, match="field 'ground_truth'"):
        write_report(tmp_path, results, g[:3], POSE_IDS, TEXT_IDS, TEXTS)
    with pytest.raises(ValueError, match="field 'thumbnails'"):
        write_report(tmp_path, results, g, POSE_IDS, TEXT_IDS, TEXTS, thumbnails=np.zeros((P, 4, 4)))
    with pytest.raises(ValueError, match="'pose2clip' twice"):
        write_report(tmp_path, [results[0], results[0]], g, POSE_IDS, TEXT_IDS, TEXTS)
