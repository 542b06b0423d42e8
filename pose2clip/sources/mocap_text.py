"""Reading the text of a mocap file (BVH, ASF, AMC), plain or gzip-compressed."""

from __future__ import annotations

import codecs
import gzip
import zlib
from pathlib import Path

from pose2clip.formats.errors import PoseDataError

GZIP_MAGIC = b"\x1f\x8b"


def decode_mocap_text(raw: bytes) -> tuple[str, str | None]:
    """Text of a mocap file's bytes and a note on how it was decoded (None: plain UTF-8/ASCII).

    A UTF-8 byte-order mark is dropped; UTF-16 (with a byte-order mark, or without one where
    every other byte is zero) is decoded as such;
    bytes that are not UTF-8 (a Latin-1 or cp1252 character in a comment or a name, as in the
    HDM05 files) are read as cp1252, or Latin-1 where cp1252 leaves a byte undefined. Line ends
    (CR LF, CR alone) become LF.
    """
    note = None
    head = raw[:400]
    if raw[:2] in (codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE):
        text, note = raw.decode("utf-16", errors="replace"), "UTF-16 text"
    elif len(head) >= 8 and head[1::2].count(0) > 0.9 * len(head[1::2]):
        text, note = raw.decode("utf-16-le", errors="replace"), "UTF-16 text (little-endian, no byte-order mark)"
    elif len(head) >= 8 and head[0::2].count(0) > 0.9 * len(head[0::2]):
        text, note = raw.decode("utf-16-be", errors="replace"), "UTF-16 text (big-endian, no byte-order mark)"
    elif raw[:3] == codecs.BOM_UTF8:
        text, note = raw[3:].decode("utf-8", errors="replace"), "UTF-8 with a byte-order mark"
    else:
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            where = f"byte 0x{raw[exc.start]:02x} at offset {exc.start}"
            try:
                text, note = raw.decode("cp1252"), f"not UTF-8 ({where}): read as cp1252"
            except UnicodeDecodeError:
                text, note = raw.decode("latin-1"), f"not UTF-8 ({where}): read as Latin-1"
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text, note


def read_mocap_text(path: str | Path, kind: str, notes: list[str] | None = None) -> str:
    """The text of a mocap file; gzip is recognised by its magic bytes.

    Raises FileNotFoundError for a missing file and PoseDataError naming the file for an
    unreadable, corrupt or truncated gzip stream or bytes that hold no text (NUL bytes). How
    the text was decoded, when not plain UTF-8, is appended to ``notes``.
    """
    path = Path(path)
    raw = path.read_bytes()
    if raw[:2] == GZIP_MAGIC:
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError, zlib.error) as exc:
            raise PoseDataError(
                str(path),
                "file",
                f"a complete gzip-compressed {kind} file",
                f"a corrupt gzip stream ({exc})",
            ) from exc
    text, note = decode_mocap_text(raw)
    if "\x00" in text:
        raise PoseDataError(str(path), "file", f"a {kind} text file", "bytes that are not text (NUL bytes)")
    if note and notes is not None:
        notes.append(note)
    return text
