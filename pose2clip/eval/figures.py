"""The report's figures: ``matrices.png`` (the ground truth and each method's normalised matrix)
and ``forest.png`` (each method's score with its interval, its chance band and the human ceiling).

Both are drawn by matplotlib's Agg backend with DejaVu Sans and, for texts in Chinese, Japanese
or Korean, Noto Sans CJK (Debian's ``fonts-noto-cjk``, found at ``CJK_FONT_FILES`` or by
fontconfig name; without it CJK characters show as boxes). ``matrices.png`` is at most
``MAX_PX`` pixels on either side: its panels wrap into rows and its resolution drops until it fits.
"""

from __future__ import annotations

import math
import os
import textwrap
from collections.abc import Mapping, Sequence
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from pose2clip.formats.atomic import atomic_path

CELL_IN = 0.28  # one matrix cell, inches
THUMB_ROW_IN = 0.42  # the height of a row when it carries a pose thumbnail
DPI = 150
MAX_PX = 4000
"""The largest side of ``matrices.png`` in pixels."""
MAX_ID_CHARS = 30  # characters of a pose id in the figure
WRAP_CHARS = 24  # characters per line of a text's label
LABEL_PT = 5.5
LINE_IN = LABEL_PT * 1.25 / 72  # one line of a label
CHAR_IN = LABEL_PT * 0.5 / 72  # about one character's width
CJK_FAMILY = "Noto Sans CJK JP"
CJK_FONT_FILES = ("/usr/share/fonts/opentype/noto/NotoSansCJK-Regular.ttc",)
"""Where Debian's ``fonts-noto-cjk`` puts the regular weight."""


@lru_cache(maxsize=1)
def font_families() -> tuple[str, ...]:
    """DejaVu Sans, then Noto Sans CJK where installed (matplotlib falls back glyph by glyph)."""
    from matplotlib import font_manager

    for path in CJK_FONT_FILES:
        if Path(path).is_file():
            font_manager.fontManager.addfont(path)
    try:
        font_manager.findfont(font_manager.FontProperties(family=CJK_FAMILY), fallback_to_default=False)
    except ValueError:
        return ("DejaVu Sans",)
    return ("DejaVu Sans", CJK_FAMILY)


@contextmanager
def _fonts():
    import matplotlib

    with matplotlib.rc_context({"font.family": list(font_families())}):
        yield


def _short(text: str, limit: int = MAX_ID_CHARS) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"


def wrap_label(text: str, width: int = WRAP_CHARS) -> str:
    """The whole text on lines of at most ``width`` characters (words kept whole where they fit)."""
    return "\n".join(textwrap.wrap(text, width, break_long_words=True, break_on_hyphens=False)) or text


def crop_thumbnails(thumbnails: np.ndarray, pad: int = 2) -> np.ndarray:
    """Crop (P, h, w, 3) renders to one square box around every figure (the same box for all,
    so the figures keep their relative size); floats are taken as [0, 1], returned as uint8.

    The background is each image's corner colour; a pixel more than 8/255 away from it in any
    channel is the figure. Images that are all background come back uncropped.
    """
    images = np.asarray(thumbnails)
    if images.dtype != np.uint8:
        images = (np.clip(np.asarray(images, dtype=np.float64), 0.0, 1.0) * 255).round().astype(np.uint8)
    corner = images[:, :1, :1, :].astype(np.int16)
    figure = (np.abs(images.astype(np.int16) - corner) > 8).any(axis=(0, 3))
    if not figure.any():
        return images
    rows, cols = np.flatnonzero(figure.any(axis=1)), np.flatnonzero(figure.any(axis=0))
    h, w = figure.shape
    side = min(max(rows[-1] - rows[0], cols[-1] - cols[0]) + 1 + 2 * pad, h, w)
    top = int(np.clip((rows[0] + rows[-1] + 1 - side) // 2, 0, h - side))
    left = int(np.clip((cols[0] + cols[-1] + 1 - side) // 2, 0, w - side))
    return images[:, top:top + side, left:left + side]


def _save(fig, path: str | os.PathLike, dpi: float) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return Path(path)


def plot_matrices(path: str | os.PathLike, matrices: Sequence[tuple[str, np.ndarray]], pose_ids: Sequence[str],
                  texts: Sequence[str], thumbnails: np.ndarray | None = None) -> Path:
    """Save one PNG of (title, normalised (P, T) matrix) heatmaps on a shared 0-1 scale.

    Poses run down the rows (their ids at the left of each row of panels, and ``thumbnails``
    (P, h, w, 3) beside them when given), texts along the columns, each labelled with its
    whole text wrapped onto lines of ``WRAP_CHARS``. Cells are ``CELL_IN`` inches (wider where a
    label needs more lines; rows with thumbnails ``THUMB_ROW_IN`` high) at ``DPI``; the panels
    wrap into as many rows as keep the figure largest within ``MAX_PX`` pixels a side, and the
    resolution drops below ``DPI`` only as far as that bound needs.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n_poses, n_texts = len(pose_ids), len(texts)
    labels = [wrap_label(t) for t in texts]
    lines = max(label.count("\n") + 1 for label in labels)
    longest = max(len(line) for label in labels for line in label.split("\n"))
    cell_w = max(CELL_IN, lines * LINE_IN + 0.04)
    id_chars = max(len(_short(p)) for p in pose_ids)
    left = 0.25 + 0.055 * id_chars  # pose id labels
    if thumbnails is not None:
        thumbnails = crop_thumbnails(thumbnails)
    row_in = CELL_IN if thumbnails is None else THUMB_ROW_IN
    thumb_w = 0.0 if thumbnails is None else row_in * thumbnails.shape[2] / thumbnails.shape[1] + 0.08
    gap, top, bar = 0.25, 0.75, 0.9
    bottom = 0.3 + CHAR_IN * longest
    panel_w, panel_h = n_texts * cell_w, n_poses * row_in
    block_h = top + panel_h + bottom

    def size(per_row: int) -> tuple[float, float]:
        return left + thumb_w + per_row * (panel_w + gap) + bar, math.ceil(len(matrices) / per_row) * block_h

    def fits(per_row: int) -> float:
        w, h = size(per_row)
        return min(1.0, MAX_PX / (w * DPI), MAX_PX / (h * DPI))

    per_row = max(range(len(matrices), 0, -1), key=fits)  # the largest scale; on a tie the most panels a row
    width, height = size(per_row)
    dpi = DPI * fits(per_row)
    with _fonts():
        fig = Figure(figsize=(width, height), dpi=dpi)
        FigureCanvasAgg(fig)
        image = None
        for k, (title, matrix) in enumerate(matrices):
            row, col = divmod(k, per_row)
            y0 = height - (row + 1) * block_h + bottom

            def box(x_in: float, w_in: float, y0: float = y0) -> list[float]:
                return [x_in / width, y0 / height, w_in / width, panel_h / height]

            if col == 0 and thumbnails is not None:
                ax = fig.add_axes(box(left, thumb_w - 0.08))
                for i, thumb in enumerate(thumbnails):  # one image per row, a thin gap between rows
                    ax.imshow(thumb, extent=(-0.45, 0.45, i + 0.45, i - 0.45), interpolation="antialiased")
                ax.set_xlim(-0.5, 0.5)
                ax.set_xticks([])
                ax.set_yticks(range(n_poses), [_short(p) for p in pose_ids], fontsize=6)
                ax.set_ylim(n_poses - 0.5, -0.5)
            ax = fig.add_axes(box(left + thumb_w + col * (panel_w + gap), panel_w))
            image = ax.imshow(matrix, cmap="viridis", vmin=0.0, vmax=1.0, aspect="auto", interpolation="nearest")
            ax.set_title(title, fontsize=7)
            ax.set_xticks(range(n_texts), labels, rotation=90, fontsize=LABEL_PT, linespacing=1.0)
            if col == 0 and thumbnails is None:
                ax.set_yticks(range(n_poses), [_short(p) for p in pose_ids], fontsize=6)
            else:
                ax.set_yticks(range(n_poses), [""] * n_poses)
            ax.tick_params(length=1.5, pad=1.5)
        x = left + thumb_w + min(per_row, len(matrices)) * (panel_w + gap)
        cax = fig.add_axes([x / width, (height - block_h + bottom) / height, 0.12 / width, panel_h / height])
        bar_ = fig.colorbar(image, cax=cax)
        bar_.ax.tick_params(labelsize=6)
        bar_.set_label("column-normalised similarity / rating", fontsize=6)
        return _save(fig, path, dpi)


def plot_forest(path: str | os.PathLike, data: Mapping[str, Any]) -> Path:
    """Save ``forest.png`` from the report's data: one row per method (best first), its score (a dot)
    with its interval, its chance band (grey: the permutation null's central range, a tick at its
    mean), the human ceiling (dashed, its interval shaded) and the GROVE paper's score (an open
    diamond, labelled as the paper's). The interval is the ranking's (paired bootstrap over poses,
    and raters when several) where the run has one, else the score's own.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    methods, ranking, ceiling = data["methods"], data.get("ranking"), data.get("ceiling")
    order = ranking["order"] if ranking else list(methods)
    height = 1.6 + 0.4 * len(order)  # inches: the rows, the axis and the legend below it
    with _fonts():
        fig = Figure(figsize=(6.0, height), dpi=DPI)
        FigureCanvasAgg(fig)
        ax = fig.add_axes([0.25, 1.3 / height, 0.7, (height - 1.45) / height])
        if ceiling:
            ax.axvspan(ceiling["interval"][0], ceiling["interval"][1], color="tab:green", alpha=0.15, lw=0)
            ax.axvline(ceiling["value"], color="tab:green", ls="--", lw=1,
                       label=f"human ceiling ({ceiling['method']})")
        for i, name in enumerate(order):
            m = methods[name]
            if m.get("chance"):
                low, high = m["chance"]["range"]
                ax.barh(i, high - low, left=low, height=0.5, color="0.8", lw=0,
                        label="chance: permuted values (95% range)" if i == 0 else None)
                ax.plot([m["chance"]["mean"]] * 2, [i - 0.25, i + 0.25], color="0.45", lw=1)
            low, high = ranking["scores"][name]["interval"] if ranking else m["interval"]
            ax.plot([low, high], [i, i], color="tab:blue", lw=1.5)
            ax.plot(m["score"], i, "o", color="tab:blue", ms=4, label="score (ours), interval" if i == 0 else None)
            if m.get("paper_score") is not None:
                ax.plot(m["paper_score"], i, "D", mfc="none", mec="tab:red", ms=4,
                        label="GROVE paper's score (not ours)" if not any(
                            methods[n].get("paper_score") is not None for n in order[:i]) else None)
        ax.set_yticks(range(len(order)), order, fontsize=7)
        ax.set_ylim(len(order) - 0.5, -0.5)
        ax.set_xlabel("matrix score (the GROVE paper's measure)", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.4, -0.55 / (height - 1.45) - 0.05), ncol=2,
                  frameon=False)
        return _save(fig, path, DPI)
