"""Reading validated TOML tables: every error names the file, the dotted key and the value."""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import MissionError


class TableReader:
    def __init__(self, data: Mapping, source: str, prefix: str = ""):
        self.data, self.source, self.prefix = data, source, prefix
        self.used: set[str] = set()

    def key(self, k: str) -> str:
        return f"{self.prefix}{k}"

    def fail(self, k: str, msg: str) -> MissionError:
        return MissionError(f"{self.source}: {self.key(k)}: {msg}")

    def get(self, k: str, default: Any = None) -> Any:
        self.used.add(k)
        return self.data.get(k, default)

    def number(self, k: str, default=None, *, positive=False, nonneg=False, integer=False) -> Any:
        v = self.get(k, default)
        if v is None:
            raise self.fail(k, "is required")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(k, f"expected a number, got {v!r}")
        if not math.isfinite(v):
            raise self.fail(k, f"= {v!r} is not finite")
        if integer and float(v) != int(v):
            raise self.fail(k, f"= {v!r} must be an integer")
        if positive and v <= 0:
            raise self.fail(k, f"= {v!r} must be positive")
        if nonneg and v < 0:
            raise self.fail(k, f"= {v!r} must not be negative")
        return int(v) if integer else float(v)

    def angle(self, k: str, default=None) -> float:
        """A number of degrees within one turn either way (``yaw_deg``, ``rotate_deg``)."""
        v = self.number(k, default)
        if not -360.0 <= v <= 360.0:
            raise self.fail(k, f"= {v!r} degrees: expected an angle from -360 to 360")
        return v

    def array(self, k: str, shape_hint: str, default=None, ndim: int = 2) -> np.ndarray | None:
        v = self.get(k, default)
        if v is None:
            return None
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            raise self.fail(k, f"expected {shape_hint}, got {v!r}") from None
        if a.ndim != ndim:
            raise self.fail(k, f"expected {shape_hint}, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            idx = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
            raise self.fail(k, f"entry {list(idx)} = {a[idx]} is not finite")
        return a

    def table(self, k: str) -> TableReader:
        v = self.get(k, {})
        if not isinstance(v, Mapping):
            raise self.fail(k, f"expected a table, got {v!r}")
        return TableReader(v, self.source, f"{self.key(k)}.")

    def check_unknown(self, allowed: set[str] | None = None) -> None:
        allowed = self.used if allowed is None else allowed
        for k in self.data:
            if k not in allowed:
                hint = difflib.get_close_matches(k, sorted(allowed), n=1)
                raise self.fail(
                    k,
                    "unknown key"
                    + (f"; did you mean {hint[0]!r}?" if hint else f" (known: {', '.join(sorted(allowed))})"),
                )

    def tables(self, k: str, example: str) -> list[TableReader]:
        """The array of tables ``k`` (default empty), each item as a reader prefixed ``k[i].``."""
        items = self.get(k, [])
        if not isinstance(items, list):
            raise self.fail(k, f"expected an array of tables ({example}), got {items!r}")
        out = []
        for i, item in enumerate(items):
            if not isinstance(item, Mapping):
                raise self.fail(f"{k}[{i}]", f"= {item!r}: expected a table ({example})")
            out.append(TableReader(item, self.source, f"{self.key(k)}[{i}]."))
        return out
