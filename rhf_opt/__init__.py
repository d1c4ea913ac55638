"""rhf-opt: multi-drone affine formations with hierarchical reorganization.

Public API (NumPy in, NumPy out, 0-based agent indices; bad input raises
:class:`FormationError` or :class:`MissionError`, both ``ValueError`` subclasses, or a
``TypeError`` naming the argument):

Geometry and stress (:mod:`rhf_opt.geometry`; docs/design.md sections 1-3)
    affinely_spans, fit_affine, in_affine_image, heading_aligned, stress_matrix, follower_map,
    stability_margin, power_centric_edges, viable_leader_sets, best_leader_set,
    viable_role_permutations, reexpress, Formation, named_shape, regular_polygon, SHAPES
Missions and plans (:mod:`rhf_opt.mission`, :mod:`rhf_opt.plan`)
    load_mission, mission_from_dict, Mission, Environment, random_forest, random_mission,
    Disturbance, Failure, Plan, initial_plan
Rollouts and scores (:mod:`rhf_opt.simulation`, :mod:`rhf_opt.score`)
    rollout, Trajectory, metrics, violations, evaluate_batch
Planning (:mod:`rhf_opt.planning`)
    optimize, solve, Options (BeamSettings, SearchSettings, FitSettings: one per phase)
The one result type of optimize, solve, simulate, montecarlo and sweep (:mod:`rhf_opt.result`)
    Result
Flying it (:mod:`rhf_opt.flight`, :mod:`rhf_opt.sweeps`, :mod:`rhf_opt.interop`)
    simulate, montecarlo, FlightSettings, Draws, sweep, load_sweep, SweepSpec, export_crazyswarm2,
    export_px4, export_mcap, validate, ValidationSettings

Importing the package loads nothing heavy and changes no process state: each name is imported
from its subpackage on first use. Call :func:`rhf_opt.runtime.configure` first (before JAX is
imported) for the command line's set-up: float64, XLA's CPU options, the compilation cache.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING

from .errors import FormationError, MissionError

try:
    __version__ = version("rhf-opt")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0+unknown"

#: Each public name and the subpackage it lives in.
_EXPORTS = {
    "geometry": (
        "SHAPES",
        "Formation",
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
    ),
    "mission": (
        "Disturbance",
        "Environment",
        "Failure",
        "Mission",
        "load_mission",
        "mission_from_dict",
        "random_forest",
        "random_mission",
    ),
    "plan": ("Plan", "initial_plan"),
    "simulation": ("Trajectory", "rollout"),
    "score": ("evaluate_batch", "metrics", "violations"),
    "planning": ("BeamSettings", "FitSettings", "Options", "SearchSettings", "optimize", "solve"),
    "result": ("Result",),
    "flight": ("Draws", "FlightSettings", "montecarlo", "simulate"),
    "sweeps": ("SweepSpec", "load_sweep", "sweep"),
    "interop": ("ValidationSettings", "export_crazyswarm2", "export_mcap", "export_px4", "validate"),
}
_HOME = {name: package for package, names in _EXPORTS.items() for name in names}

#: The package's names, from the one list above (the TYPE_CHECKING imports below repeat it for
#: type checkers; tests/test_api.py checks that the two agree).
__all__ = ["FormationError", "MissionError", "__version__", *sorted(_HOME)]


def __getattr__(name: str):
    if name in _HOME or name in _EXPORTS or name in ("cli", "runtime"):
        module = importlib.import_module(f".{_HOME.get(name, name)}", __name__)
        value = getattr(module, name) if name in _HOME else module
        globals()[name] = value  # later lookups skip this function
        return value
    raise AttributeError(f"module 'rhf_opt' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__) | set(_EXPORTS))


if TYPE_CHECKING:  # the names again, for type checkers: `name as name` marks each a re-export
    from .flight import Draws as Draws
    from .flight import FlightSettings as FlightSettings
    from .flight import montecarlo as montecarlo
    from .flight import simulate as simulate
    from .geometry import SHAPES as SHAPES
    from .geometry import Formation as Formation
    from .geometry import affinely_spans as affinely_spans
    from .geometry import best_leader_set as best_leader_set
    from .geometry import fit_affine as fit_affine
    from .geometry import follower_map as follower_map
    from .geometry import heading_aligned as heading_aligned
    from .geometry import in_affine_image as in_affine_image
    from .geometry import named_shape as named_shape
    from .geometry import power_centric_edges as power_centric_edges
    from .geometry import reexpress as reexpress
    from .geometry import regular_polygon as regular_polygon
    from .geometry import stability_margin as stability_margin
    from .geometry import stress_matrix as stress_matrix
    from .geometry import viable_leader_sets as viable_leader_sets
    from .geometry import viable_role_permutations as viable_role_permutations
    from .interop import ValidationSettings as ValidationSettings
    from .interop import export_crazyswarm2 as export_crazyswarm2
    from .interop import export_mcap as export_mcap
    from .interop import export_px4 as export_px4
    from .interop import validate as validate
    from .mission import Disturbance as Disturbance
    from .mission import Environment as Environment
    from .mission import Failure as Failure
    from .mission import Mission as Mission
    from .mission import load_mission as load_mission
    from .mission import mission_from_dict as mission_from_dict
    from .mission import random_forest as random_forest
    from .mission import random_mission as random_mission
    from .plan import Plan as Plan
    from .plan import initial_plan as initial_plan
    from .planning import BeamSettings as BeamSettings
    from .planning import FitSettings as FitSettings
    from .planning import Options as Options
    from .planning import SearchSettings as SearchSettings
    from .planning import optimize as optimize
    from .planning import solve as solve
    from .result import Result as Result
    from .score import evaluate_batch as evaluate_batch
    from .score import metrics as metrics
    from .score import violations as violations
    from .simulation import Trajectory as Trajectory
    from .simulation import rollout as rollout
    from .sweeps import SweepSpec as SweepSpec
    from .sweeps import load_sweep as load_sweep
    from .sweeps import sweep as sweep
