"""Plans: the reorganization schedule and the maneuver's decision variables, as a pytree.

A plan has K segments. Segment k has a leader set ``leaders[k]`` (agents) and a role assignment
``perms[k]`` (agent i holds slot ``perms[k][i]``); it starts at ``switch_times[k-1]`` (segment 0
at t = 0) and its relabelling is blended over ``transitions[k-1]`` seconds (see
maneuver.relabel_transforms). The maneuver is the route timing ``waypoint_times`` (arrival at
each waypoint, the first is 0) and the shape keyframes ``shape_keys`` at ``shape_times``. Every
leaf is an array, the discrete ones integer arrays, so plans can be stacked and ``vmap``-ed.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from .affine import fit_affine
from .errors import MissionError
from .formation import Formation
from .mission import Mission, cruise_durations
from .topology import greedy_leaders, viable_role_permutations


@dataclasses.dataclass(frozen=True)
class Plan:
    waypoint_times: np.ndarray  # (W,), increasing, [0] = 0
    shape_times: np.ndarray  # (Q,), increasing
    shape_keys: np.ndarray  # (Q, d, d): S (heading maneuver) or A (free maneuver)
    switch_times: np.ndarray  # (K-1,), increasing
    transitions: np.ndarray  # (K-1,) > 0: seconds over which each relabelling is blended
    leaders: np.ndarray  # (K, n_l) int, each row ascending
    perms: np.ndarray  # (K, n) int

    @property
    def n_segments(self) -> int:
        return self.leaders.shape[-2]

    def to_dict(self) -> dict:
        """JSON-ready description: segments with leaders, permutations and start times."""
        starts = [0.0, *np.asarray(self.switch_times).tolist()]
        blends = [None, *np.asarray(self.transitions).tolist()]
        return {
            "waypoint_times": np.asarray(self.waypoint_times).tolist(),
            "keyframes": [
                {"t": float(t), "A": np.asarray(a).tolist()} for t, a in zip(self.shape_times, self.shape_keys)
            ],
            "segments": [
                {"start_time": float(s), "leaders": [int(i) for i in l], "permutation": [int(i) for i in p],
                 **({} if b is None else {"transition": float(b)})}
                for s, b, l, p in zip(starts, blends, np.asarray(self.leaders), np.asarray(self.perms))
            ],
        }

    @classmethod
    def from_dict(cls, data: dict, transition: float | None = None) -> "Plan":
        """Inverse of :meth:`to_dict`. A segment without a ``"transition"`` (plans written before
        it was a decision variable) takes ``transition``, the mission's default."""
        try:
            segs = data["segments"]
            for k, seg in enumerate(segs):
                for key in ("leaders", "permutation"):
                    for j, v in enumerate(seg[key]):
                        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**31:
                            raise MissionError(f"plan: segments[{k}].{key}[{j}] = {v!r} is not an agent index")
            blends = [s.get("transition", transition) for s in segs[1:]]
            if any(b is None for b in blends):
                raise ValueError("a segment has no 'transition' and no default was given")
            return cls(
                np.asarray(data["waypoint_times"], dtype=np.float64),
                np.asarray([k["t"] for k in data["keyframes"]], dtype=np.float64),
                np.asarray([k["A"] for k in data["keyframes"]], dtype=np.float64),
                np.asarray([s["start_time"] for s in segs[1:]], dtype=np.float64),
                np.asarray(blends, dtype=np.float64),
                np.asarray([s["leaders"] for s in segs], dtype=np.int32),
                np.asarray([s["permutation"] for s in segs], dtype=np.int32),
            )
        except MissionError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise MissionError(f"plan: malformed plan data ({exc!r}); expected the layout written by plan.json") from None


jax.tree_util.register_dataclass(
    Plan,
    data_fields=["waypoint_times", "shape_times", "shape_keys", "switch_times", "transitions", "leaders", "perms"],
    meta_fields=[],
)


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
    return Plan(wt, st, keys, switch, np.full(len(switch), mission.transition), leaders, perms)


def blend_keeps_shape(nominal: np.ndarray, perm) -> bool:
    """Whether the relabelling blend of this symmetry T stays a non-degenerate shape: rotations
    about the vertical turn rigidly (maneuver._blend); any other T is blended linearly, which
    must keep det((1 - s) T + s I) away from 0 (a reflection, or a half-turn about a horizontal
    axis, would collapse the shape and the agents' paths would cross)."""
    t, _, _ = fit_affine(nominal[list(perm)], nominal)
    d = t.shape[0]
    vertical = d == 2 or (np.allclose(t[2], [0, 0, 1], atol=1e-9) and np.allclose(t[:2, 2], 0, atol=1e-9))
    if vertical and np.allclose(t[:2, :2].T @ t[:2, :2], np.eye(2), atol=1e-9) and np.linalg.det(t) > 0:
        return True
    dets = [np.linalg.det((1 - s) * t + s * np.eye(d)) for s in np.linspace(0, 1, 21)]
    return bool(min(dets) > 0.1 * min(1.0, np.linalg.det(t)))


def _relabelling(prev, new) -> list[int]:
    """The slot map of a switch: the slot ``prev[i]`` of agent i goes to ``new[i]``."""
    q = [0] * len(prev)
    for a, b in zip(prev, new):
        q[int(b)] = int(a)
    return q


def validate_plan(mission: Mission, plan: Plan) -> Plan:
    """Check a plan against its mission; returns it as NumPy arrays or raises :class:`MissionError`."""
    n, d, n_l = mission.n, mission.d, mission.n_leaders
    if not isinstance(plan, Plan):
        raise MissionError(f"plan: expected a Plan (see initial_plan, optimize or read_plan), got {type(plan).__name__}")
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
            raise MissionError(f"plan.{name}: must increase strictly, but entry {k + 1} = {arr[k + 1]} follows {arr[k]}")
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
        if k and not blend_keeps_shape(mission.nominal, _relabelling(p.perms[k - 1], perm)):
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
    return [Formation.create(mission.nominal, np.asarray(l).tolist(), np.asarray(q).tolist())
            for l, q in zip(plan.leaders, plan.perms)]
