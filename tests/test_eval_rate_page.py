"""`pose2clip rate`: the rating page, built from a small evaluation set, driven in a real headless chromium.

The browser test needs Debian's ``chromium`` and ``chromium-driver`` (the Makefile's system
packages) and Selenium (the ``test`` extra); it is skipped when they are missing.
"""

import csv
import html.parser
import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from pose2clip.cli import main as pose2clip_main
from pose2clip.eval.evalset import load_eval_poses, write_eval_poses, write_texts
from pose2clip.eval.rate import RateOptions, rating_page, repeat_count, write_rating_page
from pose2clip.eval.ratings import read_ratings
from pose2clip.render.views import RenderSpec
from pose2clip.testing.generator import random_poses

CHROMIUM, CHROMEDRIVER = shutil.which("chromium"), shutil.which("chromedriver")
NEEDS_CHROMIUM = pytest.mark.skipif(CHROMIUM is None or CHROMEDRIVER is None,
                                    reason="needs Debian's chromium and chromium-driver "
                                           "(apt-get install chromium chromium-driver)")
POSES, TEXTS = 6, 3
SCHEDULE = ("return schedule(arguments[0]).map("
            "it => [DATA.poses[it.pose].id, it.repeat, it.texts.map(t => DATA.texts[t].id)])")
TEXT_ROWS = [("raise", "a person raising both arms", "paper"),
             ("sit_low", 'a person "sitting" low, <b>knees</b> bent', "challenge"),  # a comma, quotes and markup
             ("kick", "a person kicking", "challenge")]


@pytest.fixture(scope="module")
def eval_set(tmp_path_factory):
    """A POSES file of six random poses and a TEXTS file of three texts."""
    root = tmp_path_factory.mktemp("evalset")
    seq = random_poses(POSES, seed=4)
    ids = [f"random/{i}" for i in range(POSES)]
    write_eval_poses(root / "poses.npz", ids, [seq.take(np.array([i])) for i in range(POSES)])
    write_texts(root / "texts.csv", *zip(*TEXT_ROWS))
    return root / "poses.npz", root / "texts.csv", ids


@pytest.fixture(scope="module")
def page(eval_set, tmp_path_factory):
    """The rating page of ``eval_set``, two poses shown twice, small views."""
    poses, texts, _ = eval_set
    out = tmp_path_factory.mktemp("page") / "page.html"
    summary = write_rating_page(poses, texts, out, RateOptions(RenderSpec(image_size=96), repeat_share=0.3, progress=False))
    assert summary["repeats"] == 2 and summary["items"] == POSES + 2
    return out


class _Sources(html.parser.HTMLParser):
    """Every URL-valued attribute of a page (src, href, action, ...) and every tag name."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[str] = []
        self.tags: set[str] = set()

    def handle_starttag(self, tag, attrs):
        self.tags.add(tag)
        self.urls += [v for k, v in attrs if k in ("src", "href", "action", "data", "poster") and v]


def test_page_is_one_self_contained_file(page, eval_set):
    text = page.read_text()
    parser = _Sources()
    parser.feed(text)
    assert parser.urls == [] and not {"link", "iframe", "object", "embed"} & parser.tags  # nothing refers outside
    assert "default-src 'none'" in text  # and the browser is told to fetch nothing
    data = json.loads(text.split('id="page-data">', 1)[1].split("</script>", 1)[0])
    assert [p["id"] for p in data["poses"]] == eval_set[2]
    assert all(p["image"].startswith("data:image/png;base64,") for p in data["poses"])
    assert [t["id"] for t in data["texts"]] == [r[0] for r in TEXT_ROWS] and data["repeats"] == 2
    assert "<b>knees</b>" not in text  # markup in a text is data, never HTML
    assert len(set(p["image"] for p in data["poses"])) == POSES  # each pose its own render


def test_repeat_count_and_refusals(tmp_path, page, eval_set):
    assert [repeat_count(n, 0.15) for n in (1, 6, 20, 40)] == [1, 1, 3, 6]
    assert repeat_count(10, 0.0) == 0 and repeat_count(3, 1.0) == 3
    with pytest.raises(ValueError, match="repeat_share"):
        RateOptions(repeat_share=1.5)
    with pytest.raises(ValueError, match="one per pose"):
        rating_page(["a", "b"], ["data:"], ["t"], ["text"], 0, "title")
    with pytest.raises(FileExistsError, match="--overwrite"):
        write_rating_page(eval_set[0], eval_set[1], page)


def test_rate_command_writes_the_page(eval_set, tmp_path, capsys):
    out = tmp_path / "rate.html"
    argv = ["rate", str(eval_set[0]), str(eval_set[1]), "-o", str(out), "--image-size", "32", "--no-progress"]
    assert pose2clip_main(argv) == 0
    assert json.loads(capsys.readouterr().out)["items"] == POSES + 1
    assert out.read_text().startswith("<!DOCTYPE html>")
    assert pose2clip_main(argv) == 2  # the page exists: refused without --overwrite
    assert "--overwrite" in capsys.readouterr().err
    assert pose2clip_main([*argv, "--repeat-share", "2"]) == 2
    assert "repeat_share" in capsys.readouterr().err


# --- the page in a real browser -------------------------------------------------------------

def _browser(download_dir: Path):
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1280,1000"):
        options.add_argument(flag)
    options.add_experimental_option("prefs", {"download.default_directory": str(download_dir),
                                              "download.prompt_for_download": False})
    driver = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
    driver.execute_cdp_cmd("Page.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(download_dir)})
    return driver


def _wait(condition, seconds=10.0):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError("timed out waiting for the page")


def _item(driver):
    """The shown item: (pose id, repeat, [text ids in shown order])."""
    from selenium.webdriver.common.by import By

    item = driver.find_element(By.ID, "item")
    rows = driver.find_elements(By.CSS_SELECTOR, "#ratings .rating")
    return item.get_attribute("data-pose-id"), int(item.get_attribute("data-repeat")), [r.get_attribute("data-text-id") for r in rows]


def _start(driver, name, new_rater_confirmed=False):
    """Type a name and start; ``new_rater_confirmed``: the page asks first (others have answers here), say yes."""
    from selenium.webdriver.common.by import By

    field = driver.find_element(By.ID, "rater")
    field.clear()
    field.send_keys(name)
    driver.find_element(By.ID, "begin").click()
    if new_rater_confirmed:
        _wait(lambda: driver.find_element(By.ID, "confirm").is_displayed())
        assert f"No answers are stored for \u201c{name}\u201d" in driver.find_element(By.ID, "confirm-text").text
        driver.find_element(By.ID, "confirm-yes").click()
    _wait(lambda: driver.find_element(By.ID, "item").is_displayed())


def _rate_item(driver, step):
    """Move every slider of the shown item (clicks at a point of the track, and arrow keys); its values by text id."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    values = {}
    for k, row in enumerate(driver.find_elements(By.CSS_SELECTOR, "#ratings .rating")):
        slider = row.find_element(By.CSS_SELECTOR, "input[type=range]")
        assert "unrated" in row.get_attribute("class")
        width = slider.size["width"]
        fraction = [0.85, 0.2, 0.6][(k + step) % 3]
        ActionChains(driver).move_to_element_with_offset(slider, int((fraction - 0.5) * width), 0).click().perform()
        slider.send_keys(Keys.ARROW_LEFT, Keys.ARROW_LEFT)  # two steps of 0.01 down from where the click put it
        assert "unrated" not in row.get_attribute("class")
        score = int(slider.get_attribute("value")) / 100
        assert abs(score - (fraction - 0.02)) < 0.06  # the click landed where it was aimed
        assert row.find_element(By.CSS_SELECTOR, ".value").text == f"{score:.2f}"
        values[row.get_attribute("data-text-id")] = score
    return values


@pytest.mark.heavy
@NEEDS_CHROMIUM
def test_page_in_headless_chromium(page, eval_set, tmp_path):
    from selenium.webdriver.common.by import By

    pose_ids = eval_set[2]
    text_ids = [r[0] for r in TEXT_ROWS]
    downloads = tmp_path / "downloads"
    downloads.mkdir()
    driver = _browser(downloads)
    try:
        driver.get(page.as_uri())
        assert driver.execute_script("return performance.getEntriesByType('resource').length") == 0  # nothing fetched
        next_button = driver.find_element(By.ID, "next")
        _start(driver, "alice, the first")

        shown, expected = [], {}
        for step in range(3):
            pose, repeat, texts = _item(driver)
            assert sorted(texts) == sorted(text_ids)
            assert not next_button.is_enabled()  # every slider must be moved first
            expected[(pose, repeat)] = _rate_item(driver, step)
            shown.append((pose, repeat, texts))
            next_button.click()
        assert "3 of 8 items rated" in driver.find_element(By.ID, "progress-text").text

        driver.save_screenshot(str(tmp_path / "before-reload.png"))
        driver.refresh()  # the answers, the rater and the position are kept, once the rater confirms the name
        _wait(lambda: driver.find_element(By.ID, "confirm").is_displayed())
        assert not driver.find_element(By.ID, "item").is_displayed()
        assert driver.find_element(By.ID, "confirm-yes").text == "Continue as \u201calice, the first\u201d"
        assert "(9 answers stored)" in driver.find_element(By.ID, "confirm-text").text
        driver.find_element(By.ID, "confirm-yes").click()
        _wait(lambda: driver.find_element(By.ID, "item").is_displayed())
        assert "alice, the first" in driver.find_element(By.ID, "rater-label").text
        assert "Item 4 of 8" in driver.find_element(By.ID, "item-label").text
        driver.find_element(By.ID, "back").click()
        assert _item(driver) == shown[2]  # same order after the reload (seeded by the rater's name)
        for row in driver.find_elements(By.CSS_SELECTOR, "#ratings .rating"):
            slider = row.find_element(By.CSS_SELECTOR, "input[type=range]")
            assert int(slider.get_attribute("value")) / 100 == expected[shown[2][:2]][row.get_attribute("data-text-id")]
        driver.find_element(By.ID, "next").click()

        for step in range(3, POSES + 2):
            pose, repeat, texts = _item(driver)
            expected[(pose, repeat)] = _rate_item(driver, step)
            shown.append((pose, repeat, texts))
            driver.find_element(By.ID, "next").click()
        assert driver.find_element(By.ID, "finished").is_displayed()
        assert sorted(p for p, r, _ in shown if r == 0) == sorted(pose_ids)  # every pose once
        position = {(p, r): i for i, (p, r, _) in enumerate(shown)}
        repeated = [p for p, r, _ in shown if r == 1]
        assert len(repeated) == 2 and all(position[p, 1] > position[p, 0] + 1 for p in repeated)  # later, not next
        assert len({tuple(t) for _, _, t in shown}) > 1  # the texts' order changes from item to item

        driver.find_element(By.ID, "export").click()
        exported = _wait(lambda: [f for f in downloads.glob("*.csv")])
        csv_path = exported[0]
        _wait(lambda: csv_path.read_text().count("\n") == (POSES + 2) * TEXTS + 1)

        # the order is the rater's: the same for the same name, another for another name
        assert driver.execute_script(SCHEDULE, "alice, the first") == [[p, r, t] for p, r, t in shown]
        driver.find_element(By.ID, "switch-rater").click()
        _start(driver, "bob", new_rater_confirmed=True)
        bob = driver.execute_script(SCHEDULE, "bob")
        assert list(_item(driver)) == bob[0] and bob != driver.execute_script(SCHEDULE, "alice, the first")
    finally:
        driver.quit()

    rows = list(csv.DictReader(csv_path.open()))
    assert list(rows[0]) == ["rater", "pose_id", "text_id", "score", "repeat"]
    assert {r["rater"] for r in rows} == {"alice, the first"}
    assert {(r["pose_id"], int(r["repeat"]), r["text_id"]): float(r["score"]) for r in rows} == {
        (p, rep, t): s for (p, rep), values in expected.items() for t, s in values.items()}
    ratings = read_ratings(csv_path, pose_ids, text_ids)  # the evaluator reads it
    assert ratings.raters == ["alice, the first"]
    for (pose, repeat), values in expected.items():
        target = ratings.repeats if repeat else ratings.per_rater
        for text, score in values.items():
            assert target[0, pose_ids.index(pose), text_ids.index(text)] == pytest.approx(score)
    assert np.isfinite(ratings.ground_truth).all()
    assert set(ratings.retest()) == {"alice, the first"} and ratings.retest()["alice, the first"][1] == 2 * TEXTS
    assert load_eval_poses(eval_set[0]).ids == pose_ids


# --- the page at phone, tablet and laptop sizes; clicks, keys, pauses, names -----------------------

GEOMETRY = """
const vw = window.innerWidth, out = {vw: vw, scroll: document.documentElement.scrollWidth, rows: []};
const box = (el) => { const r = el.getBoundingClientRect(); return [r.left, r.right, r.top, r.bottom]; };
for (const row of document.querySelectorAll('#ratings .rating')) {
  out.rows.push({text: box(row.querySelector('.text')), slider: box(row.querySelector('input')),
                 value: box(row.querySelector('.value')), low: box(row.querySelector('.low')),
                 high: box(row.querySelector('.high'))});
}
out.sheet = box(document.getElementById('sheet'));
out.buttons = ['next', 'back', 'export'].map((id) => box(document.getElementById(id)));
return out;
"""


def _viewport(driver, width, height):
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                           {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": width < 700})


@pytest.mark.heavy
@NEEDS_CHROMIUM
@pytest.mark.parametrize("width,height", [(360, 740), (768, 1024), (1366, 768)])
def test_page_fits_and_its_sliders_work_at_each_size(page, tmp_path, width, height):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    driver = _browser(tmp_path)
    try:
        _viewport(driver, width, height)
        driver.get(page.as_uri())
        _start(driver, "geometry")
        driver.save_screenshot(str(tmp_path / f"page-{width}.png"))
        g = driver.execute_script(GEOMETRY)
        assert g["vw"] == width and g["scroll"] <= width  # nothing sticks out sideways
        for row in g["rows"]:
            for part in ("text", "slider", "value", "low", "high"):
                left, right, _, _ = row[part]
                assert 0 <= left and right <= width, (part, row[part])
            assert row["slider"][1] - row["slider"][0] >= 150  # long enough to aim at
            assert row["slider"][3] - row["slider"][2] >= 24  # tall enough to touch
        for left, right, _, _ in g["buttons"]:
            assert 0 <= left and right <= width
        assert g["sheet"][3] - g["sheet"][2] >= (150 if width < 700 else 60)  # the views stay legible
        if width < 700:  # the text above its slider
            assert all(row["text"][3] <= row["slider"][2] + 1 for row in g["rows"])

        rows = driver.find_elements(By.CSS_SELECTOR, "#ratings .rating")
        for k, row in enumerate(rows):
            slider = row.find_element(By.CSS_SELECTOR, "input[type=range]")
            driver.execute_script("arguments[0].scrollIntoView({block: 'center'})", slider)
            assert "unrated" in row.get_attribute("class")
            assert row.find_element(By.CSS_SELECTOR, ".value").text == "unrated"
            offset = 0 if k == 0 else int((0.9 - 0.5) * slider.size["width"])  # the first: its very centre
            ActionChains(driver).move_to_element_with_offset(slider, offset, 0).click().perform()
            assert "unrated" not in row.get_attribute("class")
            value = float(row.find_element(By.CSS_SELECTOR, ".value").text)
            assert abs(value - (0.5 if k == 0 else 0.9)) < 0.06
        assert driver.find_element(By.ID, "next").is_enabled()  # the centre click counted
    finally:
        driver.quit()


@pytest.mark.heavy
@NEEDS_CHROMIUM
def test_keyboard_pause_points_and_a_mistyped_name(page, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    paused = tmp_path / "paused.html"
    content = page.read_text()
    assert content.count('"pause_every": 20') == 1
    paused.write_text(content.replace('"pause_every": 20', '"pause_every": 2'))
    driver = _browser(tmp_path)
    try:
        driver.get(paused.as_uri())
        _start(driver, "alice")
        for item in range(2):
            first = driver.find_element(By.CSS_SELECTOR, "#ratings input[type=range]")
            driver.execute_script("arguments[0].focus()", first)
            active = driver.switch_to.active_element
            active.send_keys(Keys.ARROW_RIGHT, Keys.ARROW_RIGHT, Keys.ARROW_RIGHT, Keys.ENTER)  # 0.53, then on
            for _ in range(TEXTS - 1):
                driver.switch_to.active_element.send_keys(Keys.ENTER)  # 0.50 as shown: an answer too
            assert driver.switch_to.active_element.get_attribute("id") == "next"
            values = [r.find_element(By.CSS_SELECTOR, ".value").text
                      for r in driver.find_elements(By.CSS_SELECTOR, "#ratings .rating")]
            assert values == ["0.53"] + ["0.50"] * (TEXTS - 1)
            driver.switch_to.active_element.send_keys(Keys.ENTER)  # Next, by keyboard
        _wait(lambda: driver.find_element(By.ID, "pause").is_displayed())  # after every 2 items
        assert "2 of 8 items rated" in driver.find_element(By.ID, "pause-text").text
        assert not driver.find_element(By.ID, "item").is_displayed()
        driver.find_element(By.ID, "continue").click()
        assert "Item 3 of 8" in driver.find_element(By.ID, "item-label").text

        driver.find_element(By.ID, "switch-rater").click()
        field = driver.find_element(By.ID, "rater")
        field.send_keys("alcie")  # a typo: the page asks before starting a new order
        driver.find_element(By.ID, "begin").click()
        _wait(lambda: driver.find_element(By.ID, "confirm").is_displayed())
        assert "Raters with answers here: alice" in driver.find_element(By.ID, "confirm-text").text
        driver.find_element(By.ID, "confirm-no").click()
        assert not driver.find_element(By.ID, "confirm").is_displayed()
        assert not driver.find_element(By.ID, "item").is_displayed()
        _start(driver, "alice")  # her own name: no question, her place kept
        assert "Item 3 of 8" in driver.find_element(By.ID, "item-label").text
    finally:
        driver.quit()
