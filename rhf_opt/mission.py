"""Missions: the nominal shape, vehicles, route, environment, objective weights and time grid.

A mission is loaded from a TOML file by :func:`load_mission` and validated there; every error is
a :class:`MissionError` naming the file, the key and the value. The schema is documented in the
README ("Mission files").
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .affine import affine_rank, rotation
from .environment import Environment, random_forest, signed_distance
from .errors import FormationError, MissionError
from .measures import pair_distances
from .schema import TableReader
from .shapes import named_shape

#: Objective terms and their default weights (see objectives.py for each term's definition).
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


@dataclasses.dataclass(frozen=True)
class Failure:
    """An agent's failure: ``leader`` or ``follower`` (the agent stops: it brakes to a hover and
    falls silent) or ``dropout`` (its link is down for ``duration`` s). In a mission's
    ``[failure]`` table ``agent = -1`` means any agent of that kind, drawn per run."""

    kind: str
    agent: int
    time: float
    duration: float = 0.0  # dropout length (s)

    @property
    def loses_agent(self) -> bool:
        return self.kind != "dropout"


@dataclasses.dataclass(frozen=True)
class Vehicle:
    max_speed: float = 1.9  # m/s, the paper's drones
    max_accel: float = 4.0  # m/s^2
    radius: float = 0.12  # m, half the 23 cm frame
    safety_margin: float = 0.1  # m: required gap body to body and body to obstacle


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
    obstacle_names: tuple[str, ...] = ()  # one per obstacle, in Environment order (spheres, cylinders, boxes, hoops)
    gates: tuple[tuple[float, ...], ...] = ()  # centres of the gates and hoops (shape keyframes may sit there)
    source: str = "<dict>"

    @property
    def n(self) -> int:
        return self.nominal.shape[0]

    @property
    def d(self) -> int:
        return self.nominal.shape[1]

    @property
    def steps(self) -> int:
        return int(round(self.horizon / self.dt))


def cruise_durations(waypoints: np.ndarray, speed: float) -> np.ndarray:
    """Leg durations at a cruising speed; the first and last legs allow for starting and stopping
    at rest (the Hermite route's peak speed on a lone leg is 1.5x its mean). The load-time horizon
    check and the optimizer's initial timing both use it, so an accepted mission starts on time."""
    dur = np.linalg.norm(np.diff(waypoints, axis=0), axis=1) / speed
    dur[0] *= 1.5
    dur[-1] *= 1.5 if len(dur) > 1 else 1.0
    return dur


def _formation(rd: TableReader) -> tuple[np.ndarray, int, tuple[int, ...]]:
    f = rd.table("formation")
    shape, nominal = f.get("shape"), f.array("nominal", "an (n, d) list of slot coordinates")
    if (shape is None) == (nominal is None):
        raise f.fail("shape", "give exactly one of formation.shape (a bundled name) or formation.nominal")
    if shape is not None:
        size = None if f.data.get("size") is None else f.number("size", positive=True)
        try:
            nominal = named_shape(str(shape), size)
        except FormationError as exc:
            raise f.fail("shape", str(exc)) from None
    n, d = nominal.shape
    if d not in (2, 3):
        raise f.fail("nominal", f"slots must have 2 or 3 coordinates, got {d}")
    if f.data.get("rotate_deg") is not None:
        # turn the shape about the vertical axis (e.g. a pentagon with a vertex to the side)
        nominal = nominal @ rotation(math.radians(f.number("rotate_deg")), d).T
    if n < d + 1 or affine_rank(nominal) < d + 1:
        raise f.fail("nominal", f"the {n} slots do not affinely span R^{d}")
    # the route is the path of the shape's centroid: centre the slots on it
    nominal = nominal - nominal.mean(axis=0)
    sep = float(pair_distances(nominal).min())
    if sep < 1e-9:
        raise f.fail("nominal", "two slots coincide")
    n_l = f.number("leaders", d + 1, integer=True)
    if not d + 1 <= n_l <= n:
        raise f.fail("leaders", f"= {n_l}: needs between d+1 = {d + 1} and n = {n}")
    init = f.get("initial_leaders", ())
    if init:
        if not isinstance(init, list) or len(init) != n_l or not all(isinstance(i, int) and 0 <= i < n for i in init):
            raise f.fail("initial_leaders", f"= {init!r}: expected {n_l} distinct agent indices in 0..{n - 1}")
        if len(set(init)) != n_l or affine_rank(nominal[init]) < d + 1:
            raise f.fail("initial_leaders", f"= {init!r}: the leaders' slots must be distinct and affinely span R^{d}")
    f.check_unknown({"shape", "size", "nominal", "rotate_deg", "leaders", "initial_leaders"})
    return nominal, n_l, tuple(init)


def _gate_boxes(o: TableReader, d: int) -> list[list[float]]:
    """A gate is a wall with an opening: ``width`` (m) wide (and ``height`` tall in 3D), walls
    ``wall`` m long beside it (and above and below it in 3D), ``thickness`` deep along the gate's
    normal (``yaw_deg``, the direction of flight through it). Built from boxes, so a formation
    must really fly through the opening."""
    c = o.array("center", f"{d} numbers", ndim=1)
    if c is None or c.shape != (d,):
        raise o.fail("center", f"expected {d} numbers")
    width, wall = o.number("width", positive=True), o.number("wall", 2.0, positive=True)
    depth, yaw = o.number("thickness", 0.1, positive=True), math.radians(o.number("yaw_deg", 0.0))
    across = np.array([-math.sin(yaw), math.cos(yaw)])
    half_side = width / 2 + wall / 2
    if d == 2:
        return [[*(c + sign * half_side * across), depth / 2, wall / 2, yaw] for sign in (-1, 1)]
    height = o.number("height", positive=True)
    span = height / 2 + wall
    sides = [[*(c + np.r_[sign * half_side * across, 0.0]), depth / 2, wall / 2, span, yaw] for sign in (-1, 1)]
    lintels = [[*(c + np.r_[0.0, 0.0, sign * (height / 2 + wall / 2)]), depth / 2, width / 2, wall / 2, yaw]
               for sign in (-1, 1)]
    return sides + lintels


def _obstacles(rd: TableReader, d: int, waypoints: np.ndarray) -> tuple[Environment, tuple[str, ...], tuple]:
    """The environment, one name per obstacle in Environment order (for violation reports), and
    the centres of the gates and hoops."""
    env = Environment.empty(d)
    spheres, cylinders, boxes, hoops = [], [], [], []
    names = {"spheres": [], "cylinders": [], "boxes": [], "hoops": []}
    gates = []
    for i, o in enumerate(rd.tables("obstacles", "[[obstacles]]")):
        kind = o.get("type")
        label = f"obstacles[{i}] ({kind})"
        if kind == "sphere":
            c = o.array("center", f"{d} numbers", ndim=1)
            if c is None or c.shape != (d,):
                raise o.fail("center", f"expected {d} numbers")
            spheres.append([*c, o.number("radius", positive=True)])
            names["spheres"].append(label)
        elif kind == "cylinder":
            c = o.array("center", "2 numbers (x, y)", ndim=1)
            if c is None or c.shape[0] < 2:
                raise o.fail("center", "expected at least the (x, y) of the axis")
            cylinders.append([c[0], c[1], o.number("radius", positive=True), o.number("z_min", -1e9), o.number("z_max", 1e9)])
            names["cylinders"].append(label)
        elif kind == "box":
            c = o.array("center", f"{d} numbers", ndim=1)
            s = o.array("size", f"{d} full side lengths", ndim=1)
            if c is None or c.shape != (d,) or s is None or s.shape != (d,) or np.any(s <= 0):
                raise o.fail("size", f"center and size must be {d} numbers each, sizes positive")
            boxes.append([*c, *(s / 2), math.radians(o.number("yaw_deg", 0.0))])
            names["boxes"].append(label)
        elif kind == "gate":
            parts = _gate_boxes(o, d)
            boxes.extend(parts)
            gates.append(tuple(float(x) for x in o.array("center", f"{d} numbers", ndim=1)))
            names["boxes"].extend([label] * len(parts))
        elif kind == "hoop":
            c = o.array("center", f"{d} numbers", ndim=1)
            if c is None or c.shape != (d,):
                raise o.fail("center", f"expected {d} numbers")
            ring, tube = o.number("radius", positive=True), o.number("thickness", 0.05, positive=True)
            if tube >= ring:
                raise o.fail("thickness", f"= {tube} must be smaller than the radius {ring}")
            hoops.append([*c, math.radians(o.number("yaw_deg", 0.0)), ring, tube])
            gates.append(tuple(float(x) for x in c))
            names["hoops"].append(label)
        else:
            raise o.fail("type", f"= {kind!r}: expected one of sphere, cylinder, box, gate, hoop")
        known = {"type", "center", "radius", "z_min", "z_max", "size", "yaw_deg", "thickness", "width", "wall", "height"}
        o.check_unknown(known)
    forest = rd.get("forest")
    if forest is not None:
        fo = rd.table("forest")
        region = fo.array("region", "[[xmin, ymin], [xmax, ymax]]")
        if region is None or region.shape != (2, 2) or np.any(region[1] <= region[0]):
            raise fo.fail("region", "expected [[xmin, ymin], [xmax, ymax]] with max > min")
        if np.abs(region).max() > MAX_COORDINATE:
            raise fo.fail("region", f"= {region.tolist()} reaches beyond {MAX_COORDINATE:g} m")
        rad = fo.array("radius", "[rmin, rmax]", default=[0.2, 0.4], ndim=1)
        if rad.shape != (2,) or not 0 < rad[0] <= rad[1]:
            raise fo.fail("radius", f"= {rad.tolist()}: expected [rmin, rmax] with 0 < rmin <= rmax")
        count = fo.number("count", integer=True, positive=True)
        # trees need their own disc plus the gap: more than the region can hold is refused, not searched for
        gap = fo.number("min_gap", 1.0, nonneg=True)
        area = float(np.prod(region[1] - region[0]))
        room = area / (math.pi * (rad[0] + gap / 2) ** 2) + 1  # float: a huge region is not an overflow
        if count > room:
            raise fo.fail("count", f"= {count} trees of radius >= {rad[0]} m with min_gap {gap} m cannot fit in the "
                                   f"{area:.1f} m^2 region (at most about {room:.0f})")
        corridor = fo.number("corridor", 0.0, nonneg=True)
        keep = waypoints
        if corridor > 0:  # keep trees off the route itself: sample its legs every 0.25 m
            keep = np.concatenate([np.linspace(a, b, max(2, int(np.linalg.norm(b - a) / 0.25)))
                                   for a, b in zip(waypoints[:-1], waypoints[1:])])
        seed = fo.number("seed", 0, integer=True, nonneg=True)
        clear = max(corridor, fo.number("clear_radius", 2.0, nonneg=True)) if corridor == 0 else corridor
        try:
            trees = random_forest(seed, count, region, tuple(rad), gap, keep, clear)
        except MissionError as exc:
            raise fo.fail("count", str(exc).removeprefix("forest: ")) from None
        fo.check_unknown({"seed", "count", "region", "radius", "min_gap", "clear_radius", "corridor"})
        cylinders.extend(trees.tolist())
        names["cylinders"].extend(f"forest tree {k}" for k in range(len(trees)))
    b = rd.table("bounds")
    floor = -np.inf if b.data.get("floor") is None else b.number("floor")
    ceiling = np.inf if b.data.get("ceiling") is None else b.number("ceiling")
    b.check_unknown({"floor", "ceiling"})
    if floor >= ceiling:
        raise b.fail("ceiling", f"= {ceiling} must be above the floor {floor}")

    def arr(rows, width):
        return np.asarray(rows, dtype=np.float64).reshape(-1, width)

    env = dataclasses.replace(
        env,
        spheres=arr(spheres, d + 1),
        cylinders=arr(cylinders, 5),
        boxes=arr(boxes, 2 * d + 1),
        hoops=arr(hoops, d + 3),
        bounds=np.array([floor, ceiling]),
    )
    return env, tuple(names["spheres"] + names["cylinders"] + names["boxes"] + names["hoops"]), tuple(gates)


def mission_from_dict(data: Mapping, source: str = "<dict>") -> Mission:
    """Validate a parsed mission (the TOML document as a dict) and build a :class:`Mission`."""
    rd = TableReader(data, source)
    name = rd.get("name", Path(source).stem)
    description = rd.get("description", "")
    if not isinstance(name, str) or not isinstance(description, str):
        raise rd.fail("name", "name and description must be strings")
    nominal, n_l, init = _formation(rd)
    n, d = nominal.shape

    v = rd.table("vehicle")
    vehicle = Vehicle(
        v.number("max_speed", Vehicle.max_speed, positive=True),
        v.number("max_accel", Vehicle.max_accel, positive=True),
        v.number("radius", Vehicle.radius, positive=True),
        v.number("safety_margin", Vehicle.safety_margin, nonneg=True),
    )
    v.check_unknown({"max_speed", "max_accel", "radius", "safety_margin"})
    for key, value, lo, hi in (("max_speed", vehicle.max_speed, 0.01, 100.0), ("max_accel", vehicle.max_accel, 0.01, 100.0),
                               ("radius", vehicle.radius, 0.005, 10.0), ("safety_margin", vehicle.safety_margin, 0.0, 10.0)):
        if not lo <= value <= hi:
            raise v.fail(key, f"= {value} is not a physical value (expected {lo} to {hi})")
    spacing = float(pair_distances(nominal).min())
    if 2 * vehicle.radius >= spacing:
        raise v.fail("radius", f"= {vehicle.radius} m: two bodies do not fit between the closest slots "
                               f"({spacing:.3f} m apart); shrink the radius or grow formation.size")
    if 2 * vehicle.radius + vehicle.safety_margin > spacing:
        raise v.fail("safety_margin", f"= {vehicle.safety_margin} m: the closest slots are {spacing:.3f} m apart, "
                                      f"less than two radii plus the margin ({2 * vehicle.radius + vehicle.safety_margin:.3f} m): "
                                      "the nominal formation itself would violate it")

    c = rd.table("control")
    gains = Gains(*(c.number(f.name, f.default, positive=True) for f in dataclasses.fields(Gains)))
    c.check_unknown({f.name for f in dataclasses.fields(Gains)})

    t = rd.table("time")
    dt, horizon = t.number("dt", 0.02, positive=True), t.number("horizon", positive=True)
    if dt > 0.1:
        raise t.fail("dt", f"= {dt} s is too coarse for the drones' dynamics (at most 0.1 s)")
    if horizon / dt < 10:
        raise t.fail("horizon", f"= {horizon} s is fewer than 10 steps of dt = {dt} s")
    if horizon / dt > 200_000:
        raise t.fail("dt", f"= {dt} s gives {horizon / dt:.0f} steps over {horizon} s; keep it under 200000")
    if abs(horizon / dt - round(horizon / dt)) > 1e-6:
        raise t.fail("horizon", f"= {horizon} s is not a whole number of dt = {dt} s steps")
    t.check_unknown({"dt", "horizon"})

    route = rd.table("route")
    wps = route.array("waypoints", f"a list of {d}-coordinate points")
    if wps is None:
        raise route.fail("waypoints", "is required (the first one is the start)")
    if wps.shape[1] != d or len(wps) < 2:
        raise route.fail("waypoints", f"expected at least 2 points of {d} coordinates (the formation's dimension), got shape {wps.shape}")
    if np.abs(wps).max() > MAX_COORDINATE:
        raise route.fail("waypoints", f"a coordinate reaches beyond {MAX_COORDINATE:g} m")
    legs = np.linalg.norm(np.diff(wps, axis=0), axis=1)
    if np.any(legs < 1e-6):
        k = int(np.argmax(legs < 1e-6))
        raise route.fail("waypoints", f"waypoints {k} and {k + 1} coincide at {wps[k].tolist()}")
    cruise = route.number("speed", 0.8 * vehicle.max_speed, positive=True)
    if cruise > vehicle.max_speed:
        raise route.fail("speed", f"= {cruise} m/s exceeds vehicle.max_speed = {vehicle.max_speed} m/s")
    needed = float(cruise_durations(wps, cruise).sum())
    if needed > horizon:
        raise route.fail(
            "speed",
            f"the route is {legs.sum():.1f} m long: at {cruise} m/s, starting and stopping at rest, it takes "
            f"{needed:.1f} s, more than time.horizon = {horizon} s",
        )
    tolerance = route.number("tolerance", 1.0, positive=True)
    route.check_unknown({"waypoints", "speed", "tolerance"})

    m = rd.table("maneuver")
    kind = m.get("kind", "heading")
    if kind not in ("heading", "free"):
        raise m.fail("kind", f"= {kind!r}: expected 'heading' (A = R(psi) S) or 'free'")
    transition = m.number("transition", 1.0, positive=True)
    if transition > horizon / 2:
        raise m.fail("transition", f"= {transition} s: a relabelling blend cannot take more than half the "
                                   f"horizon ({horizon} s)")
    keyframes = []
    for kr in m.tables("keyframes", "{ t = ..., A = [[...]] }"):
        mat = kr.array("A", f"a {d}x{d} matrix")
        if mat is None or mat.shape != (d, d):
            raise kr.fail("A", f"expected a {d}x{d} matrix")
        sv = np.linalg.svd(mat, compute_uv=False)
        if sv[0] < 1e-3:  # a line (rank 1, the paper's Exp. 4) is a formation; a point is not
            raise kr.fail("A", f"= {mat.tolist()} collapses the formation to a point (singular values "
                               f"{np.round(sv, 4).tolist()})")
        time = kr.number("t", nonneg=True)
        if keyframes and time <= keyframes[-1].time:
            raise kr.fail("t", f"= {time} must be after the previous keyframe's {keyframes[-1].time}")
        kr.check_unknown({"A", "t"})
        keyframes.append(Keyframe(time, mat))
    optimize_shape = m.get("optimize_shape", not keyframes)
    if not isinstance(optimize_shape, bool):
        raise m.fail("optimize_shape", f"= {optimize_shape!r}: expected true or false")
    scale = m.array("scale", "[min, max] singular values of a shape keyframe", default=[0.5, 1.5], ndim=1)
    if scale.shape != (2,) or not 0 < scale[0] <= 1 <= scale[1] <= 10:
        raise m.fail("scale", f"= {scale.tolist()}: expected [min, max] with 0 < min <= 1 <= max <= 10")
    if optimize_shape:
        for k, key in enumerate(keyframes):
            sv = np.linalg.svd(key.matrix, compute_uv=False)
            if np.linalg.det(key.matrix) <= 0 or sv.min() < scale[0] - 1e-9 or sv.max() > scale[1] + 1e-9:
                raise m.fail(f"keyframes[{k}].A", f"has singular values {np.round(sv, 4).tolist()} (det "
                             f"{np.linalg.det(key.matrix):.3g}) outside maneuver.scale = {scale.tolist()}; the "
                             "optimizer keeps each keyframe a rotation-scaling within the scale (or set optimize_shape = false)")
    m.check_unknown({"kind", "transition", "keyframes", "optimize_shape", "scale"})

    ro = rd.table("reorganization")
    max_reorg = ro.number("max", 5, integer=True, nonneg=True)
    switch = ro.get("switch_times", [])
    if not isinstance(switch, list) or not all(isinstance(s, (int, float)) and not isinstance(s, bool) for s in switch):
        raise ro.fail("switch_times", f"expected a list of times, got {switch!r}")
    if any(not 0 < s < horizon for s in switch) or any(b <= a for a, b in zip(switch, switch[1:])):
        raise ro.fail("switch_times", f"= {switch}: must increase strictly within (0, {horizon})")
    if len(switch) > max_reorg:
        raise ro.fail("switch_times", f"has {len(switch)} switches, more than reorganization.max = {max_reorg}")
    schedule = ro.get("leaders", [])
    if not isinstance(schedule, list):
        raise ro.fail("leaders", f"= {schedule!r}: expected a list of leader sets, one per segment (e.g. [[0, 1, 2]])")
    if schedule:
        if len(schedule) != len(switch) + 1:
            raise ro.fail("leaders", f"expected {len(switch) + 1} leader sets (one per segment), got {len(schedule)}")
        for k, s in enumerate(schedule):
            if not isinstance(s, list) or len(s) != n_l or len(set(s)) != n_l or not all(isinstance(i, int) and 0 <= i < n for i in s):
                raise ro.fail(f"leaders[{k}]", f"= {s!r}: expected {n_l} distinct agent indices in 0..{n - 1}")
            if affine_rank(nominal[s]) < d + 1:
                raise ro.fail(f"leaders[{k}]", f"= {s}: the slots do not affinely span R^{d}")
    comm = ro.number("comm_range", 1e9, positive=True)
    threshold = ro.number("formation_error_threshold", 0.3, positive=True)
    heartbeat = ro.number("heartbeat_timeout", 0.2, positive=True)
    ro.check_unknown({"max", "switch_times", "leaders", "comm_range", "formation_error_threshold", "heartbeat_timeout"})

    ob = rd.table("objective")
    weights = dict(DEFAULT_WEIGHTS)
    for k in ob.data:
        if k not in DEFAULT_WEIGHTS:
            continue
        weights[k] = ob.number(k, nonneg=True)
    ob.check_unknown(set(DEFAULT_WEIGHTS))

    failure = None
    if "failure" in data:
        fa = rd.table("failure")
        kind_f = fa.get("kind")
        if kind_f not in ("leader", "follower", "dropout"):
            raise fa.fail("kind", f"= {kind_f!r}: expected 'leader', 'follower' or 'dropout'")
        t_f = fa.number("time", positive=True)
        if t_f >= horizon:
            raise fa.fail("time", f"= {t_f} s is not before the horizon {horizon} s")
        agent = fa.number("agent", -1, integer=True)
        if not -1 <= agent < n:
            raise fa.fail("agent", f"= {agent}: expected an agent index in 0..{n - 1} (or omit it)")
        failure = Failure(kind_f, agent, t_f, fa.number("duration", 2.0, positive=True))
        fa.check_unknown({"kind", "time", "agent", "duration"})
    env, names, gates = _obstacles(rd, d, wps)
    inside = np.asarray(signed_distance(env, wps)) < vehicle.radius
    if np.any(inside):
        k = int(np.argmax(inside))
        raise rd.fail("route.waypoints", f"waypoint {k} at {wps[k].tolist()} is inside an obstacle or out of bounds")
    rd.check_unknown({"name", "description", "formation", "vehicle", "control", "time", "route", "maneuver",
                      "reorganization", "objective", "obstacles", "forest", "bounds", "failure"})
    return Mission(
        name, description, nominal, n_l, vehicle, gains, wps, cruise, dt, horizon, kind, transition, env,
        MappingProxyType(weights), max_reorg, comm, tuple(keyframes), tuple(float(s) for s in switch),
        tuple(tuple(s) for s in schedule), init, threshold, heartbeat, tolerance, optimize_shape, failure,
        (float(scale[0]), float(scale[1])), names, gates, source,
    )


def load_mission(path) -> Mission:
    """Load and validate a mission TOML file (see the README's "Mission files")."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionError(f"{p}: cannot read the mission file ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise MissionError(f"{p}: not a UTF-8 text file (byte {exc.start} is {exc.object[exc.start:exc.start + 1]!r}); "
                           "TOML files are UTF-8") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(f"{p}: not valid TOML ({exc})") from None
    return mission_from_dict(data, str(p))
