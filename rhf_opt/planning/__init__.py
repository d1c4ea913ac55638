"""Planning a mission: the paper's eq. (8) solved by choosing leader sets, roles, the affine
maneuver and switch times.

:func:`optimize` (one method) and :func:`solve` (several, sharing their fits) run the two
baselines (``fixed``: one leader set and roles for the whole mission; ``heuristic``: the front
leads after each turn) and ``optimized``: a beam search over relabellings and leader sets at
each turn (:func:`beam_search`), then continuous fits (:func:`fit_continuous`) of the timing,
shape keyframes, switch and blend times from several starts. The plan returned is the best
feasible one by the hard-switch objective, never worse than either baseline. Every setting is
a field of :class:`Options`.
"""

from ._beam import beam_search
from ._fit import AL_CONSTRAINTS, FitProblem, fit_continuous, fit_problem, hard_score
from ._options import Options
from ._schedules import (
    blend_fits,
    collapse,
    fixed_plan,
    heuristic_plan,
    per_turn,
    turn_switch_times,
    turn_waypoints,
)
from ._solve import METHODS, Result, check_result, evaluate, optimize, solve

__all__ = [
    "AL_CONSTRAINTS",
    "METHODS",
    "FitProblem",
    "Options",
    "Result",
    "beam_search",
    "blend_fits",
    "check_result",
    "collapse",
    "evaluate",
    "fit_continuous",
    "fit_problem",
    "fixed_plan",
    "hard_score",
    "heuristic_plan",
    "optimize",
    "per_turn",
    "solve",
    "turn_switch_times",
    "turn_waypoints",
]
