"""The contact sheet of the named key poses (docs/img/key_poses.png): each pose rendered front and side.

    python -m pose2clip.render.key_pose_sheet docs/img/key_poses.png
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from pose2clip.sources.key_poses import KEY_POSE_NAMES, key_poses

if TYPE_CHECKING:
    from PIL import Image

SHEET_VIEWS: tuple[int, ...] = (0, 2)
"""Views of the contact sheet: indices into ``pose2clip.render.rig.VIEW_YAWS_DEG`` (front, right side)."""
SHEET_CROP = (0.1, 0.9)
"""Horizontal part of each render the sheet keeps (fractions of the width: 2 m around the body's axis)."""


def key_pose_sheet(names: Sequence[str] = KEY_POSE_NAMES, columns: int = 4, view_size: int = 160) -> "Image.Image":
    """A PIL image of the key poses rendered with the mannequin (pyrender, OSMesa): front and side views.

    Each cell shows ``SHEET_VIEWS`` of one pose side by side, each the ``SHEET_CROP`` part of the
    default 224-pixel render scaled to ``view_size`` pixels high, with the pose's name above them.
    """
    from pose2clip.gl import prepare_gl

    prepare_gl()
    from PIL import Image, ImageDraw

    from pose2clip.render.views import RenderSpec, ViewRenderer

    renderer = ViewRenderer(RenderSpec())
    try:
        images = [renderer.render(seq.arrays())[0] for seq in key_poses(names)]
    finally:
        renderer.close()
    label_h = 14
    size = images[0].shape[2]
    left, right = (round(f * size) for f in SHEET_CROP)
    tile_w = round(view_size * (right - left) / size)
    cell_w, cell_h = tile_w * len(SHEET_VIEWS), view_size + label_h
    rows = -(-len(names) // columns)
    sheet = Image.new("RGB", (columns * cell_w, rows * cell_h), "white")
    draw = ImageDraw.Draw(sheet)
    for k, (name, views) in enumerate(zip(names, images, strict=True)):
        x, y = (k % columns) * cell_w, (k // columns) * cell_h
        for v, view in enumerate(SHEET_VIEWS):
            tile = Image.fromarray(views[view][:, left:right]).resize((tile_w, view_size), Image.Resampling.LANCZOS)
            sheet.paste(tile, (x + v * tile_w, y + label_h))
        draw.text((x + 3, y + 1), name, fill="black")
    return sheet


def save_key_pose_sheet(path: str | Path, colours: int = 64) -> Path:
    """Write the contact sheet of every key pose as a palette PNG of ``colours`` colours (small, for docs)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    key_pose_sheet().quantize(colours, dither=0).save(path, optimize=True)
    return path


def main(argv: list[str] | None = None) -> None:
    """Command line: write the contact sheet of every key pose to ``PATH``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sheet", type=Path, help="the contact sheet PNG to write")
    args = parser.parse_args(argv)
    path = save_key_pose_sheet(args.sheet)
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")


if __name__ == "__main__":
    main()
