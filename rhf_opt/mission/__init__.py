"""Missions: the TOML schema and its reader, the environment, disturbances, random missions,
and the mission as a compiled computation sees it (:class:`Config`, :class:`Scene`).

Every key of a mission file is listed in docs/missions.md; every error names the file, the key
and the value.
"""

from ._disturbance import Disturbance as Disturbance
from ._disturbance import gusts as gusts
from ._environment import Environment as Environment
from ._environment import random_forest as random_forest
from ._environment import signed_distance as signed_distance
from ._load import load_mission as load_mission
from ._load import mission_from_dict as mission_from_dict
from ._map import ObstacleMap as ObstacleMap
from ._mission import Failure as Failure
from ._mission import Gains as Gains
from ._mission import Keyframe as Keyframe
from ._mission import Mission as Mission
from ._mission import Vehicle as Vehicle
from ._random import random_mission as random_mission
from ._random import to_toml as to_toml
from ._scene import Config as Config
from ._scene import Scene as Scene
from ._scene import config as config
from ._scene import scene as scene

__all__ = [
    "Config",
    "Disturbance",
    "Environment",
    "Failure",
    "Gains",
    "Keyframe",
    "Mission",
    "ObstacleMap",
    "Scene",
    "Vehicle",
    "config",
    "gusts",
    "load_mission",
    "mission_from_dict",
    "random_forest",
    "random_mission",
    "scene",
    "signed_distance",
    "to_toml",
]
