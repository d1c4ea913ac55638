"""Formation geometry: affine images, stress matrices, leaders, symmetries (docs/design.md 1-3).

Pure NumPy (the barycentric weights also trace under JAX); knows nothing of missions, files or
rollouts.
"""

from ._affine import (
    MAX_FOLLOWER_GAIN,
    SPAN_RTOL,
    affine_rank,
    affinely_spans,
    fit_affine,
    heading_aligned,
    in_affine_image,
    rotation,
)
from ._formation import Formation
from ._linalg import least_squares, spd_solve
from ._shapes import SHAPES, named_shape, regular_polygon
from ._stress import barycentric_weights, follower_map, stability_margin, stress_matrix
from ._topology import (
    SYMMETRY_RTOL,
    best_leader_set,
    front_leader_sets,
    greedy_leaders,
    power_centric_edges,
    reexpress,
    viable_leader_sets,
    viable_role_permutations,
)

__all__ = [
    "MAX_FOLLOWER_GAIN",
    "SHAPES",
    "SPAN_RTOL",
    "SYMMETRY_RTOL",
    "Formation",
    "affine_rank",
    "affinely_spans",
    "barycentric_weights",
    "best_leader_set",
    "fit_affine",
    "follower_map",
    "front_leader_sets",
    "greedy_leaders",
    "heading_aligned",
    "in_affine_image",
    "least_squares",
    "named_shape",
    "power_centric_edges",
    "reexpress",
    "regular_polygon",
    "rotation",
    "spd_solve",
    "stability_margin",
    "stress_matrix",
    "viable_leader_sets",
    "viable_role_permutations",
]
