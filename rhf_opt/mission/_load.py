"""Reading a mission file: one reader per TOML table, each error naming file, key and value."""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType

import numpy as np
from scipy.spatial.distance import pdist

from .._reading import read_utf8
from ..errors import FormationError, MissionError
from ..geometry._affine import affine_rank, rotation
from ..geometry._shapes import named_shape
from ._environment import obstacle_distances
from ._events import check_moved_waypoints, read_events
from ._mission import (
    FAILURE_KINDS,
    Failure,
    Gains,
    Mission,
    Vehicle,
    cruise_durations,
    separation_metric,
)
from ._obstacles import read_obstacles
from ._route_checks import check_height, check_turns
from ._schedule_tables import read_maneuver, read_reorganization
from ._schema import DEFAULT_WEIGHTS, MAX_COORDINATE, TABLE_NAMES, TABLES, default, keys
from ._tables import TableReader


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
    if np.abs(nominal).max() > MAX_COORDINATE:
        raise f.fail("shape" if shape is not None else "nominal", f"reaches beyond {MAX_COORDINATE:g} m")
    if f.data.get("rotate_deg") is not None:
        # turn the shape about the vertical axis (e.g. a pentagon with a vertex to the side)
        nominal = nominal @ rotation(math.radians(f.angle("rotate_deg")), d).T
    if n < d + 1 or affine_rank(nominal) < d + 1:
        raise f.fail("nominal", f"the {n} slots do not affinely span R^{d}")
    # the route is the path of the shape's centroid: centre the slots on it
    nominal = nominal - nominal.mean(axis=0)
    sep = float(pdist(nominal).min())
    if sep < 1e-9:
        raise f.fail("nominal", "two slots coincide")
    n_l = f.number("leaders", d + 1, integer=True)  # the schema's "d + 1"
    if not d + 1 <= n_l <= n:
        raise f.fail("leaders", f"= {n_l}: needs between d+1 = {d + 1} and n = {n}")
    init = f.get("initial_leaders", ())
    if init:
        if not isinstance(init, list) or len(init) != n_l or not all(isinstance(i, int) and 0 <= i < n for i in init):
            raise f.fail("initial_leaders", f"= {init!r}: expected {n_l} distinct agent indices in 0..{n - 1}")
        if len(set(init)) != n_l or affine_rank(nominal[init]) < d + 1:
            raise f.fail("initial_leaders", f"= {init!r}: the leaders' slots must be distinct and affinely span R^{d}")
    f.check_unknown(keys("formation"))
    return nominal, n_l, tuple(init)


def _vehicle(rd: TableReader, nominal: np.ndarray) -> Vehicle:
    v = rd.table("vehicle")
    fields = [f.name for f in dataclasses.fields(Vehicle)]
    spec = TABLES["vehicle"]
    vehicle = Vehicle(*(v.number(k, spec[k].default, nonneg=True, positive=spec[k].bounds[0] > 0) for k in fields))
    v.check_unknown(keys("vehicle"))
    for key in fields:
        lo, hi = spec[key].bounds
        value = getattr(vehicle, key)
        if not lo <= value <= hi:
            raise v.fail(key, f"= {value} is not a physical value (expected {lo} to {hi})")
    if vehicle.downwash != 1.0 and nominal.shape[1] == 2:
        raise v.fail("downwash", f"= {vehicle.downwash}: a 2D mission has no vertical axis; leave it at 1")
    # in the metric separation is measured in (the vertical scaled down by the downwash ratio)
    spacing = float(pdist(nominal * separation_metric(nominal.shape[1], vehicle.downwash)).min())
    if 2 * vehicle.radius >= spacing:
        raise v.fail(
            "radius",
            f"= {vehicle.radius} m: two bodies do not fit between the closest slots "
            f"({spacing:.3f} m apart); shrink the radius or grow formation.size",
        )
    need = 2 * vehicle.radius + vehicle.safety_margin
    if need > spacing and need <= float(pdist(nominal).min()):
        raise v.fail(
            "downwash",
            f"= {vehicle.downwash}: with vertical distances divided by it, the closest slots are {spacing:.3f} m "
            f"apart, less than two radii plus the margin ({need:.3f} m): the nominal formation stacks drones "
            "too closely for their downwash",
        )
    if need > spacing:
        raise v.fail(
            "safety_margin",
            f"= {vehicle.safety_margin} m: the closest slots are {spacing:.3f} m apart, less than two radii "
            f"plus the margin ({2 * vehicle.radius + vehicle.safety_margin:.3f} m): the nominal formation "
            "itself would violate it",
        )
    return vehicle


def _gains(rd: TableReader) -> Gains:
    c = rd.table("control")
    gains = Gains(*(c.number(f.name, default("control", f.name), positive=True) for f in dataclasses.fields(Gains)))
    c.check_unknown(keys("control"))
    return gains


def _time(rd: TableReader) -> tuple[float, float]:
    t = rd.table("time")
    dt, horizon = t.number("dt", default("time", "dt"), positive=True), t.number("horizon", positive=True)
    if dt > 0.1:
        raise t.fail("dt", f"= {dt} s is too coarse for the drones' dynamics (at most 0.1 s)")
    if horizon / dt < 10:
        raise t.fail("horizon", f"= {horizon} s is fewer than 10 steps of dt = {dt} s")
    if horizon / dt > 200_000:
        raise t.fail("dt", f"= {dt} s gives {horizon / dt:.0f} steps over {horizon} s; keep it under 200000")
    if abs(horizon / dt - round(horizon / dt)) > 1e-6:
        raise t.fail("horizon", f"= {horizon} s is not a whole number of dt = {dt} s steps")
    t.check_unknown(keys("time"))
    return dt, horizon


def _route(rd: TableReader, d: int, vehicle: Vehicle, horizon: float) -> tuple[np.ndarray, float, float]:
    route = rd.table("route")
    wps = route.array("waypoints", f"a list of {d}-coordinate points")
    if wps is None:
        raise route.fail("waypoints", "is required (the first one is the start)")
    if wps.shape[1] != d or len(wps) < 2:
        raise route.fail(
            "waypoints",
            f"expected at least 2 points of {d} coordinates (the formation's dimension), got shape {wps.shape}",
        )
    if np.abs(wps).max() > MAX_COORDINATE:
        raise route.fail("waypoints", f"a coordinate reaches beyond {MAX_COORDINATE:g} m")
    legs = np.linalg.norm(np.diff(wps, axis=0), axis=1)
    if np.any(legs < 1e-6):
        k = int(np.argmax(legs < 1e-6))
        raise route.fail("waypoints", f"waypoints {k} and {k + 1} coincide at {wps[k].tolist()}")
    cruise = route.number("speed", 0.8 * vehicle.max_speed, positive=True)  # the schema's "0.8 max_speed"
    if cruise > vehicle.max_speed:
        raise route.fail("speed", f"= {cruise} m/s exceeds vehicle.max_speed = {vehicle.max_speed} m/s")
    needed = float(cruise_durations(wps, cruise).sum())
    if needed > horizon:
        raise route.fail(
            "speed",
            f"the route is {legs.sum():.1f} m long: at {cruise} m/s, starting and stopping at rest, it takes "
            f"{needed:.1f} s, more than time.horizon = {horizon} s",
        )
    tolerance = route.number("tolerance", default("route", "tolerance"), positive=True)
    route.check_unknown(keys("route"))
    return wps, cruise, tolerance


def _weights(rd: TableReader) -> Mapping[str, float]:
    ob = rd.table("objective")
    weights = dict(DEFAULT_WEIGHTS)
    for k in ob.data:
        if k in DEFAULT_WEIGHTS:
            weights[k] = ob.number(k, nonneg=True)
    ob.check_unknown(keys("objective"))
    return MappingProxyType(weights)


def _failure(rd: TableReader, n: int, horizon: float) -> Failure | None:
    if "failure" not in rd.data:
        return None
    fa = rd.table("failure")
    kind = fa.get("kind")
    if kind not in FAILURE_KINDS:
        raise fa.fail("kind", f"= {kind!r}: expected 'leader', 'follower' or 'dropout'")
    t_f = fa.number("time", positive=True)
    if t_f >= horizon:
        raise fa.fail("time", f"= {t_f} s is not before the horizon {horizon} s")
    agent = fa.number("agent", default("failure", "agent"), integer=True)
    if not -1 <= agent < n:
        raise fa.fail("agent", f"= {agent}: expected an agent index in 0..{n - 1} (or omit it)")
    failure = Failure(kind, agent, t_f, fa.number("duration", default("failure", "duration"), positive=True))
    fa.check_unknown(keys("failure"))
    return failure


def mission_from_dict(data: Mapping, source: str = "<dict>") -> Mission:
    """Validate a parsed mission (the TOML document as a dict) and build a :class:`Mission`."""
    rd = TableReader(data, source)
    name = rd.get("name", Path(source).stem)
    description = rd.get("description", default("", "description"))
    if not isinstance(name, str) or not isinstance(description, str):
        raise rd.fail("name", "name and description must be strings")
    nominal, n_l, init = _formation(rd)
    n, d = nominal.shape
    vehicle = _vehicle(rd, nominal)
    gains = _gains(rd)
    dt, horizon = _time(rd)
    waypoints, cruise, tolerance = _route(rd, d, vehicle, horizon)
    maneuver = read_maneuver(rd, d, horizon)
    reorganization = read_reorganization(rd, nominal, n_l, horizon)
    weights = _weights(rd)
    failure = _failure(rd, n, horizon)
    events, hidden = read_events(rd, n, d, horizon, waypoints)
    keyframes, shape_free = maneuver.keyframes, maneuver.optimize_shape
    singular = [np.linalg.svd(k.matrix, compute_uv=False) for k in keyframes]
    smallest = maneuver.scale[0] if shape_free else min((float(s.min()) for s in singular), default=1.0)
    largest = maneuver.scale[1] if shape_free else max((float(s.max()) for s in singular), default=1.0)
    # how far from the route a drone can be: the widest slot at the largest scale, a body, the margin
    reach = float(np.linalg.norm(nominal, axis=1).max()) * largest + vehicle.radius + vehicle.safety_margin
    # the maps' distance grid covers the route's box grown by the reach and 1 m (the spline's
    # overshoot at turns), and saturates 1 m beyond a body and its margin (the clearance term and
    # the MPCs' rows read only distances below those)
    cap = 1.0 + vehicle.radius + vehicle.safety_margin
    env, names, gates, maps, files, revealed, found = read_obstacles(
        rd, d, waypoints, pad=reach + 1.0, cap=cap, hidden=hidden
    )
    events = [dataclasses.replace(e, obstacle=found[i]) if i in found else e for i, e in enumerate(events)]
    check_moved_waypoints(rd, events, revealed[-1] if revealed else None, env, maps, vehicle.radius)
    key = "formation.size" if rd.data["formation"].get("shape") is not None else "formation.nominal"
    if maneuver.maneuver == "heading":
        check_turns(rd, key, nominal, smallest, vehicle.max_speed, horizon, waypoints)
    check_height(rd, key, nominal, smallest, vehicle.radius, vehicle.safety_margin, env.bounds)
    for m in maps:  # exactly, to the map's points
        near = m.distance(waypoints)
        if np.any(near < vehicle.radius):
            k = int(np.argmax(near < vehicle.radius))
            raise rd.fail(
                "route.waypoints",
                f"waypoint {k} at {waypoints[k].tolist()} is {max(near[k], 0.0):.3f} m from {m.name}, "
                f"inside occupied space (a body needs {vehicle.radius} m)",
            )
    inside = np.asarray(obstacle_distances(env, waypoints)).min(axis=-1) < vehicle.radius
    if np.any(inside):
        k = int(np.argmax(inside))
        raise rd.fail(
            "route.waypoints", f"waypoint {k} at {waypoints[k].tolist()} is inside an obstacle or out of bounds"
        )
    rd.check_unknown({*keys(""), *TABLE_NAMES})
    return Mission(
        name=name,
        description=description,
        nominal=nominal,
        n_leaders=n_l,
        vehicle=vehicle,
        gains=gains,
        waypoints=waypoints,
        cruise_speed=cruise,
        dt=dt,
        horizon=horizon,
        environment=env,
        weights=weights,
        initial_leaders=init,
        waypoint_tolerance=tolerance,
        failure=failure,
        obstacle_names=names,
        gates=gates,
        source=source,
        maps=maps,
        events=tuple(events),
        revealed=revealed,
        files=files,
        **maneuver._asdict(),
        **reorganization._asdict(),
    )


def load_mission(path) -> Mission:
    """Load and validate a mission TOML file (docs/missions.md lists every key)."""
    p = Path(path)
    text = read_utf8(p)  # read once: the mission keeps these bytes (UTF-8 decodes and encodes back exactly)
    raw = text.encode("utf-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(f"{p}: not valid TOML ({exc})") from None
    return dataclasses.replace(mission_from_dict(data, str(p)), text=raw)


def as_mission(value, name: str = "mission"):
    """A :class:`rhf_opt.Mission` from a Mission, a mission file's path or a mission document (the
    dict a TOML file parses to); anything else is a ``TypeError`` naming the argument."""
    if isinstance(value, Mission):
        return value
    if isinstance(value, (str, os.PathLike)):
        return load_mission(value)
    if isinstance(value, Mapping):
        return mission_from_dict(value)
    raise TypeError(f"{name}: expected a Mission, a mission file's path or a mission dict, got {type(value).__name__}")
