"""Hard numbers from a trajectory (NumPy): what users report and what the paper's tables show."""

from __future__ import annotations

import numpy as np

from ..mission._clearance import exact_distances
from ..mission._mission import Mission
from ..plan._check import segment_formations
from ..plan._plan import Plan
from ..simulation._trajectory import Trajectory
from ._measures import closest_approach, det_omega_ff, distance, step_lengths, waypoints_reached
from ._safety import violations

#: Violations listed in metrics.json (the most severe; ``n_violations`` counts them all).
MAX_REPORTED = 50


def _arrival_time(t: np.ndarray, centre: np.ndarray, goal: np.ndarray, tol: float) -> float | None:
    """First time after which the centre stays within ``tol`` of ``goal``, or None."""
    far = distance(centre - goal) > tol
    if far[-1]:
        return None
    last_far = np.flatnonzero(far)
    return float(t[last_far[-1] + 1]) if last_far.size else float(t[0])


def metrics(mission: Mission, plan: Plan, trajectory: Trajectory, objective: float | None = None) -> dict:
    """Per-drone path length and mean speed, spreads, mission time, clearance, separation,
    collisions, follower formation error, det(Omega_FF) per segment, waypoints reached and the
    safety constraints (``feasible``, ``violations``: see :func:`rhf_opt.score.violations`).

    Mission time is when the formation centre settles within 0.25 m (or the mission's smaller
    ``waypoint_tolerance``) of the final
    waypoint (the horizon if it never does); mean speed is path length over mission time.
    A collision is an agent pair closer than two body radii, or an agent whose body touches an
    obstacle, at any time (each pair or agent-obstacle contact counted once).
    """
    tr = {k: np.asarray(v) for k, v in vars(trajectory).items()}
    t, pos = tr["t"], tr["positions"]
    steps = step_lengths(pos)
    centre = pos.mean(axis=1)
    tol = mission.waypoint_tolerance
    arrival = _arrival_time(t, centre, mission.waypoints[-1], min(tol, 0.25))
    mission_time = arrival if arrival is not None else float(t[-1])
    # after arrival the formation hovers: count the path up to the mission time only
    upto = max(1, int(round(mission_time / mission.dt)))
    lengths = steps[:upto].sum(axis=0)
    speeds = lengths / max(mission_time, 1e-9)
    gaps = exact_distances(mission, pos).min(axis=-1) - mission.vehicle.radius
    pair, _ = closest_approach(pos, mission.separation_metric)  # each pair's closest, over time
    reached = waypoints_reached(centre, mission.waypoints, mission.waypoint_tolerance)
    dets = [det_omega_ff(f) for f in segment_formations(mission, plan)]
    switches = np.asarray(plan.switch_times)
    # a switch that keeps the leader set and the roles changes nothing: not a reorganization
    leaders, perms = np.asarray(plan.leaders), np.asarray(plan.perms)
    real = [
        k
        for k in range(len(switches))
        if not (np.array_equal(leaders[k], leaders[k + 1]) and np.array_equal(perms[k], perms[k + 1]))
    ]
    found = violations(mission, plan, trajectory)
    return {
        "path_length_m": lengths.round(4).tolist(),
        "path_length_spread_m": float(lengths.max() - lengths.min()),
        "mean_speed_mps": speeds.round(4).tolist(),
        "mean_speed_spread_mps": float(speeds.max() - speeds.min()),
        "mission_time_s": mission_time,
        "min_clearance_m": float(gaps.min()) if np.isfinite(gaps.min()) else None,  # None: nothing to clear
        "min_separation_m": float(pair.min() - 2 * mission.vehicle.radius),
        "collisions": int(np.sum(pair < 2 * mission.vehicle.radius) + np.sum((gaps < 0).any(axis=0))),
        "n_reorganizations": len(real),
        "switch_times_s": switches[real].round(4).tolist(),
        "det_omega_ff": dets,
        "det_omega_ff_min": float(min(dets)),
        "max_formation_error_m": float(tr["formation_error"].max()),
        "max_tracking_error_m": float(distance(pos - tr["references"]).max()),
        "max_speed_mps": float(distance(tr["velocities"]).max()),
        "reached_all_waypoints": bool(all(reached)),
        "waypoints_reached": reached,
        "objective": None if objective is None else float(objective),
        "feasible": not found,
        "safety_margin_m": mission.vehicle.safety_margin,
        "n_violations": len(found),
        "violations": found[:MAX_REPORTED],
    }
