"""`pose2clip eval`'s inputs: each bad case is one line naming the file, the row (line) and the
field, exit 2, raised before any method runs (no CLIP built, nothing written)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from pose2clip.cli import main
from pose2clip.eval.evalset import load_texts, shipped_eval_set, write_eval_poses, write_texts
from pose2clip.eval.methods.prompts import robot_prompt
from pose2clip.eval.ratings import read_ratings
from pose2clip.formats.errors import PoseDataError
from pose2clip.formats.posefile import load_pose_file

TINY = {
    "embed_dim": 32,
    "vision_cfg": {"image_size": 224, "layers": 1, "width": 64, "head_width": 32, "patch_size": 32},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}
POSES, TEXTS = 4, 3


@pytest.fixture(scope="module")
def evalset(tmp_path_factory):
    """A subset of the shipped set (4 poses, 3 texts), one rater's ratings, the tiny CLIP's config."""
    root = tmp_path_factory.mktemp("inputs")
    poses_file, texts_file = shipped_eval_set()
    sequences = load_pose_file(poses_file)[:POSES]
    poses = write_eval_poses(root / "poses.npz", [s.sequence for s in sequences], sequences)
    shipped = load_texts(texts_file)
    texts = write_texts(root / "texts.csv", shipped.ids[:TEXTS], shipped.texts[:TEXTS], shipped.groups[:TEXTS])
    ratings = root / "ratings.csv"
    rng = np.random.default_rng(0)
    with open(ratings, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["rater", "pose_id", "text_id", "score"])
        for seq in sequences:
            for text_id in shipped.ids[:TEXTS]:
                writer.writerow(["r1", seq.sequence, text_id, f"{rng.random():.3f}"])
    config = root / "inputs-tiny-clip.json"
    config.write_text(json.dumps(TINY))
    return {"poses": poses, "texts": texts, "ratings": ratings, "config": config, "root": root,
            "pose_ids": [s.sequence for s in sequences], "text_ids": shipped.ids[:TEXTS],
            "texts_rows": list(zip(shipped.ids[:TEXTS], shipped.texts[:TEXTS], shipped.groups[:TEXTS]))}


def run_refused(evalset, capsys, out, *, poses=None, texts=None, ratings=None, extra=()):
    """Run eval on the given files; assert exit 2, one line, no CLIP built, nothing written; return the line."""
    code = main(["eval", str(poses or evalset["poses"]), str(texts or evalset["texts"]),
                 str(ratings or evalset["ratings"]), "-o", str(out), "--clip-model", str(evalset["config"]),
                 "--clip-pretrained", "random", "--image-size", "64", "--no-progress", "--threads", "1", *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("pose2clip eval: error: "), err
    assert "RANDOM weights" not in err  # no CLIP was built: no method ran
    assert not (out.is_dir() and any(out.iterdir()))
    return err


def test_non_utf8_ratings_name_the_file_row_and_field(evalset, tmp_path, capsys):
    bad = tmp_path / "ratings.csv"
    lines = evalset["ratings"].read_bytes().split(b"\n")
    lines[2] = b"r\x80" + lines[2][2:]  # row 3's rater
    bad.write_bytes(b"\n".join(lines))
    err = run_refused(evalset, capsys, tmp_path / "out", ratings=bad)
    assert f"{bad}, row 3: field 'rater': expected UTF-8 text" in err and "byte 0x80" in err, err


def test_non_utf8_texts_name_the_line_and_field(tmp_path):
    path = tmp_path / "texts.csv"
    path.write_bytes(b"text_id,text,group\nsit,a person \xff,challenge\n")
    with pytest.raises(PoseDataError, match=r"row 2: field 'text': expected UTF-8 text .*byte 0xff"):
        load_texts(path)


def test_a_poses_file_whose_fields_differ_in_rows(evalset, tmp_path, capsys):
    with np.load(evalset["poses"]) as archive:
        arrays = dict(archive)
    arrays["body_pose"] = arrays["body_pose"][:-1]
    bad = tmp_path / "poses.npz"
    np.savez(bad, **arrays)
    err = run_refused(evalset, capsys, tmp_path / "out", poses=bad)
    assert (f"{bad}: field 'body_pose': expected one row per frame ({POSES} rows, as 'sequence_index'), "
            f"found {POSES - 1} rows") in err, err


def test_a_nan_in_a_pose_names_the_pose(evalset, tmp_path, capsys):
    with np.load(evalset["poses"]) as archive:
        arrays = dict(archive)
    arrays["body_pose"][2, 5, 1] = np.nan
    bad = tmp_path / "poses.npz"
    np.savez(bad, **arrays)
    err = run_refused(evalset, capsys, tmp_path / "out", poses=bad)
    assert f"field 'body_pose': expected finite values" in err and repr(evalset["pose_ids"][2]) in err, err


def test_a_constant_ground_truth_column_is_refused_before_any_method(evalset, tmp_path, capsys):
    bad = tmp_path / "ratings.csv"
    rows = list(csv.reader(evalset["ratings"].open()))
    for row in rows[1:]:
        if row[2] == evalset["text_ids"][1]:
            row[3] = "0.5"
    with open(bad, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    err = run_refused(evalset, capsys, tmp_path / "out", ratings=bad)
    text_rows = [i + 1 for i, row in enumerate(rows) if row[2] == evalset["text_ids"][1]]
    assert f"{bad}: field 'score': expected ratings of text {evalset['text_ids'][1]!r} that differ" in err, err
    assert f"every pose's mean rating at 0.5 (rows {', '.join(map(str, text_rows))})" in err, err


def test_an_out_that_is_a_file_is_refused_before_any_method(evalset, tmp_path, capsys):
    out = tmp_path / "report.md"
    out.write_text("keep me")
    err = run_refused(evalset, capsys, out)
    assert f"-o {out}: expected a folder for the report, found an existing file" in err, err
    assert out.read_text() == "keep me"
    err = run_refused(evalset, capsys, out / "sub")
    assert "a file, on its path" in err, err


def _texts_with(evalset, tmp_path, line: int, text: str):
    rows = list(evalset["texts_rows"])
    rows[line - 2] = (rows[line - 2][0], text, rows[line - 2][2])
    path = tmp_path / "texts.csv"
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(["text_id", "text", "group"])
        writer.writerows(rows)
    return path


def test_a_text_the_robot_rewrite_cannot_read_is_refused_when_text_prompt_runs(evalset, tmp_path, capsys):
    texts = _texts_with(evalset, tmp_path, 3, "一个人举起双手")
    err = run_refused(evalset, capsys, tmp_path / "out", texts=texts, extra=("--methods", "sim_render,text_prompt"))
    assert f"{texts}: field 'text': expected a text the robot-subject rewrite" in err, err
    assert "'一个人举起双手' on line 3" in err, err
    with pytest.raises(ValueError, match="robot-subject rewrite: expected an English text"):
        robot_prompt("一个人举起双手")
    assert robot_prompt("a person 举起双手") == "a humanoid robot 举起双手"  # a human subject: rule 1 still applies


def test_a_text_longer_than_clips_context_is_refused(evalset, tmp_path, capsys):
    long = "a person " + " ".join(["jumping"] * 80)
    texts = _texts_with(evalset, tmp_path, 2, long)
    err = run_refused(evalset, capsys, tmp_path / "out", texts=texts, extra=("--methods", "sim_render"))
    assert f"{texts}: field 'text': expected a text within CLIP's 77 tokens" in err and "on line 2" in err, err


def test_a_text_of_only_a_zero_width_space_is_refused(evalset, tmp_path):
    texts = _texts_with(evalset, tmp_path, 4, "\u200b")
    with pytest.raises(PoseDataError, match=r"field 'text': expected a text with a visible character.*on line 4"):
        load_texts(texts)


def test_headers_in_capitals_are_the_same_headers(evalset, tmp_path):
    ratings = tmp_path / "ratings.csv"
    content = evalset["ratings"].read_text()
    ratings.write_text("RATER,Pose_ID,TEXT_ID,Score" + content[content.index("\n"):])
    r = read_ratings(ratings, evalset["pose_ids"], evalset["text_ids"])
    assert r.per_rater.shape == (1, POSES, TEXTS)
    texts = tmp_path / "texts.csv"
    content = evalset["texts"].read_text()
    texts.write_text("TEXT_ID,Text,GROUP" + content[content.index("\n"):])
    assert load_texts(texts).ids == evalset["text_ids"]


def test_a_pose_file_whose_sequence_index_points_past_its_sequences(evalset, tmp_path):
    from pose2clip.eval.evalset import load_eval_poses

    with np.load(evalset["poses"]) as archive:
        arrays = dict(archive)
    arrays["sequence_index"] = arrays["sequence_index"].copy()
    arrays["sequence_index"][1] = POSES + 3
    bad = tmp_path / "poses.npz"
    np.savez(bad, **arrays)
    with pytest.raises(PoseDataError, match=rf"field 'sequence_index': expected integers in \[0, {POSES - 1}\]"):
        load_eval_poses(bad)
    arrays.pop("sources")
    arrays["sources"] = np.array(["x"] * (POSES + 1))
    arrays["sequence_index"][1] = 0
    np.savez(bad, **arrays)
    with pytest.raises(PoseDataError, match=rf"field 'sources': expected one row per sequence \({POSES} rows"):
        load_eval_poses(bad)
