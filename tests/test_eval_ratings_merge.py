"""`pose2clip ratings merge`: raters' files joined under one header, read back by read_ratings;
every conflict one line, nothing written."""

from __future__ import annotations

import pytest

from pose2clip.cli import main
from pose2clip.eval.ratings import read_ratings

POSES = ["key/bow", "key/t_pose"]
TEXTS = ["bow", "t_pose"]
ANN = "rater,pose_id,text_id,score,repeat\nann,key/bow,bow,0.9,0\nann,key/bow,t_pose,0.1,0\n" \
      "ann,key/t_pose,bow,0.2,0\nann,key/t_pose,t_pose,1,0\nann,key/bow,bow,0.8,1\n"
BOB = "\ufeffRATER,POSE_ID,TEXT_ID,SCORE\nbob,key/bow,bow,0.7\nbob,key/bow,t_pose,0\nbob,key/t_pose,bow,0.3\n" \
      "bob,key/t_pose,t_pose,0.95\n"


def _files(tmp_path, **contents):
    paths = []
    for name, text in contents.items():
        path = tmp_path / f"{name}.csv"
        path.write_text(text, encoding="utf-8")
        paths.append(path)
    return paths


def test_merge_joins_files_that_read_back(tmp_path, capsys):
    ann, bob = _files(tmp_path, ann=ANN, bob=BOB)
    out = tmp_path / "all.csv"
    assert main(["ratings", "merge", str(ann), str(bob), "-o", str(out)]) == 0
    assert f"wrote {out}: 9 ratings of 2 raters from 2 files" in capsys.readouterr().out
    lines = out.read_text().splitlines()
    assert lines[0] == "rater,pose_id,text_id,score,repeat" and len(lines) == 1 + 5 + 4
    ratings = read_ratings(out, POSES, TEXTS)
    assert ratings.raters == ["ann", "bob"] and ratings.per_rater[1, 1, 1] == 0.95
    assert ratings.retest() == {"ann": (pytest.approx(0.1), 1)}
    assert main(["ratings", "merge", str(ann), "-o", str(out)]) == 2  # an existing OUT needs --overwrite
    assert "pass --overwrite" in capsys.readouterr().err


def test_every_conflict_is_one_line_and_nothing_is_written(tmp_path, capsys):
    again = ANN.replace("ann,key/t_pose,t_pose,1,0", "ann,key/t_pose,t_pose,0.5,0")
    ann, bob, ann2 = _files(tmp_path, ann=ANN, bob=BOB, ann2=again)
    out = tmp_path / "all.csv"
    assert main(["ratings", "merge", str(ann), str(bob), str(ann2), "-o", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    conflicts = [line for line in err if "conflict:" in line]
    assert len(conflicts) == 5  # all five of ann's rows, found again in ann2
    assert any(f"{ann2}, row 5: field 'rater,pose_id,text_id'" in line and f"already at {ann}, row 5" in line
               and "score 1 there, 0.5 here" in line for line in conflicts), conflicts
    assert any("(ann, key/bow, bow, repeat) already at" in line for line in conflicts)
    assert err[-1] == f"pose2clip ratings merge: error: 5 conflicting rows (above); nothing written to {out}"
    assert not out.exists()


def test_a_bad_file_is_one_line_naming_the_row(tmp_path, capsys):
    ann, bad = _files(tmp_path, ann=ANN, bad="rater,pose_id,text_id,score\ncarl,key/bow,bow,1.5\n")
    assert main(["ratings", "merge", str(ann), str(bad), "-o", str(tmp_path / "all.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{bad}, row 2: field 'score': expected a number in [0, 1]" in err, err


def test_no_files_is_a_usage_error(tmp_path, capsys):
    assert main(["ratings", "merge", "-o", str(tmp_path / "all.csv")]) == 2
    assert "expected one or more ratings CSVs" in capsys.readouterr().err
