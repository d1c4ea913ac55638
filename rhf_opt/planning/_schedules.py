"""Discrete schedules: where the route turns, the two baselines (fixed leaders; leaders at the
front after each turn), and which relabellings and leader sets a turn may take."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..geometry._affine import fit_affine
from ..geometry._topology import front_leader_sets, greedy_leaders
from ..mission._mission import Mission
from ..plan._check import blend_keeps_shape, relabelling
from ..plan._initial import initial_plan
from ..plan._plan import Plan, capped_blends, with_noop_switches
from ..plan._references import plan_references


def turn_waypoints(mission: Mission) -> list[int]:
    """Interior waypoints where the route turns, sharpest first, at most ``max_reorganizations``,
    returned in route order."""
    w = mission.waypoints[:, :2]
    legs = np.diff(w, axis=0)
    angles = []
    for k in range(1, len(w) - 1):
        a, b = legs[k - 1], legs[k]
        cos = a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-12)
        angles.append((np.arccos(np.clip(cos, -1, 1)), k))
    chosen = [k for ang, k in sorted(angles, reverse=True) if ang > np.radians(10)][: mission.max_reorganizations]
    return sorted(chosen)


def leg_direction(mission: Mission, k: int) -> np.ndarray:
    v = mission.waypoints[k + 1, :2] - mission.waypoints[k, :2]
    return v / np.linalg.norm(v)


def turn_switch_times(mission: Mission, times: np.ndarray, turns: list[int]) -> np.ndarray:
    # centre the relabelling blend on the turn's apex, where the heading turns fastest
    return np.array([times[k] - 0.5 * mission.transition for k in turns])


def scheduled(mission: Mission, base: Plan, switch, leaders, perms) -> Plan:
    """``base`` with these switches (blended over the mission's transition), leader sets and roles."""
    switch = np.asarray(switch, dtype=np.float64)
    return dataclasses.replace(
        base,
        switch_times=switch,
        transitions=capped_blends(switch, np.full(len(switch), mission.transition)),
        leaders=np.sort(np.asarray(leaders, dtype=np.int32), axis=1),
        perms=np.asarray(perms, dtype=np.int32),
    )


def retimed(plan: Plan, timing: Plan) -> Plan:
    """``plan``'s schedule (leaders, roles, blends) on ``timing``'s route timing and shape keyframes,
    each switch kept at its place along the route (its fractional waypoint index)."""
    old, new = np.asarray(plan.waypoint_times), np.asarray(timing.waypoint_times)
    switch = np.interp(np.interp(np.asarray(plan.switch_times), old, np.arange(len(old))), np.arange(len(new)), new)
    return dataclasses.replace(
        plan,
        waypoint_times=new,
        shape_times=np.asarray(timing.shape_times),
        shape_keys=np.asarray(timing.shape_keys),
        switch_times=switch,
        transitions=capped_blends(switch, np.asarray(plan.transitions)),
    )


def fixed_plan(mission: Mission) -> Plan:
    """One segment, the mission's initial leaders or the front of the shape, identity roles."""
    return initial_plan(
        mission,
        switch_times=[],
        leaders=[mission.initial_leaders] if mission.initial_leaders else None,
        perms=[list(range(mission.n))],
    )


def heuristic_plan(mission: Mission) -> Plan:
    """Reorganize at each turn: leaders = furthest ahead along the new leg at the switch time."""
    turns = turn_waypoints(mission)
    base = fixed_plan(mission)
    if not turns:
        return base
    switch = turn_switch_times(mission, base.waypoint_times, turns)
    probe = per_turn(mission, base)
    refs = plan_references(mission, probe).p_ref
    leaders = [base.leaders[0]]
    for k, s in zip(turns, switch):
        pos = refs[int(round(s / mission.dt))]
        leaders.append(greedy_leaders(mission.nominal, mission.n_leaders, pos[:, :2] @ leg_direction(mission, k)))
    return scheduled(mission, base, switch, leaders, probe.perms)


def per_turn(mission: Mission, plan: Plan) -> Plan:
    """A one-segment plan as one segment per turn with switches that change nothing, so that every
    method's plan has the same shapes (one compilation) and the optimizer may keep a segment."""
    turns = turn_waypoints(mission)
    if plan.n_segments != 1 or not turns:
        return plan
    padded = with_noop_switches(plan, turn_switch_times(mission, plan.waypoint_times, turns), mission.transition)
    return dataclasses.replace(padded, transitions=capped_blends(padded.switch_times, padded.transitions))


def collapse(plan: Plan) -> Plan:
    """Drop the switches that keep the leader set and the roles (they change nothing)."""
    leaders, perms = np.asarray(plan.leaders), np.asarray(plan.perms)
    keep = [
        k
        for k in range(1, plan.n_segments)
        if not (np.array_equal(leaders[k], leaders[k - 1]) and np.array_equal(perms[k], perms[k - 1]))
    ]
    seg = [0] + keep
    return dataclasses.replace(
        plan,
        switch_times=np.asarray(plan.switch_times)[[k - 1 for k in keep]],
        transitions=np.asarray(plan.transitions)[[k - 1 for k in keep]],
        leaders=leaders[seg],
        perms=perms[seg],
    )


def turn_angle(mission: Mission, k: int) -> float:
    """Signed horizontal turn (rad) at interior waypoint k."""
    a = mission.waypoints[k, :2] - mission.waypoints[k - 1, :2]
    b = mission.waypoints[k + 1, :2] - mission.waypoints[k, :2]
    return math.atan2(a[0] * b[1] - a[1] * b[0], a @ b)


def blend_fits(mission: Mission, prev, new, turn: float, longest: float | None = None) -> bool:
    """Whether the relabelling from roles ``prev`` to ``new`` at a turn of ``turn`` rad keeps
    the shape (:func:`rhf_opt.plan.blend_keeps_shape`) and the vehicles' speed: an agent moves
    from its old slot to its new one within ``longest`` seconds (the longest blend the optimizer
    may choose there; default the mission's transition) on top of cruising, worst case in the
    same direction (a smoothstep's peak speed is 1.5x its mean); a rotation about the vertical
    is an arc, less what the turn itself absorbs."""
    if tuple(prev) == tuple(new):
        return True
    q = relabelling(prev, new)
    r = mission.nominal
    if not blend_keeps_shape(r, q):
        return False
    t, _, _ = fit_affine(r[q], r)
    radius = np.linalg.norm(r[:, :2], axis=1).max()
    angle = math.atan2(t[1, 0], t[0, 0])
    orthogonal = np.allclose(t[:2, :2].T @ t[:2, :2], np.eye(2), atol=1e-9)
    rigid = orthogonal and (mission.d == 2 or np.allclose(t[2], [0, 0, 1], atol=1e-9))
    if rigid:
        residual = angle if mission.maneuver == "free" else min(abs(_wrap(angle - turn)), abs(_wrap(angle + turn)))
        travel = abs(residual) * radius
    else:
        travel = float(np.linalg.norm(r[list(new)] - r[list(prev)], axis=1).max())
    blend = max(mission.transition, longest or 0.0)
    return mission.cruise_speed + 1.5 * travel / blend <= mission.vehicle.max_speed


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def candidates(mission: Mission, perms: list, per_perm: int = 2):
    """(perm, leaders) options for a segment: for each symmetry, the best front leader sets
    (greedy front selection: at most ``per_perm`` per symmetry, never an enumeration)."""
    out = []
    for perm in perms:
        r = mission.nominal[list(perm)]
        # nominal +x is the front (heading-aligned frame); the runner-up drops the weakest leader
        out += [(tuple(perm), lead) for lead in front_leader_sets(r, mission.n_leaders, r[:, 0], per_perm)]
    return out
