"""Plans: the reorganization schedule and the maneuver's decision variables, as a pytree.

A plan has K segments. Segment k has a leader set ``leaders[k]`` (agents) and a role assignment
``perms[k]`` (agent i holds slot ``perms[k][i]``); it starts at ``switch_times[k-1]`` (segment 0
at t = 0) and its relabelling is blended over ``transitions[k-1]`` seconds (see
:func:`rhf_opt.plan.relabel_transforms`). The maneuver is the route timing ``waypoint_times`` (arrival at
each waypoint, the first is 0) and the shape keyframes ``shape_keys`` at ``shape_times``. Every
leaf is an array, the discrete ones integer arrays, so plans can be stacked and ``vmap``-ed.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import MissionError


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
                {
                    "start_time": float(s),
                    "leaders": [int(i) for i in lead],
                    "permutation": [int(i) for i in p],
                    **({} if b is None else {"transition": float(b)}),
                }
                for s, b, lead, p in zip(starts, blends, np.asarray(self.leaders), np.asarray(self.perms))
            ],
        }

    @classmethod
    def from_dict(cls, data: dict, transition: float | None = None) -> Plan:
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
            raise MissionError(
                f"plan: malformed plan data ({exc!r}); expected the layout written by plan.json"
            ) from None


jax.tree_util.register_dataclass(
    Plan,
    data_fields=["waypoint_times", "shape_times", "shape_keys", "switch_times", "transitions", "leaders", "perms"],
    meta_fields=[],
)


def segment_at(switch_times, t):
    """The plan segment in force at time(s) t: how many switch times are <= t (an int for a
    Python number, else an integer array of t's shape)."""
    xp = jnp if isinstance(switch_times, jax.Array) or isinstance(t, jax.Array) else np
    count = (xp.asarray(t)[..., None] >= switch_times).sum(-1)
    return int(count) if np.ndim(t) == 0 and xp is np else count


def capped_blends(switch_times, transitions):
    """The blend times, each shortened to end by the next switch (a switch waits for the blend
    before it); NumPy or JAX (traceable)."""
    xp = jnp if isinstance(switch_times, jax.Array) or isinstance(transitions, jax.Array) else np
    st = xp.asarray(switch_times)
    room = xp.concatenate([st[1:] - st[:-1], xp.full((1,), xp.inf, st.dtype)]) if st.shape[0] else st
    return xp.minimum(xp.asarray(transitions), room)


def as_arrays(plan: Plan, dtype=None) -> Plan:
    """The plan's leaves as JAX arrays: times and keyframes in ``dtype`` (default JAX's default
    float), leaders and permutations int32 (what a compiled rollout takes)."""
    dtype = dtype or jnp.result_type(float)
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    i = lambda x: jnp.asarray(x, jnp.int32)  # noqa: E731
    return Plan(
        f(plan.waypoint_times),
        f(plan.shape_times),
        f(plan.shape_keys),
        f(plan.switch_times),
        f(plan.transitions),
        i(plan.leaders),
        i(plan.perms),
    )


def as_numpy(plan: Plan) -> Plan:
    """The plan's leaves as NumPy arrays (a traced or device plan brought home)."""
    return jax.tree_util.tree_map(np.asarray, plan)


def with_noop_switches(plan: Plan, times, transition: float) -> Plan:
    """``plan`` with a switch at each of ``times`` that changes nothing: the segment in force
    there is repeated (same leaders, same roles), its copy blended over ``transition`` seconds.

    Plans of one batch (or one compilation) need as many segments: shorter ones are padded with
    such switches, e.g. after the horizon (they never act) or at a failure's detection time (the
    survivors' reorganization then replaces the copy). A switch inside a blend re-times that
    blend, so it is a no-op only where no blend is running."""
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    st = np.asarray(plan.switch_times, dtype=np.float64)
    tr = np.asarray(plan.transitions, dtype=np.float64)
    leaders, perms = np.asarray(plan.leaders), np.asarray(plan.perms)
    for t in times:
        seg = int(np.sum(st <= t))  # the segment in force at t (segment_at)
        st, tr = np.insert(st, seg, t), np.insert(tr, seg, transition)
        leaders = np.insert(leaders, seg + 1, leaders[seg], axis=0)
        perms = np.insert(perms, seg + 1, perms[seg], axis=0)
    return dataclasses.replace(
        plan, switch_times=st, transitions=tr, leaders=leaders.astype(np.int32), perms=perms.astype(np.int32)
    )
