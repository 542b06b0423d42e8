"""Contact sheets: the five views of a pose side by side in one PNG, for a person to look at."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from pose2clip.render.rig import VIEW_YAWS_DEG


def contact_sheet(views: np.ndarray, title: str = "") -> Image.Image:
    """One image of the views (V, H, W, 3) in a row, each labelled with its yaw, and a title."""
    v, h, w, _ = views.shape
    label_h = 14
    sheet = Image.new("RGB", (v * w, h + label_h), "white")
    draw = ImageDraw.Draw(sheet)
    for k in range(v):
        sheet.paste(Image.fromarray(views[k]), (k * w, label_h))
        draw.text((k * w + 3, 1), f"yaw {VIEW_YAWS_DEG[k]:g}", fill="black")
    if title:
        draw.text((v * w - 7 * len(title) - 3, 1), title, fill="black")
    return sheet


def sheet_path(directory: str | os.PathLike, pose_row: int) -> Path:
    """File of the contact sheet of one pose-store row."""
    return Path(directory) / f"pose-{int(pose_row):08d}.png"


def save_contact_sheets(directory: str | os.PathLike, pose_rows: np.ndarray, images: np.ndarray) -> None:
    """Write one contact sheet per pose (images (N, V, H, W, 3)), named by pose-store row."""
    Path(directory).mkdir(parents=True, exist_ok=True)
    for row, views in zip(pose_rows, images, strict=True):
        contact_sheet(views, f"row {int(row)}").save(sheet_path(directory, row))
