"""Plans and what they ask of every agent: the :class:`Plan` pytree (reorganization schedule,
route timing, shape keyframes), its checks against a mission, starting plans, the maneuver
``A(t) = R(heading) S(t)`` with its relabelling transforms, and the references and roles on the
rollout's grid (docs/design.md sections 3-4).
"""

from ._check import blend_keeps_shape, check_plan, relabelling, rigid_turn, segment_formations
from ._initial import GATE_REACH, cruise_times, front_leaders, initial_plan, keyframe_anchors
from ._keyframes import keyframe_matrices, keyframe_params, n_angles
from ._maneuver import heading, relabel_transforms, route, shape_part
from ._plan import Plan, as_arrays, as_numpy, capped_blends, segment_at, with_noop_switches
from ._references import (
    References,
    plan_references,
    planned_start,
    reference_positions,
    references,
    role_maps,
    segment_weights,
)

__all__ = [
    "GATE_REACH",
    "Plan",
    "References",
    "as_arrays",
    "as_numpy",
    "blend_keeps_shape",
    "capped_blends",
    "check_plan",
    "cruise_times",
    "front_leaders",
    "heading",
    "initial_plan",
    "keyframe_anchors",
    "keyframe_matrices",
    "keyframe_params",
    "n_angles",
    "plan_references",
    "planned_start",
    "reference_positions",
    "references",
    "relabel_transforms",
    "relabelling",
    "rigid_turn",
    "role_maps",
    "route",
    "segment_at",
    "segment_formations",
    "segment_weights",
    "shape_part",
    "with_noop_switches",
]
