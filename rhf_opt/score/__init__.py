"""Scoring a trajectory: the measures (written once for NumPy and JAX), the objective's terms
(each defined once, formed from a stored or a streamed trajectory), the hard safety checks that
decide ``feasible``, the reported metrics, and batched scoring of many plans or scenarios in one
sharded call (docs/design.md section 5).
"""

from ._batch import PlanScorer as PlanScorer
from ._batch import evaluate_batch as evaluate_batch
from ._batch import stack as stack
from ._context import Context as Context
from ._context import context as context
from ._metrics import metrics as metrics
from ._objective import Objective as Objective
from ._objective import objective as objective
from ._safety import describe as describe
from ._safety import violations as violations
from ._terms import TERMS as TERMS

__all__ = [
    "Context",
    "Objective",
    "PlanScorer",
    "TERMS",
    "context",
    "describe",
    "evaluate_batch",
    "metrics",
    "objective",
    "stack",
    "violations",
]
