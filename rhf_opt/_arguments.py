"""The Python API's argument checks, one line each, naming the argument: what the command line's
argparse types do for its options, for callers of :mod:`rhf_opt` (a bad value is a
:class:`rhf_opt.MissionError`, a value of the wrong kind a ``TypeError``)."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping

import numpy as np

from .errors import MissionError


def integer(name: str, value, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an int within [lo, hi] (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise MissionError(f"{name} = {value!r} must be an integer")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise MissionError(f"{name} = {value!r} must be {_range(lo, hi)}")
    return int(value)


def number(name: str, value, lo: float | None = None, hi: float | None = None, positive: bool = False) -> float:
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


def as_mission(value, name: str = "mission"):
    """A :class:`rhf_opt.Mission` from a Mission, a mission file's path or a mission document (the
    dict a TOML file parses to); anything else is a ``TypeError`` naming the argument."""
    from .mission import Mission, load_mission, mission_from_dict

    if isinstance(value, Mission):
        return value
    if isinstance(value, (str, os.PathLike)):
        return load_mission(value)
    if isinstance(value, Mapping):
        return mission_from_dict(value)
    raise TypeError(f"{name}: expected a Mission, a mission file's path or a mission dict, got {type(value).__name__}")


def as_plan(value, mission, name: str = "plan"):
    """A :class:`rhf_opt.Plan` checked against ``mission``, from a Plan or a plan.json's content (a
    dict); anything else is a ``TypeError`` naming the argument (read a file with
    :func:`rhf_opt.interop.read_plan`)."""
    from .plan import Plan, check_plan

    if isinstance(value, Mapping):
        value = Plan.from_dict(dict(value), mission.transition)
    if not isinstance(value, Plan):
        raise TypeError(
            f"{name}: expected a Plan or a plan.json's content (rhf_opt.interop.read_plan reads a file), "
            f"got {type(value).__name__}"
        )
    return check_plan(mission, value)
