"""Starting plans: cruise timing, where the shape keyframes sit, leaders at the front."""

from __future__ import annotations

import numpy as np

from ..geometry._topology import greedy_leaders
from ..mission._load import as_mission
from ..mission._mission import Mission, cruise_durations
from ._plan import Plan, capped_blends


def cruise_times(mission: Mission, speed: float | None = None) -> np.ndarray:
    """Waypoint arrival times at a cruising speed (see :func:`rhf_opt.mission.cruise_durations`)."""
    return np.concatenate([[0.0], np.cumsum(cruise_durations(mission.waypoints, speed or mission.cruise_speed))])


def front_leaders(mission: Mission, perm, direction) -> tuple[int, ...]:
    """The viable leader set furthest ahead along ``direction`` (nominal frame) for roles ``perm``."""
    r = mission.nominal[list(perm)]
    score = r[:, : len(direction)] @ np.asarray(direction, dtype=np.float64)
    return greedy_leaders(r, mission.n_leaders, score)


#: A gate or hoop this close (m) to the route gets a shape keyframe where the route passes it.
GATE_REACH = 3.0


def keyframe_anchors(mission: Mission) -> np.ndarray:
    """Where the shape keyframes sit, as increasing fractional waypoint indices: every waypoint
    and the point of the route nearest each gate or hoop (so the shape can squeeze exactly
    there, not only at the waypoints around it)."""
    w = mission.waypoints
    anchors = list(range(len(w)))
    for c in mission.gates:
        c = np.asarray(c)
        best = (np.inf, 0.0)
        for k, (a, b) in enumerate(zip(w[:-1], w[1:])):
            u = float(np.clip((c - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0))
            best = min(best, (float(np.linalg.norm(a + u * (b - a) - c)), k + u))
        if best[0] <= GATE_REACH and min(abs(best[1] - x) for x in anchors) > 0.02:
            anchors.append(best[1])
    return np.array(sorted(anchors), dtype=np.float64)


def initial_plan(mission: Mission, *, leaders=None, perms=None, switch_times=None) -> Plan:
    """A feasible starting plan: cruise timing, the mission's keyframes (or the identity shape at
    every :func:`keyframe_anchors`), its prescribed schedule if any, else one segment led by the
    front of the shape."""
    mission = as_mission(mission)
    d, n = mission.d, mission.n
    wt = cruise_times(mission)
    if mission.keyframes:
        st = np.array([k.time for k in mission.keyframes])
        keys = np.stack([k.matrix for k in mission.keyframes])
    else:
        st = np.interp(keyframe_anchors(mission), np.arange(len(wt)), wt)
        keys = np.broadcast_to(np.eye(d), (len(st), d, d)).copy()
    switch = np.asarray(mission.switch_times if switch_times is None else switch_times, dtype=np.float64)
    k_count = len(switch) + 1
    if perms is None:
        perms = np.tile(np.arange(n), (k_count, 1))
    perms = np.asarray(perms, dtype=np.int32).reshape(k_count, n)
    if leaders is None:
        if mission.leader_schedule:
            leaders = mission.leader_schedule
        elif mission.initial_leaders:
            leaders = [mission.initial_leaders] * k_count
        else:
            leaders = [front_leaders(mission, p, np.eye(d)[0]) for p in perms]
    leaders = np.sort(np.asarray(leaders, dtype=np.int32).reshape(k_count, mission.n_leaders), axis=1)
    return Plan(wt, st, keys, switch, capped_blends(switch, np.full(len(switch), mission.transition)), leaders, perms)
