"""Missions: the TOML schema and its reader, the environment, disturbances, random missions,
and the mission as a compiled computation sees it (:class:`Config`, :class:`Scene`).

Every key of a mission file is listed in docs/missions.md; every error names the file, the key
and the value.
"""

from ._clearance import exact_distances
from ._disturbance import MAX_INITIAL_ERROR, MAX_NOISE, MAX_WIND, Disturbance, gusts, initial_offsets
from ._environment import Environment, obstacle_distances, random_forest, signed_distance
from ._load import load_mission, mission_from_dict
from ._map import ObstacleMap
from ._mission import (
    FAILURE_KINDS,
    MAX_COORDINATE,
    Failure,
    Gains,
    Keyframe,
    Mission,
    Vehicle,
    cruise_durations,
)
from ._random import random_mission, to_toml
from ._route_checks import crossing_legs
from ._scan import scan_points, write_cloud
from ._scene import AgentParams, Config, Scene, config, scene
from ._schema import DEFAULT_WEIGHTS
from ._shape_checks import blend_issue, keyframe_issue
from ._tables import TableReader

__all__ = [
    "DEFAULT_WEIGHTS",
    "FAILURE_KINDS",
    "MAX_COORDINATE",
    "MAX_INITIAL_ERROR",
    "MAX_NOISE",
    "MAX_WIND",
    "AgentParams",
    "Config",
    "Disturbance",
    "Environment",
    "Failure",
    "Gains",
    "Keyframe",
    "Mission",
    "ObstacleMap",
    "Scene",
    "TableReader",
    "blend_issue",
    "Vehicle",
    "config",
    "cruise_durations",
    "crossing_legs",
    "gusts",
    "exact_distances",
    "initial_offsets",
    "keyframe_issue",
    "load_mission",
    "mission_from_dict",
    "obstacle_distances",
    "random_forest",
    "random_mission",
    "scan_points",
    "scene",
    "signed_distance",
    "to_toml",
    "write_cloud",
]
