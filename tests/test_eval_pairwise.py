"""Pairwise judgements: the CSV's errors, the Bradley-Terry fit recovering a known order, and a
pairwise session in chromium round-tripping into a ratings file the eval reads as ground truth."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from scipy.stats import spearmanr

from pose2clip.cli import main
from pose2clip.eval.pairwise import bradley_terry, pairwise_ratings_csv, read_pairwise
from pose2clip.eval.rate import RateOptions, write_rating_page
from pose2clip.eval.ratings import check_ground_truth_varies, read_ratings
from pose2clip.formats.errors import PoseDataError
from pose2clip.render.views import RenderSpec

POSE_IDS = ["p0", "p1", "p2", "p3"]
TEXT_IDS = ["t0", "t1"]


def _csv(tmp_path, text):
    path = tmp_path / "pairs.csv"
    path.write_text("rater,text_id,pose_a,pose_b,choice\n" + text)
    return path


@pytest.mark.parametrize("row,words", [
    ("ann,t9,p0,p1,a\n", "row 2: field 'text_id': expected one of the 2 text ids, found unknown id 't9'"),
    ("ann,t0,p0,px,a\n", "row 2: field 'pose_b': expected one of the 4 pose ids, found unknown id 'px'"),
    ("ann,t0,p0,p0,a\n", "row 2: field 'pose_b': expected a pose other than pose_a"),
    ("ann,t0,p0,p1,left\n", "row 2: field 'choice': expected a or b"),
    (",t0,p0,p1,a\n", "row 2: field 'rater'"),
])
def test_bad_pairwise_rows(tmp_path, row, words):
    with pytest.raises(PoseDataError, match=words):
        read_pairwise(_csv(tmp_path, row), POSE_IDS, TEXT_IDS)


def test_bradley_terry_recovers_a_known_order():
    rng = np.random.default_rng(0)
    n = 12
    truth = np.stack([np.linspace(2, -2, n), rng.permutation(np.linspace(2, -2, n))], axis=1)  # two texts
    judgements = {}
    for t in range(2):
        pairs = []
        for _ in range(600):
            i, j = rng.choice(n, 2, replace=False)
            p_i = 1 / (1 + np.exp(truth[j, t] - truth[i, t]))  # Bradley-Terry: P(i beats j)
            pairs.append((i, j) if rng.random() < p_i else (j, i))
        judgements[t] = pairs
    strengths = bradley_terry(judgements, n)
    for t in range(2):
        assert spearmanr(strengths[:, t], truth[:, t]).statistic > 0.95
        assert abs(strengths[:, t].mean()) < 1e-6  # centred log-strengths
    text = pairwise_ratings_csv(strengths, [f"p{i}" for i in range(n)], TEXT_IDS)
    rows = list(csv.DictReader(text.splitlines()))
    scores = np.array([float(r["score"]) for r in rows]).reshape(n, 2)
    assert {r["rater"] for r in rows} == {"bradley-terry"}
    np.testing.assert_allclose(scores.min(axis=0), 0) and np.testing.assert_allclose(scores.max(axis=0), 1)
    assert np.argmax(scores[:, 0]) == np.argmax(strengths[:, 0])


CHROMIUM_MISSING = pytest.importorskip("shutil").which("chromium") is None


@pytest.mark.skipif(CHROMIUM_MISSING, reason="needs Debian's chromium and chromium-driver")
def test_a_pairwise_session_round_trips_into_a_score(tmp_path, capsys):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    from pose2clip.eval.evalset import write_eval_poses, write_texts
    from pose2clip.testing.generator import random_poses
    from test_eval_rate_page import _browser, _start, _viewport, _wait  # pytest puts tests/ on the path

    seq = random_poses(5, seed=2)
    ids = [f"random/{i}" for i in range(5)]
    poses = write_eval_poses(tmp_path / "poses.npz", ids, [seq.take(np.array([i])) for i in range(5)])
    texts = write_texts(tmp_path / "texts.csv", ["up", "down"], ["a person raising both arms", "a person squatting"],
                        ["g", "g"])
    page = tmp_path / "pairs.html"
    summary = write_rating_page(poses, texts, page, RateOptions(RenderSpec(image_size=64), progress=False,
                                                                pairwise=True, pairs_per_text=4))
    assert summary["mode"] == "pairwise" and summary["items"] == 8
    downloads = tmp_path / "downloads"
    downloads.mkdir()
    driver = _browser(downloads)
    clicks = []
    try:
        driver.get(page.as_uri())
        _start(driver, "pat")
        for step in range(8):
            text_id = driver.find_element(By.ID, "item").get_attribute("data-text-id")
            a = driver.execute_script("const it = items[state.current]; "
                                      "return [DATA.poses[it.a].id, DATA.poses[it.b].id]")
            # the rule: on 'up' the lower-numbered pose fits better, on 'down' the higher one
            better_a = (ids.index(a[0]) < ids.index(a[1])) == (text_id == "up")
            if step % 2:
                driver.find_element(By.ID, "pick-a" if better_a else "pick-b").click()
            else:  # by keyboard
                ActionChains(driver).send_keys("1" if better_a else "2").perform()
            clicks.append((text_id, a[0], a[1], "a" if better_a else "b"))
            assert driver.execute_script("return state.current") == step + 1, step
        assert driver.find_element(By.ID, "finished").is_displayed()
        driver.find_element(By.ID, "review").click()  # the last pair again, on a phone's screen
        _viewport(driver, 360, 740)
        sizes = driver.execute_script("const r = (id) => document.getElementById(id).getBoundingClientRect(); "
                                      "return [document.documentElement.scrollWidth, r('pair-a').height, "
                                      "r('pick-a').right, r('pick-b').right]")
        assert sizes[0] <= 360 and sizes[1] >= 120 and max(sizes[2:]) <= 360  # legible views, nothing cut
        driver.find_element(By.ID, "export").click()
        exported = _wait(lambda: [f for f in downloads.glob("pairs-*.csv")])
        _wait(lambda: exported[0].read_text().count("\n") == 9)
    finally:
        driver.quit()
    rows = list(csv.reader(exported[0].open()))
    assert rows[0] == ["rater", "text_id", "pose_a", "pose_b", "choice"]
    assert [tuple(r[1:]) for r in rows[1:]] == clicks and {r[0] for r in rows[1:]} == {"pat"}

    out = tmp_path / "bt.csv"
    assert main(["ratings", "from-pairwise", str(exported[0]), "--poses", str(poses), "--texts", str(texts),
                 "-o", str(out)]) == 0
    assert "from 8 judgements" in capsys.readouterr().out
    ratings = read_ratings(out, ids, ["up", "down"])  # the eval's ground truth
    check_ground_truth_varies(ratings)
    g = ratings.ground_truth
    for text_id, a, b, choice in clicks:  # each judged pair comes out the way it was judged
        t = ["up", "down"].index(text_id)
        winner, loser = (a, b) if choice == "a" else (b, a)
        assert g[ids.index(winner), t] > g[ids.index(loser), t]
