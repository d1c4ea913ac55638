"""Reading a user's text file: every failure one line naming the file (never a traceback)."""

from __future__ import annotations

from pathlib import Path

from .errors import MissionError


def read_utf8(path: Path) -> str:
    """The file's text; a :class:`MissionError` naming the file when it cannot be read or is not
    UTF-8 (TOML and JSON files are)."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MissionError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        byte = exc.object[exc.start : exc.start + 1]
        raise MissionError(f"{path}: not a UTF-8 text file (byte {exc.start} is {byte!r})") from None
