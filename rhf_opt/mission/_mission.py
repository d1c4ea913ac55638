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
from ._events import Event, Revealed
from ._schema import default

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
    duration: float = default("failure", "duration")  # s: a dropout's length

    @property
    def loses_agent(self) -> bool:
        return self.kind != "dropout"


@dataclasses.dataclass(frozen=True)
class Vehicle:
    max_speed: float = default("vehicle", "max_speed")  # m/s, the paper's drones
    max_accel: float = default("vehicle", "max_accel")  # m/s^2
    radius: float = default("vehicle", "radius")  # m, half the 23 cm frame
    safety_margin: float = default("vehicle", "safety_margin")  # m: required gap body to body and body to obstacle
    # the separation ellipsoid's vertical over its horizontal extent: a drone's downwash makes
    # flying under another unsafe at distances that are safe side by side (Crazyflie: 0.3 / 0.12)
    downwash: float = default("vehicle", "downwash")


@dataclasses.dataclass(frozen=True)
class Gains:
    """Leader tracking PD gains and the follower law's (Zhao 2018 eq. 25) kp, kv."""

    kp_leader: float = default("control", "kp_leader")
    kv_leader: float = default("control", "kv_leader")
    kp_follower: float = default("control", "kp_follower")
    kv_follower: float = default("control", "kv_follower")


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
    formation_error_threshold: float = default("reorganization", "formation_error_threshold")
    heartbeat_timeout: float = default("reorganization", "heartbeat_timeout")
    waypoint_tolerance: float = default("route", "tolerance")  # m: the centroid "reaches" a waypoint within it
    optimize_shape: bool = True  # may the optimizer change the shape keyframes?
    failure: Failure | None = None  # the mission's scripted failure
    scale: tuple[float, float] = default("maneuver", "scale")  # bounds on the singular values of optimized keyframes
    # one per obstacle, in Environment order (spheres, cylinders, boxes, hoops), then one per map
    obstacle_names: tuple[str, ...] = ()
    gates: tuple[tuple[float, ...], ...] = ()  # centres of the gates and hoops (shape keyframes may sit there)
    source: str = "<dict>"
    maps: tuple = ()  # ObstacleMap per ``type = "map"`` obstacle (their grid is in environment)
    # what happens in flight ([[events]]), in file order, and the obstacles known from each
    # obstacle event's time on (the fields above hold what is known at the start)
    events: tuple[Event, ...] = ()
    revealed: tuple[Revealed, ...] = ()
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
        return separation_metric(self.d, self.vehicle.downwash)

    def known_at(self, t: float) -> Mission:
        """The mission as known at time ``t`` (s): the obstacles found by then, the waypoints moved
        by then (the mission itself where no event has happened)."""
        out = self
        stage = next((r for r in reversed(self.revealed) if r.time <= t), None)
        if stage is not None:
            out = dataclasses.replace(
                out, environment=stage.environment, obstacle_names=stage.obstacle_names, gates=stage.gates,
                maps=stage.maps,
            )  # fmt: skip
        moves = [e for e in self.events if e.kind == "waypoint" and e.time <= t]
        if moves:
            waypoints = self.waypoints.copy()
            for e in moves:
                waypoints[e.index] = e.position
            out = dataclasses.replace(out, waypoints=waypoints)
        return out

    @property
    def truth(self) -> Mission:
        """The mission with everything its events reveal: what a flight is judged against."""
        return self.known_at(np.inf)


def separation_metric(d: int, downwash: float) -> np.ndarray:
    """(d,) scales of the coordinates separation is measured in: the vertical one divided by the
    downwash ratio in 3D (a 2D mission has none)."""
    metric = np.ones(d)
    metric[-1] = 1.0 / downwash if d == 3 else 1.0
    return metric


def cruise_durations(waypoints: np.ndarray, speed: float) -> np.ndarray:
    """Leg durations at a cruising speed; the first and last legs allow for starting and stopping
    at rest (the Hermite route's peak speed on a lone leg is 1.5x its mean). The load-time horizon
    check and the optimizer's initial timing both use it, so an accepted mission starts on time."""
    dur = np.linalg.norm(np.diff(waypoints, axis=0), axis=1) / speed
    dur[0] *= 1.5
    dur[-1] *= 1.5 if len(dur) > 1 else 1.0
    return dur
