"""rhf-opt: multi-drone affine formations with hierarchical reorganization.

Public API (NumPy in, NumPy out, 0-based agent indices; bad input raises
:class:`FormationError` or :class:`MissionError`, both ``ValueError`` subclasses):

Geometry and stress (paper Sections III-IV, MODEL.md sections 1-3)
    affinely_spans, fit_affine, in_affine_image, stress_matrix, follower_map,
    stability_margin, power_centric_edges, viable_leader_sets, best_leader_set,
    viable_role_permutations, reexpress, Formation, named_shape
"""

from importlib.metadata import PackageNotFoundError, version

from .affine import affinely_spans, fit_affine, heading_aligned, in_affine_image
from .errors import FormationError, MissionError
from .formation import Formation
from .shapes import SHAPES, named_shape, regular_polygon
from .stress import follower_map, stability_margin, stress_matrix
from .topology import (
    best_leader_set,
    power_centric_edges,
    reexpress,
    viable_leader_sets,
    viable_role_permutations,
)

try:
    __version__ = version("rhf-opt")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0+unknown"

__all__ = [
    "Formation",
    "FormationError",
    "MissionError",
    "SHAPES",
    "affinely_spans",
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
