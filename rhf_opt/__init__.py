"""rhf-opt: multi-drone affine formations with hierarchical reorganization.

Public API (NumPy in, NumPy out, 0-based agent indices; bad input raises
:class:`FormationError` or :class:`MissionError`, both ``ValueError`` subclasses):

Geometry and stress (paper Sections III-IV, MODEL.md sections 1-3)
    affinely_spans, fit_affine, in_affine_image, heading_aligned, stress_matrix, follower_map,
    stability_margin, power_centric_edges, viable_leader_sets, best_leader_set,
    viable_role_permutations, reexpress, Formation, named_shape, regular_polygon
Missions, plans and rollouts (MODEL.md sections 3-5)
    load_mission, mission_from_dict, Mission, Plan, initial_plan, rollout, Trajectory, metrics,
    evaluate_batch, Environment, random_forest
Optimization, safety, closed loop, resilience
    optimize, solve, Result, violations, random_mission, simulate, Disturbance, montecarlo, Failure
Leaving the house: real drones, an independent simulator, many machines
    export_crazyswarm2, validate, sweep, load_sweep, SweepSpec

Every module is named apart from the functions exported here, so no function shadows its module:
``scan`` (``rollout``), ``flight_metrics`` (``metrics``), ``optimizer`` (``optimize``, ``solve``),
``closed_loop`` (``simulate``), ``monte_carlo`` (``montecarlo``), ``sweeps`` (``sweep``),
``flight_validation`` (``validate``), ``export`` (``export_crazyswarm2``).
"""

import os
from importlib.metadata import PackageNotFoundError, version

# XLA:CPU logs an error for every executable loaded from the persistent compilation cache that
# runtime.configure() turns on: its tuning pseudo-features (+prefer-no-gather and the like) are not
# among the host CPU's features (the same machine; the cache is kept per CPU type). The level is
# read once, when jaxlib loads, so it is set here, before JAX is imported; a user's setting wins
# (TF_CPP_MIN_LOG_LEVEL=0 shows XLA's C++ log again).
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

from .affine import affinely_spans, fit_affine, heading_aligned, in_affine_image
from .batch import evaluate_batch
from .environment import Environment, random_forest
from .errors import FormationError, MissionError
from .export import export_crazyswarm2
from .flight_validation import validate
from .formation import Formation
from .flight_metrics import metrics
from .mission import Mission, load_mission, mission_from_dict
from .constraints import violations
from .optimizer import Result, optimize, solve
from .random_missions import random_mission
from .plan import Plan, initial_plan
from .failures import Failure
from .monte_carlo import montecarlo
from .scan import rollout
from .trajectory import Trajectory
from .shapes import SHAPES, named_shape, regular_polygon
from .disturbance import Disturbance
from .closed_loop import simulate
from .stress import follower_map, stability_margin, stress_matrix
from .sweeps import SweepSpec, load_sweep, sweep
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
    "Disturbance",
    "Environment",
    "Failure",
    "Formation",
    "FormationError",
    "Mission",
    "MissionError",
    "Plan",
    "Result",
    "SHAPES",
    "SweepSpec",
    "Trajectory",
    "affinely_spans",
    "best_leader_set",
    "evaluate_batch",
    "export_crazyswarm2",
    "fit_affine",
    "follower_map",
    "heading_aligned",
    "in_affine_image",
    "initial_plan",
    "load_mission",
    "load_sweep",
    "metrics",
    "mission_from_dict",
    "montecarlo",
    "named_shape",
    "optimize",
    "random_mission",
    "power_centric_edges",
    "random_forest",
    "reexpress",
    "regular_polygon",
    "rollout",
    "simulate",
    "solve",
    "stability_margin",
    "stress_matrix",
    "sweep",
    "viable_leader_sets",
    "validate",
    "violations",
    "viable_role_permutations",
]
