"""A plan checked against its mission: shapes, times, symmetries, blends, leader sets."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..errors import MissionError
from ..geometry._affine import fit_affine
from ..geometry._formation import Formation
from ..geometry._topology import viable_role_permutations
from ..mission._mission import Mission
from ..mission._shape_checks import blend_issue, keyframe_issue
from ._plan import Plan, as_numpy


def rigid_turn(t: np.ndarray) -> bool:
    """Whether the symmetry's linear part ``t`` (d, d) is a rotation about the vertical (which a
    relabelling blend turns rigidly)."""
    vertical = t.shape[0] == 2 or (np.allclose(t[2], [0, 0, 1], atol=1e-9) and np.allclose(t[:2, 2], 0, atol=1e-9))
    return bool(vertical and np.allclose(t[:2, :2].T @ t[:2, :2], np.eye(2), atol=1e-9) and np.linalg.det(t) > 0)


def blend_keeps_shape(nominal: np.ndarray, perm) -> bool:
    """Whether the relabelling blend of this symmetry T stays a non-degenerate shape: rotations
    about the vertical turn rigidly (see :func:`rhf_opt.plan.relabel_transforms`); any other T is
    blended linearly, which must keep det((1 - s) T + s I) away from 0 (a reflection, or a half-turn about a horizontal
    axis, would collapse the shape and the agents' paths would cross)."""
    t, _, _ = fit_affine(nominal[list(perm)], nominal)
    d = t.shape[0]
    if rigid_turn(t):
        return True
    dets = [np.linalg.det((1 - s) * t + s * np.eye(d)) for s in np.linspace(0, 1, 21)]
    return bool(min(dets) > 0.1 * min(1.0, np.linalg.det(t)))


def relabelling(prev, new) -> list[int]:
    """The slot map of a switch: the slot ``prev[i]`` of agent i goes to ``new[i]``."""
    q = [0] * len(prev)
    for a, b in zip(prev, new):
        q[int(b)] = int(a)
    return q


def check_plan(mission: Mission, plan: Plan, *, limits: bool = True) -> Plan:
    """Check a plan against its mission; returns it as NumPy arrays or raises :class:`MissionError`
    (a ``TypeError`` for what is not a Plan).

    Every plan keeps the model's rules: shapes, finite and increasing times within the horizon,
    keyframes the formation can fly (:func:`rhf_opt.mission.keyframe_issue`, and within the
    mission's scale when it optimizes the shape), symmetries whose blend keeps the shape, viable
    leader sets. With ``limits`` (every plan a user gives) also the mission's own limits: at most
    ``reorganization.max`` switches, and each blend over before the next switch. Plans derived
    inside (a failure's extra switch, a batch's padding) are checked without them."""
    if not isinstance(plan, Plan):
        raise TypeError(f"plan: expected a Plan (see initial_plan, optimize or read_plan), got {type(plan).__name__}")
    p = as_numpy(plan)
    _check_shapes(mission, p)
    if limits and len(p.switch_times) > mission.max_reorganizations:
        raise MissionError(
            f"plan: {len(p.switch_times)} switches ({len(p.switch_times) + 1} segments), more than "
            f"reorganization.max = {mission.max_reorganizations}"
        )
    _check_times(mission, p, limits)
    _check_keyframes(mission, p)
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


def brief(values, most: int = 6) -> str:
    """A list for an error message: its first entries and how many there are in all."""
    items = np.asarray(values).ravel().tolist()
    return str(items) if len(items) <= most else f"[{', '.join(map(str, items[:most]))}, ... ({len(items)} in all)]"


def _check_shapes(mission: Mission, p: Plan) -> None:
    n, d, n_l = mission.n, mission.d, mission.n_leaders
    k = p.leaders.shape[0] if p.leaders.ndim == 2 else -1
    expected = {
        "waypoint_times": (len(mission.waypoints),),
        "shape_times": (len(p.shape_times),) if p.shape_times.ndim == 1 else (-1,),
        "shape_keys": (len(p.shape_times), d, d),
        "leaders": (k, n_l),
        "perms": (k, n),
        "switch_times": (k - 1,),
        "transitions": (k - 1,),
    }
    for name, shape in expected.items():
        if getattr(p, name).shape != shape:
            raise MissionError(f"plan.{name}: expected shape {shape}, got {getattr(p, name).shape}")
    if k < 1 or len(p.shape_times) < 1:
        raise MissionError("plan: needs at least one segment and one shape keyframe")


def _check_times(mission: Mission, p: Plan, limits: bool) -> None:
    for name in ("waypoint_times", "shape_times", "shape_keys", "switch_times", "transitions"):
        arr = getattr(p, name)
        if not np.all(np.isfinite(arr)):
            raise MissionError(f"plan.{name}: contains a non-finite value ({brief(arr)})")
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
    horizon = mission.horizon
    st, kt = p.switch_times, p.shape_times
    if len(st) and not (0 < st[0] and st[-1] < horizon):
        raise MissionError(f"plan.switch_times = {brief(st)}: must lie within (0, {horizon}) s, the horizon")
    # a plan that arrives late (a horizon violation, reported by the hard check) may hold its last
    # keyframe at its arrival: keyframes lie within the horizon or the route's time
    end = max(horizon, float(p.waypoint_times[-1]))
    if not (0 <= kt[0] and kt[-1] <= end):
        raise MissionError(
            f"plan.keyframes' times = {brief(kt)}: must lie within [0, {end:g}] s, the horizon or the arrival"
        )
    if not limits:
        return
    gaps = np.diff(p.switch_times)
    early = np.flatnonzero(gaps < p.transitions[:-1] - 1e-9)
    if early.size:
        k = int(early[0])
        raise MissionError(
            f"plan segment {k + 2}: switch at {p.switch_times[k + 1]:.4g} s, {gaps[k]:.4g} s after the previous one, "
            f"whose blend lasts {p.transitions[k]:.4g} s: a switch must wait for the blend before it"
        )


def _check_keyframes(mission: Mission, p: Plan) -> None:
    lo, hi = mission.scale
    for k, a in enumerate(p.shape_keys):
        issue = keyframe_issue(a)
        if issue:
            raise MissionError(f"plan.keyframes[{k}]: A = {np.round(a, 6).tolist()} {issue}")
        if k:
            issue = blend_issue(p.shape_keys[k - 1], a)
            if issue:
                raise MissionError(f"plan.keyframes[{k - 1}] to [{k}]: {issue}")
        if mission.optimize_shape:
            sv = np.linalg.svd(a, compute_uv=False)
            if np.linalg.det(a) <= 0 or sv.min() < lo - 1e-6 or sv.max() > hi + 1e-6:
                raise MissionError(
                    f"plan.keyframes[{k}]: singular values {np.round(sv, 4).tolist()} outside maneuver.scale = "
                    f"[{lo}, {hi}] (the mission lets the shape change only within it)"
                )


def segment_formations(mission: Mission, plan: Plan) -> list[Formation]:
    """The formation (stress, follower map) of each segment, for reporting det(Omega_FF)."""
    return [
        Formation.create(mission.nominal, np.asarray(lead).tolist(), np.asarray(q).tolist())
        for lead, q in zip(plan.leaders, plan.perms)
    ]


def as_plan(value, mission, name: str = "plan"):
    """A :class:`rhf_opt.Plan` checked against ``mission``, from a Plan or a plan.json's content (a
    dict); anything else is a ``TypeError`` naming the argument (read a file with
    :func:`rhf_opt.interop.read_plan`)."""
    if isinstance(value, Mapping):
        value = Plan.from_dict(dict(value), mission.transition)
    if not isinstance(value, Plan):
        raise TypeError(
            f"{name}: expected a Plan or a plan.json's content (rhf_opt.interop.read_plan reads a file), "
            f"got {type(value).__name__}"
        )
    return check_plan(mission, value)
