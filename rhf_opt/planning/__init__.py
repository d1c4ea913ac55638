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

from ._beam import beam_search as beam_search
from ._context import RunContext as RunContext
from ._fit import fit_continuous as fit_continuous
from ._options import BeamSettings as BeamSettings
from ._options import FitSettings as FitSettings
from ._options import Options as Options
from ._options import SearchSettings as SearchSettings
from ._result import evaluate as evaluate
from ._schedules import fixed_plan as fixed_plan
from ._schedules import heuristic_plan as heuristic_plan
from ._search import population_search as population_search
from ._solve import METHODS as METHODS
from ._solve import optimize as optimize
from ._solve import solve as solve

__all__ = [
    "BeamSettings",
    "FitSettings",
    "SearchSettings",
    "METHODS",
    "Options",
    "RunContext",
    "beam_search",
    "evaluate",
    "fit_continuous",
    "fixed_plan",
    "heuristic_plan",
    "optimize",
    "population_search",
    "solve",
]
