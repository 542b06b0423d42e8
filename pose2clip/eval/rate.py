"""`pose2clip rate`: one self-contained HTML page that collects ratings of poses against texts.

The page (template ``rate_page.html`` beside this module) holds everything it needs: each
pose's five-view contact sheet (:func:`pose2clip.render.contact_sheet.contact_sheet` of the
render stage's views) as a PNG data URI, the texts, and its script inline; a
Content-Security-Policy forbids any fetch. A rater types a name; the name seeds the order of
the poses and of the texts on each item (so a reload shows the same order), and ``repeats`` of
the poses come back a second time, later, to measure the rater's consistency. Each text has a
0-1 slider that counts once it has been moved; answers are kept in the browser's
localStorage under the page's id and the rater's name. The export button saves the ratings
CSV the evaluator reads (:func:`pose2clip.eval.ratings.read_ratings`):
``rater,pose_id,text_id,score,repeat``, ``repeat`` = 1 on a second showing.
"""

from __future__ import annotations

import base64
import hashlib
import html
import io
import json
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Annotated

import numpy as np
from tyro.conf import OmitArgPrefixes, Positional, arg

from pose2clip.checks import at_least, within
from pose2clip.cli_app import Command
from pose2clip.render.views import RenderSpec

TEMPLATE = "rate_page.html"
RENDER_BATCH = 8  # poses rendered per ViewRenderer call


@dataclass
class RateOptions:
    """How the rating page looks: the renders, the repeated items, the title."""

    render: Annotated[OmitArgPrefixes[RenderSpec], arg(name="renderer")] = field(
        default_factory=lambda: RenderSpec(image_size=200))
    """body, renderer and the size of each of the five views"""
    repeat_share: float = 0.15
    """share of the poses each rater sees a second time (at least one when above 0)"""
    title: str = "How well does each sentence describe the pose?"
    """the page's heading"""
    pause_every: int = 20
    """offer a pause after every this many items (0: never)"""
    pairwise: bool = False
    """pairwise mode: two poses per item, "which fits the text better?" (export: rater,text_id,pose_a,pose_b,choice)"""
    pairs_per_text: int = 0
    """pairwise mode: random pose pairs per text and rater (0: twice the number of poses)"""
    progress: bool = True
    """show a progress bar while rendering"""

    def __post_init__(self) -> None:
        within(self, "repeat_share", 0.0, 1.0)
        at_least(self, 0, "pause_every", "pairs_per_text")


@dataclass
class RateArgs:
    """Write one self-contained HTML page to collect ratings of poses against texts (no server, no network)."""

    poses: Annotated[Positional[Path], arg(metavar="POSES")]
    """evaluation poses: a canonical pose file, one one-frame sequence per pose (the id is its name)"""
    texts: Annotated[Positional[Path], arg(metavar="TEXTS")]
    """evaluation texts: CSV with header text_id,text,group"""
    out: Annotated[Path, arg(aliases=("-o",))]
    """the HTML page to write"""
    options: Annotated[RateOptions, arg(name="")] = field(default_factory=RateOptions)
    overwrite: bool = False
    """replace an existing page (raters' stored answers belong to the page's content, not its file)"""


def repeat_count(poses: int, share: float) -> int:
    """How many poses are shown twice: ``share`` of them rounded, at least one when ``share`` > 0."""
    if poses < 1:
        raise ValueError(f"poses: expected at least one pose, found {poses}")
    return 0 if share <= 0 else min(poses, max(1, round(share * poses)))


def sheet_data_uri(views: np.ndarray) -> str:
    """A PNG data URI of one pose's five views (V, H, W, 3) side by side, labelled with their yaws."""
    from pose2clip.render.contact_sheet import contact_sheet

    buffer = io.BytesIO()
    contact_sheet(views).save(buffer, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def render_sheets(poses: dict[str, np.ndarray], spec: RenderSpec, progress: bool = False) -> list[str]:
    """Contact-sheet data URIs of every pose (fields (P, ...)), rendered in batches with one ViewRenderer."""
    from tqdm import tqdm

    from pose2clip.render.views import ViewRenderer

    n = len(poses["root_orient"])
    renderer = ViewRenderer(spec)
    sheets = []
    try:
        with tqdm(total=n, desc="rendering poses", unit="pose", disable=not progress) as bar:
            for start in range(0, n, RENDER_BATCH):
                batch = {k: np.asarray(v)[start:start + RENDER_BATCH] for k, v in poses.items()}
                sheets += [sheet_data_uri(views) for views in renderer.render(batch)]
                bar.update(len(batch["root_orient"]))
    finally:
        renderer.close()
    return sheets


def rating_page(pose_ids: list[str], sheets: list[str], text_ids: list[str], texts: list[str],
                repeats: int, title: str, pause_every: int = 20, pairs_per_text: int | None = None) -> str:
    """The page's HTML: the template with its title and its data (poses with their sheets, texts, repeats,
    the pause interval; the page id hashes all but the pause interval, so changing it keeps raters' answers).
    ``pairs_per_text``: a pairwise page with that many pairs per text (None: the slider page)."""
    if len(pose_ids) != len(sheets):
        raise ValueError(f"sheets: expected one per pose ({len(pose_ids)}), found {len(sheets)}")
    if len(text_ids) != len(texts) or not text_ids:
        raise ValueError(f"texts: expected one text per text id and at least one, found {len(texts)} for {len(text_ids)} ids")
    task = [pose_ids, sheets, text_ids, texts, repeats]
    if pairs_per_text is not None:  # a pairwise page is another task: its own id
        task += ["pairwise", pairs_per_text]
    content = json.dumps(task, ensure_ascii=False)
    data = {
        "page_id": hashlib.sha256(content.encode()).hexdigest()[:16],
        "repeats": repeats,
        "pause_every": pause_every,
        "mode": "sliders" if pairs_per_text is None else "pairwise",
        "pairs_per_text": pairs_per_text or 0,
        "poses": [{"id": p, "image": s} for p, s in zip(pose_ids, sheets, strict=True)],
        "texts": [{"id": i, "text": t} for i, t in zip(text_ids, texts, strict=True)],
    }
    # Inside <script>, "<" is written as \u003c so that no text can close the element.
    payload = json.dumps(data, ensure_ascii=False).replace("<", "\\u003c")
    template = files("pose2clip.eval").joinpath(TEMPLATE).read_text(encoding="utf-8")
    return template.replace("__TITLE__", html.escape(title)).replace("__DATA__", payload)


def write_rating_page(poses_path: Path, texts_path: Path, out: Path, options: RateOptions | None = None,
                      overwrite: bool = False) -> dict:
    """Render the evaluation set's poses and write the rating page to ``out``; returns a summary."""
    from pose2clip.eval.evalset import load_eval_poses, load_texts
    from pose2clip.formats.atomic import write_text_atomic

    options = options or RateOptions()
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out}: exists; pass --overwrite to replace it")
    poses = load_eval_poses(poses_path)
    texts = load_texts(texts_path)
    sheets = render_sheets(poses.poses, options.render, options.progress)
    repeats = repeat_count(len(poses), options.repeat_share)
    pairs = (options.pairs_per_text or 2 * len(poses)) if options.pairwise else None
    page = rating_page(list(poses.ids), sheets, list(texts.ids), list(texts.texts), repeats, options.title,
                       options.pause_every, pairs)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, page)
    items = len(texts.ids) * pairs if pairs else len(poses) + repeats
    return {"page": str(out), "poses": len(poses), "texts": len(texts.ids), "repeats": repeats,
            "mode": "pairwise" if pairs else "sliders", "items": items, "bytes": len(page.encode())}


def run_rate(args: RateArgs) -> int:
    """Run `pose2clip rate`: write the page, print its summary."""
    summary = write_rating_page(args.poses, args.texts, args.out, args.options, args.overwrite)
    print(json.dumps(summary, indent=1))
    return 0


COMMANDS = (Command("rate", RateArgs, run_rate),)
