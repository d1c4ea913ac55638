"""The Python API's argument checks, one line each, naming the argument: what the command line's
argparse types do for its options, for callers of :mod:`rhf_opt` (a bad value is a
:class:`rhf_opt.MissionError`, a value of the wrong kind a ``TypeError``). A leaf: it imports no
other module of the package but the errors (missions and plans as arguments: ``as_mission`` in
:mod:`rhf_opt.mission`, ``as_plan`` beside ``check_plan``)."""

from __future__ import annotations

import math

import numpy as np

from .errors import MissionError


def integer(name: str, value, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an int within [lo, hi] (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise MissionError(f"{name} = {value!r} must be an integer")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise MissionError(f"{name} = {value!r} must be {_range(lo, hi)}")
    return int(value)


def number(name: str, value, lo: float | None = None, hi: float | None = None, *, positive: bool = False) -> float:
    """``value`` as a finite float within [lo, hi] (and above 0 with ``positive``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise MissionError(f"{name} = {value!r} must be a number")
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0) or (lo is not None and v < lo) or (hi is not None and v > hi):
        bound = "a positive number" if positive and lo is None and hi is None else _range(lo, hi)
        raise MissionError(f"{name} = {value!r} must be {'finite and ' if not math.isfinite(v) else ''}{bound}")
    return v


def choice(name: str, value, allowed) -> str:
    """``value`` if it is one of ``allowed``."""
    if value not in allowed:
        raise MissionError(f"{name} = {value!r}: expected one of {', '.join(allowed)}")
    return value


def _range(lo, hi) -> str:
    if lo is not None and hi is not None:
        return f"from {lo:g} to {hi:g}"
    return f"at least {lo:g}" if lo is not None else f"at most {hi:g}"
