"""Formation geometry: affine images, stress matrices, leaders, symmetries (docs/design.md 1-3).

Pure NumPy (the barycentric weights also trace under JAX); knows nothing of missions, files or
rollouts.
"""

from ._affine import affinely_spans as affinely_spans
from ._affine import fit_affine as fit_affine
from ._affine import heading_aligned as heading_aligned
from ._affine import in_affine_image as in_affine_image
from ._formation import Formation as Formation
from ._shapes import SHAPES as SHAPES
from ._shapes import named_shape as named_shape
from ._shapes import regular_polygon as regular_polygon
from ._stress import barycentric_weights as barycentric_weights
from ._stress import follower_map as follower_map
from ._stress import stability_margin as stability_margin
from ._stress import stress_matrix as stress_matrix
from ._topology import best_leader_set as best_leader_set
from ._topology import power_centric_edges as power_centric_edges
from ._topology import reexpress as reexpress
from ._topology import viable_leader_sets as viable_leader_sets
from ._topology import viable_role_permutations as viable_role_permutations

__all__ = [
    "Formation",
    "SHAPES",
    "affinely_spans",
    "barycentric_weights",
    "best_leader_set",
    "fit_affine",
    "follower_map",
    "heading_aligned",
    "in_affine_image",
    "named_shape",
    "power_centric_edges",
    "reexpress",
    "regular_polygon",
    "stability_margin",
    "stress_matrix",
    "viable_leader_sets",
    "viable_role_permutations",
]
