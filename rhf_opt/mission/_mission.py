"""The mission: nominal shape, vehicles, route, environment, objective weights and time grid.

Build one with :func:`rhf_opt.mission.load_mission` (a TOML file) or
:func:`rhf_opt.mission.mission_from_dict`; both validate every field (docs/missions.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from ._environment import Environment

#: Objective terms and their default weights (:mod:`rhf_opt.score` defines each term).
DEFAULT_WEIGHTS: Mapping[str, float] = MappingProxyType(
    {
        "mission_time": 0.0,
        "path_length_spread": 1.0,
        "path_length_std": 0.0,
        "speed_spread": 0.0,
        "waypoints": 10.0,
        "clearance": 100.0,
        "separation": 100.0,
        "front": 0.0,
        "communication": 0.0,
        "distortion": 1.0,
        "effort": 0.001,
        "limits": 10.0,
        "formation_error": 10.0,
    }
)


#: Largest coordinate (m) a mission may use: far beyond any flying field, well inside float range.
MAX_COORDINATE = 1e6


#: What can fail in flight (:class:`Failure`).
FAILURE_KINDS = ("leader", "follower", "dropout")


@dataclasses.dataclass(frozen=True)
class Failure:
    """An agent's failure: ``leader`` or ``follower`` (the agent stops: it brakes to a hover and
    falls silent) or ``dropout`` (its link is down for ``duration`` s). In a mission's
    ``[failure]`` table ``agent = -1`` means any agent of that kind, drawn per run."""

    kind: str
    agent: int
    time: float
    duration: float = 2.0  # s: a dropout's length (the loader's default too: Failure.duration)

    @property
    def loses_agent(self) -> bool:
        return self.kind != "dropout"


@dataclasses.dataclass(frozen=True)
class Vehicle:
    max_speed: float = 1.9  # m/s, the paper's drones
    max_accel: float = 4.0  # m/s^2
    radius: float = 0.12  # m, half the 23 cm frame
    safety_margin: float = 0.1  # m: required gap body to body and body to obstacle
    # the separation ellipsoid's vertical over its horizontal extent: a drone's downwash makes
    # flying under another unsafe at distances that are safe side by side (Crazyflie: 0.3 / 0.12)
    downwash: float = 1.0


@dataclasses.dataclass(frozen=True)
class Gains:
    """Leader tracking PD gains and the follower law's (Zhao 2018 eq. 25) kp, kv."""

    kp_leader: float = 4.0
    kv_leader: float = 4.0
    kp_follower: float = 4.0
    kv_follower: float = 4.0


@dataclasses.dataclass(frozen=True)
class Keyframe:
    time: float
    matrix: np.ndarray  # (d, d): shape part S (heading maneuver) or the whole A (free)


@dataclasses.dataclass(frozen=True, eq=False)
class Mission:
    """A validated mission. Build it with :func:`load_mission` or :func:`mission_from_dict`."""

    name: str
    description: str
    nominal: np.ndarray  # (n, d) slots
    n_leaders: int
    vehicle: Vehicle
    gains: Gains
    waypoints: np.ndarray  # (W, d); the first is the start of the formation's centre
    cruise_speed: float
    dt: float
    horizon: float
    maneuver: str  # "heading" or "free"
    transition: float  # seconds over which a role change is blended (re-expression)
    environment: Environment
    weights: Mapping[str, float]
    max_reorganizations: int
    comm_range: float
    keyframes: tuple[Keyframe, ...] = ()  # fixed shape schedule, if the mission prescribes one
    switch_times: tuple[float, ...] = ()  # fixed switch times, if prescribed
    leader_schedule: tuple[tuple[int, ...], ...] = ()  # fixed leader sets per segment
    initial_leaders: tuple[int, ...] = ()
    formation_error_threshold: float = 0.3
    heartbeat_timeout: float = 0.2
    waypoint_tolerance: float = 1.0  # m: the formation's centroid "reaches" a waypoint within it
    optimize_shape: bool = True  # may the optimizer change the shape keyframes?
    failure: Failure | None = None  # the mission's scripted failure
    scale: tuple[float, float] = (0.5, 1.5)  # bounds on the singular values of optimized keyframes
    # one per obstacle, in Environment order (spheres, cylinders, boxes, hoops), then one per map
    obstacle_names: tuple[str, ...] = ()
    gates: tuple[tuple[float, ...], ...] = ()  # centres of the gates and hoops (shape keyframes may sit there)
    source: str = "<dict>"
    maps: tuple = ()  # ObstacleMap per ``type = "map"`` obstacle (their grid is in environment)
    # the inputs as they were read, so a run folder records what ran: the mission file's bytes
    # (empty for a mission built from a dict) and each map file's bytes, by its name in the mission
    text: bytes = dataclasses.field(default=b"", repr=False)
    files: Mapping[str, bytes] = dataclasses.field(default_factory=lambda: MappingProxyType({}), repr=False)

    @property
    def n(self) -> int:
        return self.nominal.shape[0]

    @property
    def d(self) -> int:
        return self.nominal.shape[1]

    @property
    def steps(self) -> int:
        return int(round(self.horizon / self.dt))

    @property
    def separation_metric(self) -> np.ndarray:
        """(d,) scales of the coordinates in which two drones' separation is measured: the
        vertical one divided by ``vehicle.downwash`` (3D), so the separation ellipsoid becomes a
        ball of the vehicles' radius."""
        metric = np.ones(self.d)
        metric[-1] = 1.0 / self.vehicle.downwash if self.d == 3 else 1.0
        return metric


def cruise_durations(waypoints: np.ndarray, speed: float) -> np.ndarray:
    """Leg durations at a cruising speed; the first and last legs allow for starting and stopping
    at rest (the Hermite route's peak speed on a lone leg is 1.5x its mean). The load-time horizon
    check and the optimizer's initial timing both use it, so an accepted mission starts on time."""
    dur = np.linalg.norm(np.diff(waypoints, axis=0), axis=1) / speed
    dur[0] *= 1.5
    dur[-1] *= 1.5 if len(dur) > 1 else 1.0
    return dur
