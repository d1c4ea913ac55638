"""The safety constraints of a trajectory, checked hard (NumPy): what ``feasible`` means.

A plan (or a flight) is feasible when, at every sample of its trajectory,

* separation: every two bodies keep ``vehicle.safety_margin`` between them (centres at least
  2 radius + margin apart);
* clearance: every body keeps the margin from every obstacle (a map: from its points, not its
  distance grid); floor/ceiling: from the bounds;
* speed and acceleration: within the vehicle's limits (1% tolerance for the time grid);
* waypoint: the formation centre passes within ``route.tolerance`` of each waypoint, in order;
* horizon: the plan reaches the last waypoint within ``time.horizon``.

:func:`violations` lists what fails, one entry per agent pair, agent-obstacle pair, agent or
waypoint, each at its worst moment, most severe first.
"""

from __future__ import annotations

import numpy as np

from ..mission._clearance import exact_distances
from ..mission._mission import Mission
from ._measures import closest_approach, distance, pairs, waypoints_reached

#: Relative tolerance on the speed and acceleration limits (finite differences on the grid).
LIMIT_TOLERANCE = 0.01


def _entry(constraint, time_s, agents, value, limit, **extra) -> dict:
    return {
        "constraint": constraint,
        "time_s": round(float(time_s), 4),
        "agents": [int(a) for a in agents],
        "value": round(float(value), 6),
        "limit": round(float(limit), 6),
        **extra,
    }


def _separation(mission: Mission, t, pos) -> list[dict]:
    r, margin = mission.vehicle.radius, mission.vehicle.safety_margin
    iu = pairs(mission.n)
    worst, when = closest_approach(pos, mission.separation_metric)
    worst = worst - 2 * r
    return [
        _entry("separation", t[when[q]], (iu[0][q], iu[1][q]), worst[q], margin)
        for q in np.flatnonzero(worst < margin - 1e-9)
    ]


def _clearance(mission: Mission, t, pos) -> list[dict]:
    r, margin = mission.vehicle.radius, mission.vehicle.safety_margin
    gap = exact_distances(mission, pos) - r  # (T, n, O + M + 2)
    names = list(mission.obstacle_names) + ["floor", "ceiling"]
    out = []
    for i, o in zip(*np.nonzero(gap.min(axis=0) < margin - 1e-9)):
        k = int(gap[:, i, o].argmin())
        kind = names[o] if o >= len(mission.obstacle_names) else "clearance"
        out.append(_entry(kind, t[k], (i,), gap[k, i, o], margin, obstacle=names[o]))
    return out


def _limits(t, series, bound, limit, name) -> list[dict]:
    """The agents whose ``series`` (T, n, d) passes ``bound``, each at its worst, against ``limit``."""
    mag = distance(series)  # (T, n)
    out = []
    for i in np.flatnonzero(mag.max(axis=0) > bound):
        k = int(mag[:, i].argmax())
        out.append(_entry(name, t[k], (i,), mag[k, i], limit))
    return out


def _route(mission: Mission, plan, t, pos) -> list[dict]:
    centre = pos.mean(axis=1)
    out = []
    for w, ok in enumerate(waypoints_reached(centre, mission.waypoints, mission.waypoint_tolerance)):
        if not ok:
            dist = distance(centre - mission.waypoints[w])
            k = int(dist.argmin())
            out.append(_entry("waypoint", t[k], (), dist[k], mission.waypoint_tolerance, waypoint=w))
    arrival = float(np.asarray(plan.waypoint_times)[-1])
    if arrival > mission.horizon + 1e-9:
        out.append(_entry("horizon", arrival, (), arrival, mission.horizon))
    return out


def _severity(v: dict) -> float:
    """How far past its limit, relative to the limit's scale (lower limits: the shortfall)."""
    lower = v["constraint"] in ("separation", "clearance", "floor", "ceiling")
    scale = max(abs(v["limit"]), 1e-3)
    return (v["limit"] - v["value"]) / scale if lower else (v["value"] - v["limit"]) / scale


def flight_violations(
    mission: Mission, t, positions, velocities, accelerations, *, limit_tolerance: float = LIMIT_TOLERANCE
) -> list[dict]:
    """The violated separation, clearance, floor, ceiling, speed and acceleration constraints of
    sampled states (T, n, d) at times t (T,) (no route or horizon: e.g. a written export's curves),
    as :func:`violations` lists them, most severe first; speed and acceleration may pass their
    limits by the fraction ``limit_tolerance``."""
    t, pos = np.asarray(t), np.asarray(positions)
    v = mission.vehicle
    found = (
        _separation(mission, t, pos)
        + _clearance(mission, t, pos)
        + _limits(t, np.asarray(velocities), v.max_speed * (1 + limit_tolerance), v.max_speed, "speed")
        + _limits(t, np.asarray(accelerations), v.max_accel * (1 + limit_tolerance), v.max_accel, "acceleration")
    )
    return sorted(found, key=_severity, reverse=True)


def violations(mission: Mission, plan, trajectory) -> list[dict]:
    """Every violated constraint (see the module doc) as ``{"constraint", "time_s", "agents",
    "value", "limit"}`` (plus ``"obstacle"`` or ``"waypoint"`` where it applies), most severe
    first; empty when the trajectory is feasible."""
    t = np.asarray(trajectory.t)
    pos = np.asarray(trajectory.positions)
    found = flight_violations(mission, t, pos, trajectory.velocities, trajectory.accelerations)
    return sorted(found + _route(mission, plan, t, pos), key=_severity, reverse=True)


def describe(v: dict) -> str:
    """One line for a violation, e.g. for the CLI's report."""
    who = (
        f"agents {v['agents']}"
        if len(v["agents"]) > 1
        else (f"agent {v['agents'][0]}" if v["agents"] else "the formation")
    )
    what = v.get("obstacle", f"waypoint {v['waypoint']}" if "waypoint" in v else "")
    where = f" ({what})" if what and what not in ("floor", "ceiling") else ""
    return (
        f"{v['constraint']}{where}: {who} at t = {v['time_s']:.2f} s, {v['value']:.4g} against limit {v['limit']:.4g}"
    )
