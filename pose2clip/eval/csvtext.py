"""The text of the evaluation's UTF-8 CSV files (texts, ratings), read so that a bad byte is one
error naming the file, the row and the column it stands in."""

from __future__ import annotations

import codecs
import os
import unicodedata
from pathlib import Path

from pose2clip.formats.errors import PoseDataError


def read_csv_text(path: str | os.PathLike, what: str) -> str:
    """The text of a UTF-8 CSV file (a UTF-8 BOM allowed), ``what`` naming a good file in errors.

    A missing or unreadable file raises ``PoseDataError`` (field ``file``); a byte that is not
    UTF-8 raises one naming its row (the header is row 1, as a spreadsheet numbers them) and the
    header column it stands in (counted by commas on its line: a quoted comma before it shifts
    the count), e.g. ``ratings.csv, row 3: field 'rater': expected UTF-8 text, found byte 0x80``.
    """
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise PoseDataError(str(path), "file", what, "no such file") from None
    except OSError as error:
        raise PoseDataError(str(path), "file", what, error.strerror or str(error)) from None
    body = data[len(codecs.BOM_UTF8):] if data.startswith(codecs.BOM_UTF8) else data
    try:
        return body.decode("utf-8")
    except UnicodeDecodeError as error:
        start = error.start
        row = body.count(b"\n", 0, start) + 1
        line_start = body.rfind(b"\n", 0, start) + 1
        column = body.count(b",", line_start, start)
        header = body.split(b"\n", 1)[0].decode("utf-8", errors="replace").split(",")
        if row == 1:
            field = "header"
        elif column < len(header):
            field = header[column].strip().lower() or f"column {column + 1}"
        else:
            field = f"column {column + 1}"
        raise PoseDataError(f"{path}, row {row}", field, "UTF-8 text (save the file as UTF-8)",
                            f"byte 0x{body[start]:02x} at character {start - line_start + 1} of the row") from None


def has_visible_character(text: str) -> bool:
    """Whether ``text`` holds a character that shows: a letter, mark, number, punctuation or symbol.

    Spaces, zero-width characters (U+200B ...), other format and control characters do not count.
    """
    return any(unicodedata.category(c)[0] in "LMNPS" for c in text)
