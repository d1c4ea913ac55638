"""What every agent is asked to do, as functions of time on the rollout's grid: the reference
positions of the affine maneuver with its reorganizations (docs/design.md sections 3-4), the roles of
each segment (follower weights, leader selection, leader mask) and how they blend at a switch.

Depends on the plan only, never on simulated states: the rollout, the heuristic plan and the
closed loop read them from here.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._persistent_jit import persistent_jit
from .._xla import computed_once
from ..geometry._stress import barycentric_weights
from ..mission._mission import Mission
from ..mission._scene import Config, Scene, config, scene
from . import _maneuver as maneuver
from ._check import check_plan
from ._plan import Plan, as_arrays, segment_at


def role_maps(nominal, leaders, perms):
    """Per segment: ``Wn`` (K, n, n_l) with ``target_i = Wn[i] @ p_leaders`` and the leader mask (K, n).

    Follower rows are the minimum-norm barycentric coordinates of the agent's slot with respect to
    the leaders' slots (:func:`rhf_opt.geometry.barycentric_weights`: the directed power-centric
    stress's, Omega_FF = I); leader rows select the
    leader itself. Traceable, so candidate leader sets can be ``vmap``-ed.
    """

    def one(lead, perm):
        r = nominal[perm]
        w = barycentric_weights(r[lead], r)  # (n, n_l)
        mask = jnp.zeros(r.shape[0], r.dtype).at[lead].set(1.0)
        own = (jnp.arange(r.shape[0])[:, None] == lead[None, :]).astype(r.dtype)
        return jnp.where(mask[:, None] > 0, own, w), mask

    return jax.vmap(one)(leaders, perms)


def _heading(t, plan: Plan, waypoints):
    """The unit heading (T, 2) on the grid and (K-1, 2) at the switch times, from one route
    evaluation: the look-ahead route at clip(t, lo, hi) is the route itself between lo and hi
    and its values at lo or hi outside (see :func:`rhf_opt.plan.heading`)."""
    wt, ahead = plan.waypoint_times, maneuver.HEADING_LOOKAHEAD
    lo, hi = wt[0] + ahead, wt[-1] - ahead
    st = plan.switch_times
    times = jnp.concatenate([t, st, jnp.clip(st, lo, hi), jnp.stack([lo, hi])])
    _, db = maneuver.route(times, wt, waypoints, maneuver.HEADING_CORNER, apex=False)
    T, s = t.shape[0], st.shape[0]
    grid, at_switch, switch_ahead, (db_lo, db_hi) = db[:T], db[T : T + s], db[T + s : T + 2 * s], db[T + 2 * s :]
    grid_ahead = jnp.where((t < lo)[:, None], db_lo, jnp.where((t > hi)[:, None], db_hi, grid))
    return maneuver.heading(grid, grid_ahead), maneuver.heading(at_switch, switch_ahead)


def reference_positions(cfg: Config, sc: Scene, plan: Plan):
    """On the grid t (T,): every agent's reference position (T, n, d), the active segment (T,),
    the heading (T, 2) and the shape part S(t) (T, d, d)."""
    t = jnp.arange(cfg.steps + 1, dtype=sc.nominal.dtype) * cfg.dt
    # the route, the heading, the relabelling transforms and p_ref are each read by several
    # consumers (and p_ref by the derivative stencils): computed once (see rhf_opt._xla)
    b = computed_once(maneuver.route(t, plan.waypoint_times, sc.waypoints)[0])
    u, u_switch = _heading(t, plan, sc.waypoints)
    u = computed_once(u)
    shape = maneuver.shape_part(t, plan.shape_times, plan.shape_keys)
    a = _bmm(maneuver.rotation(u, cfg.d), shape) if cfg.maneuver == "heading" else shape
    seg = segment_at(plan.switch_times, t)
    mk, vk = maneuver.relabel_transforms(
        t,
        seg,
        plan.switch_times,
        sc.nominal,
        plan.perms,
        plan.transitions,
        (u, u_switch) if cfg.maneuver == "heading" else None,
    )
    mk, vk = computed_once(mk), computed_once(vk)
    slots = sc.nominal[plan.perms][seg]  # (T, n, d)
    # p_ref = A (M r + m) + b as broadcast-and-sums: on CPU far cheaper than T tiny batched dots
    c = _bmm(a, mk)
    offset = jnp.sum(a * vk[:, None, :], -1) + b
    p_ref = computed_once(jnp.sum(c[:, None, :, :] * slots[:, :, None, :], -1) + offset[:, None, :])
    return t, p_ref, seg, u, shape


def _bmm(x, y):
    """Batched (T, d, d) @ (T, d, d) as a broadcast-and-sum."""
    return jnp.sum(x[:, :, :, None] * y[:, None, :, :], axis=2)


def derivative(x, dt):
    """Central differences on the grid, one-sided at the ends (same length as x)."""
    inner = (x[2:] - x[:-2]) / (2 * dt)
    return jnp.concatenate([(x[1:2] - x[:1]) / dt, inner, (x[-1:] - x[-2:-1]) / dt])


class References(NamedTuple):
    """Everything about one plan that does not depend on the simulated states."""

    t: jax.Array  # (T,)
    p_ref: jax.Array  # (T, n, d)
    v_ref: jax.Array  # (T, n, d)
    a_ref: jax.Array  # (T, n, d)
    seg: jax.Array  # (T,) int
    heading: jax.Array  # (T, 2)
    shape: jax.Array  # (T, d, d)
    wn: jax.Array  # (K, n, n_l)
    masks: jax.Array  # (K, n)
    select_t: jax.Array  # (K, n, n_l)
    weights: jax.Array  # (T, K): weight of each segment's roles (one-hot for hard switches)


def segment_weights(t, switch_times, k_count: int, smoothing=None):
    """(T, K) role weights: the active segment (hard) or logistic blends of width ``smoothing``."""
    if smoothing is None:
        return jax.nn.one_hot(segment_at(switch_times, t), k_count, dtype=t.dtype)
    inf = jnp.full((1,), jnp.inf, t.dtype)
    edges = jnp.concatenate([-inf, switch_times, inf])
    sig = jax.nn.sigmoid((t[:, None] - edges[None, :]) / smoothing)
    return sig[:, :-1] - sig[:, 1:]


def references(cfg: Config, sc: Scene, plan: Plan, smoothing=None) -> References:
    """References and role maps of a plan (vectorized over time; ``vmap`` it over plans)."""
    t, p_ref, seg, u, shape = reference_positions(cfg, sc, plan)
    v_ref = computed_once(derivative(p_ref, cfg.dt))
    wn, masks = role_maps(sc.nominal, plan.leaders, plan.perms)
    select_t = jnp.swapaxes(jax.nn.one_hot(plan.leaders, cfg.n, dtype=p_ref.dtype), -1, -2)
    weights = computed_once(segment_weights(t, plan.switch_times, plan.leaders.shape[-2], smoothing))
    return References(t, p_ref, v_ref, derivative(v_ref, cfg.dt), seg, u, shape, wn, masks, select_t, weights)


_references = persistent_jit(references, static_argnames="cfg")


def plan_references(mission: Mission, plan: Plan) -> References:
    """The plan's references and roles on the mission's grid, as NumPy arrays (validated first):
    what the closed loop and the heuristic read without a rollout."""
    plan = check_plan(mission, plan, limits=False)
    sc = scene(mission)
    out = _references(config(mission), sc, as_arrays(plan, sc.nominal.dtype))
    return References(*(np.asarray(x) for x in out))


@functools.partial(persistent_jit, static_argnames="cfg")
def _start(cfg: Config, sc: Scene, plan: Plan):
    return reference_positions(cfg._replace(steps=0), sc, plan)[1][0]


def planned_start(mission: Mission, plan: Plan) -> np.ndarray:
    """Every agent's reference position at t = 0 (n, d), without a rollout."""
    plan = check_plan(mission, plan, limits=False)
    sc = scene(mission)
    return np.asarray(_start(config(mission), sc, as_arrays(plan, sc.nominal.dtype)))
