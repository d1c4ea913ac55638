"""Checks the fly scripts run before anything flies (written beside them by ``rhf-opt export``).

Every file a fly script would upload or stream must be the one the export wrote and checked: its
SHA-256 as export.json records it, every row whole and every number finite, every position inside
the export's bounds (the written curves' box grown by the position error it allows). Standard
library only: the flight computer needs no rhf-opt.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
from pathlib import Path


class FlightFileError(Exception):
    """A file a fly script would send to a vehicle is missing, damaged or out of bounds."""


def load_meta(here: Path) -> dict:
    """export.json beside the script, with the keys the checks read."""
    path = here / "export.json"
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise FlightFileError(f"{path}: cannot read ({exc.strerror}); run the script in its export folder") from None
    except ValueError as exc:
        raise FlightFileError(f"{path}: not valid JSON ({exc})") from None
    missing = [k for k in ("drones", "files", "bounds") if k not in meta]
    if missing:
        raise FlightFileError(f"{path}: lacks {', '.join(missing)} (not written by this rhf-opt export)")
    return meta


def rows(here: Path, name: str, meta: dict, columns: int) -> list[list[float]]:
    """A file's rows of numbers after its header, checked against export.json (see the module doc)."""
    path = here / name
    digest = meta["files"].get(name)
    if digest is None:
        raise FlightFileError(f"{path}: not listed in export.json's files")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FlightFileError(f"{path}: cannot read ({exc.strerror})") from None
    if hashlib.sha256(data).hexdigest() != digest:
        raise FlightFileError(
            f"{path}: not the file the export wrote and checked (its SHA-256 differs; edited or cut?)"
        )
    out = []
    for k, row in enumerate(list(csv.reader(data.decode("utf-8").splitlines()))[1:]):
        if len(row) < columns:
            raise FlightFileError(f"{path}: line {k + 2}: {len(row)} fields, expected {columns} (a cut file?)")
        try:
            values = [float(x) for x in row[:columns]]
        except ValueError:
            raise FlightFileError(f"{path}: line {k + 2}: not a row of numbers") from None
        if not all(math.isfinite(v) for v in values):
            raise FlightFileError(f"{path}: line {k + 2}: a number is not finite")
        out.append(values)
    if not out:
        raise FlightFileError(f"{path}: holds no rows")
    return out


def check_position(p, meta: dict, where: str) -> None:
    """A position (x, y, z) inside export.json's bounds."""
    lo, hi = meta["bounds"]["min"], meta["bounds"]["max"]
    for axis, (v, a, b) in enumerate(zip(p, lo, hi)):
        if not a <= v <= b:
            raise FlightFileError(
                f"{where}: {'xyz'[axis]} = {v:.4f} m lies outside the export's bounds [{a:.4f}, {b:.4f}]"
            )
