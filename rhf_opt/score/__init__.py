"""Scoring a trajectory: the measures (written once for NumPy and JAX), the objective's terms
(each defined once, formed from a stored or a streamed trajectory), the hard safety checks that
decide ``feasible``, the reported metrics, and batched scoring of many plans or scenarios in one
sharded call (docs/design.md section 5).
"""

from ._batch import PlanScorer, batch_scores, evaluate_batch, stack
from ._context import GATE_DEPTH, MARGIN_BUFFER, Context, context, penalty_environment
from ._measures import (
    closest_approach,
    det_omega_ff,
    distance,
    leaders_ahead,
    near_waypoints,
    pair_distances,
    pairs,
    path_lengths,
    shape_scale,
    step_lengths,
    waypoints_reached,
)
from ._metrics import metrics
from ._objective import (
    Objective,
    active_terms,
    objective,
    objective_terms,
    sample_inputs,
    sample_sums,
    streamed_sums,
    terms_from_sums,
    terms_of,
    total,
)
from ._report import compare_table, report_violations
from ._safety import LIMIT_TOLERANCE, describe, flight_violations, violations
from ._sharding import BATCH, EVERY, Layout, layout
from ._terms import SEPARATION_SAMPLES, TERMS, Term

__all__ = [
    "BATCH",
    "EVERY",
    "GATE_DEPTH",
    "LIMIT_TOLERANCE",
    "MARGIN_BUFFER",
    "SEPARATION_SAMPLES",
    "TERMS",
    "Context",
    "Layout",
    "Objective",
    "PlanScorer",
    "Term",
    "active_terms",
    "batch_scores",
    "compare_table",
    "context",
    "describe",
    "flight_violations",
    "det_omega_ff",
    "distance",
    "evaluate_batch",
    "layout",
    "leaders_ahead",
    "metrics",
    "near_waypoints",
    "objective",
    "objective_terms",
    "closest_approach",
    "pair_distances",
    "pairs",
    "path_lengths",
    "penalty_environment",
    "report_violations",
    "sample_inputs",
    "sample_sums",
    "shape_scale",
    "stack",
    "step_lengths",
    "streamed_sums",
    "terms_from_sums",
    "terms_of",
    "total",
    "violations",
    "waypoints_reached",
]
