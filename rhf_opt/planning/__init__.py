"""Planning a mission: the paper's eq. (8) solved by choosing leader sets, roles, the affine
maneuver and switch times.

:func:`optimize` (one method) and :func:`solve` (several, sharing their fits) run the two
baselines (``fixed``: one leader set and roles for the whole mission; ``heuristic``: the front
leads after each turn) and ``optimized``: a beam search over relabellings and leader sets at
each turn (:func:`beam_search`), a population search (:func:`population_search`, CMA-ES on the
hard-switch objective, every schedule in one batch) over the timing, shape keyframes, switch
and blend times of the best schedules, and gradient fits (:func:`fit_continuous`) refining its
best points. The plan returned is the best
feasible one by the hard-switch objective, never worse than either baseline. Every setting is
a field of :class:`Options`.
"""

from ._beam import beam_search
from ._context import RunContext
from ._fit import fit_continuous
from ._options import Options
from ._problem import AL_CONSTRAINTS, FitProblem, fit_problem, hard_score, measures, scored_terms
from ._result import Result, check_result, evaluate
from ._schedules import (
    blend_fits,
    collapse,
    fixed_plan,
    heuristic_plan,
    per_turn,
    turn_switch_times,
    turn_waypoints,
)
from ._search import Found, hard_violation, population_search, rank_keys
from ._solve import METHODS, optimize, solve

__all__ = [
    "AL_CONSTRAINTS",
    "METHODS",
    "FitProblem",
    "Found",
    "Options",
    "Result",
    "RunContext",
    "beam_search",
    "blend_fits",
    "check_result",
    "collapse",
    "evaluate",
    "fit_continuous",
    "fit_problem",
    "fixed_plan",
    "hard_score",
    "hard_violation",
    "heuristic_plan",
    "measures",
    "optimize",
    "per_turn",
    "population_search",
    "rank_keys",
    "scored_terms",
    "solve",
    "turn_switch_times",
    "turn_waypoints",
]
