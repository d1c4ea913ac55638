"""Plans and what they ask of every agent: the :class:`Plan` pytree (reorganization schedule,
route timing, shape keyframes), its checks against a mission, starting plans, the maneuver
``A(t) = R(heading) S(t)`` with its relabelling transforms, and the references and roles on the
rollout's grid (docs/design.md sections 3-4).
"""

from ._check import check_plan as check_plan
from ._initial import initial_plan as initial_plan
from ._plan import Plan as Plan
from ._plan import as_arrays as as_arrays
from ._plan import as_numpy as as_numpy
from ._references import References as References
from ._references import plan_references as plan_references
from ._references import planned_start as planned_start
from ._references import references as references

__all__ = [
    "Plan",
    "References",
    "as_arrays",
    "as_numpy",
    "check_plan",
    "initial_plan",
    "plan_references",
    "planned_start",
    "references",
]
