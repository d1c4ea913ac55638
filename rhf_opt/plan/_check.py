"""A plan checked against its mission: shapes, times, symmetries, blends, leader sets."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import MissionError
from ..geometry import Formation, fit_affine, viable_role_permutations
from ..mission import Mission
from ._plan import Plan


def blend_keeps_shape(nominal: np.ndarray, perm) -> bool:
    """Whether the relabelling blend of this symmetry T stays a non-degenerate shape: rotations
    about the vertical turn rigidly (see :func:`rhf_opt.plan.relabel_transforms`); any other T is
    blended linearly, which must keep det((1 - s) T + s I) away from 0 (a reflection, or a half-turn about a horizontal
    axis, would collapse the shape and the agents' paths would cross)."""
    t, _, _ = fit_affine(nominal[list(perm)], nominal)
    d = t.shape[0]
    vertical = d == 2 or (np.allclose(t[2], [0, 0, 1], atol=1e-9) and np.allclose(t[:2, 2], 0, atol=1e-9))
    if vertical and np.allclose(t[:2, :2].T @ t[:2, :2], np.eye(2), atol=1e-9) and np.linalg.det(t) > 0:
        return True
    dets = [np.linalg.det((1 - s) * t + s * np.eye(d)) for s in np.linspace(0, 1, 21)]
    return bool(min(dets) > 0.1 * min(1.0, np.linalg.det(t)))


def relabelling(prev, new) -> list[int]:
    """The slot map of a switch: the slot ``prev[i]`` of agent i goes to ``new[i]``."""
    q = [0] * len(prev)
    for a, b in zip(prev, new):
        q[int(b)] = int(a)
    return q


def check_plan(mission: Mission, plan: Plan) -> Plan:
    """Check a plan against its mission; returns it as NumPy arrays or raises :class:`MissionError`."""
    n, d, n_l = mission.n, mission.d, mission.n_leaders
    if not isinstance(plan, Plan):
        raise MissionError(
            f"plan: expected a Plan (see initial_plan, optimize or read_plan), got {type(plan).__name__}"
        )
    p = Plan(*(np.asarray(getattr(plan, f.name)) for f in dataclasses.fields(Plan)))
    w = len(mission.waypoints)
    checks = [
        ("waypoint_times", (w,)),
        ("shape_keys", (len(p.shape_times), d, d)),
        ("leaders", (p.leaders.shape[0] if p.leaders.ndim == 2 else -1, n_l)),
        ("perms", (p.leaders.shape[0] if p.leaders.ndim == 2 else -1, n)),
        ("switch_times", (p.leaders.shape[0] - 1 if p.leaders.ndim == 2 else -1,)),
        ("transitions", (p.leaders.shape[0] - 1 if p.leaders.ndim == 2 else -1,)),
    ]
    for name, shape in checks:
        if getattr(p, name).shape != shape:
            raise MissionError(f"plan.{name}: expected shape {shape}, got {getattr(p, name).shape}")
    for name in ("waypoint_times", "shape_times", "shape_keys", "switch_times", "transitions"):
        arr = getattr(p, name)
        if not np.all(np.isfinite(arr)):
            raise MissionError(f"plan.{name}: contains a non-finite value ({arr.tolist()})")
    for name in ("waypoint_times", "shape_times", "switch_times"):
        arr = getattr(p, name)
        if np.any(np.diff(arr) <= 0):
            k = int(np.argmax(np.diff(arr) <= 0))
            raise MissionError(
                f"plan.{name}: must increase strictly, but entry {k + 1} = {arr[k + 1]} follows {arr[k]}"
            )
    if np.any(p.transitions <= 0):
        k = int(np.argmax(p.transitions <= 0))
        raise MissionError(f"plan.transitions[{k}] = {p.transitions[k]}: a relabelling blend must last a positive time")
    if p.waypoint_times[0] != 0:
        raise MissionError(f"plan.waypoint_times[0] = {p.waypoint_times[0]}: the route starts at t = 0")
    if len(p.switch_times) and not (0 < p.switch_times[0] and p.switch_times[-1] < mission.horizon):
        raise MissionError(f"plan.switch_times = {p.switch_times.tolist()}: must lie within (0, {mission.horizon})")
    symmetries = set(viable_role_permutations(mission.nominal))
    for k in range(p.leaders.shape[0]):
        perm = tuple(int(i) for i in p.perms[k])
        if perm not in symmetries:
            raise MissionError(
                f"plan segment {k}: permutation {list(perm)} is not an affine symmetry of the shape "
                "(agents would jump); see viable_role_permutations()"
            )
        if k and not blend_keeps_shape(mission.nominal, relabelling(p.perms[k - 1], perm)):
            raise MissionError(
                f"plan segment {k}: the relabelling from {p.perms[k - 1].tolist()} to {list(perm)} is a reflection "
                "(or a half-turn about a horizontal axis): its blend collapses the shape and the drones' paths cross"
            )
        try:
            Formation.create(mission.nominal, p.leaders[k].tolist(), perm)
        except ValueError as exc:
            raise MissionError(f"plan segment {k}: {exc}") from None
    return p


def segment_formations(mission: Mission, plan: Plan) -> list[Formation]:
    """The formation (stress, follower map) of each segment, for reporting det(Omega_FF)."""
    return [
        Formation.create(mission.nominal, np.asarray(lead).tolist(), np.asarray(q).tolist())
        for lead, q in zip(plan.leaders, plan.perms)
    ]
