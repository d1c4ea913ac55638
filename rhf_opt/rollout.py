"""Jit-compiled formation rollouts (``lax.scan``) with hard or smoothed reorganizations.

Agents are double integrators with smooth speed and acceleration limits. Leaders track their
references with PD feedback plus the reference's feed-forward acceleration. Followers run the
double-integrator follower law (Zhao 2018 eq. 25) on the current power-centric topology, from the
leaders' *simulated* states: with the normalized directed stress (weights summing to one)

    a_i = kp (sum_j w_ij p_j - p_i) + kv (sum_j w_ij v_j - v_i) + sum_j w_ij a_j.

At a switch time the leader set, roles and topology change; the maneuver is re-expressed
(maneuver.relabel_transforms) so that no reference jumps. With ``switch_smoothing = tau`` the
roles blend through logistic weights of width tau seconds, so gradients reach the switch times;
``None`` gives hard switches (used for every reported result).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import maneuver
from .environment import Environment
from .errors import MissionError
from .mission import Mission
from .plan import Plan, validate_plan

#: Exponent of the smooth saturation x / (1 + (|x|/max)^p)^(1/p): 0.03% off at half the limit.
SATURATION_POWER = 8


class Config(NamedTuple):
    """The static (hashable) part of a mission that shapes the compiled rollout."""

    n: int
    d: int
    steps: int
    dt: float
    kp_leader: float
    kv_leader: float
    kp_follower: float
    kv_follower: float
    max_speed: float
    max_accel: float
    maneuver: str
    transition: float
    unroll: int = 8


@dataclasses.dataclass(frozen=True)
class Scene:
    """The array part of a mission (a pytree; batch it to vary the shape scale or the forest)."""

    nominal: jax.Array  # (n, d)
    waypoints: jax.Array  # (W, d)
    environment: Environment


jax.tree_util.register_dataclass(Scene, data_fields=["nominal", "waypoints", "environment"], meta_fields=[])


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A rollout on the grid t = 0, dt, ..., steps*dt (T = steps + 1 samples)."""

    t: jax.Array  # (T,)
    positions: jax.Array  # (T, n, d)
    velocities: jax.Array  # (T, n, d)
    accelerations: jax.Array  # (T, n, d); the last sample repeats the one before
    references: jax.Array  # (T, n, d)
    reference_velocities: jax.Array  # (T, n, d)
    leader_mask: jax.Array  # (T, n): 1 for a leader (hard roles of the active segment)
    slots: jax.Array  # (T, n) int: slot held by each agent
    segment: jax.Array  # (T,) int: active segment
    heading: jax.Array  # (T, 2): unit horizontal direction of travel
    shape: jax.Array  # (T, d, d): the plan's shape part S(t) (or A(t) for free maneuvers)
    formation_error: jax.Array  # (T, n): |p_i - sum_j w_ij p_j| (0 for leaders)


jax.tree_util.register_dataclass(
    Trajectory, data_fields=[f.name for f in dataclasses.fields(Trajectory)], meta_fields=[]
)


def config(mission: Mission, unroll: int = 8) -> Config:
    g, v = mission.gains, mission.vehicle
    return Config(
        mission.n, mission.d, mission.steps, mission.dt, g.kp_leader, g.kv_leader, g.kp_follower,
        g.kv_follower, v.max_speed, v.max_accel, mission.maneuver, mission.transition, unroll,
    )


def scene(mission: Mission, dtype=None) -> Scene:
    dtype = dtype or jnp.result_type(float)
    cast = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return Scene(cast(mission.nominal), cast(mission.waypoints), jax.tree_util.tree_map(cast, mission.environment))


def _safe_norm(x):
    return jnp.sqrt(jnp.sum(x * x, -1, keepdims=True) + 1e-12)


def saturate(x, limit):
    """Smooth norm limit: identity well below ``limit``, tends to ``limit`` above it."""
    ratio = _safe_norm(x) / limit
    return x / (1.0 + ratio**SATURATION_POWER) ** (1.0 / SATURATION_POWER)


def role_maps(nominal, leaders, perms):
    """Per segment: ``Wn`` (K, n, n_l) with ``target_i = Wn[i] @ p_leaders`` and the leader mask (K, n).

    Follower rows are the minimum-norm barycentric coordinates of the agent's slot with respect to
    the leaders' slots (the directed power-centric stress, Omega_FF = I); leader rows select the
    leader itself. Traceable, so candidate leader sets can be ``vmap``-ed.
    """

    def one(lead, perm):
        r = nominal[perm]
        pbar = jnp.concatenate([r, jnp.ones((r.shape[0], 1), r.dtype)], -1)
        w = pbar @ jnp.linalg.pinv(pbar[lead])  # (n, n_l)
        mask = jnp.zeros(r.shape[0], r.dtype).at[lead].set(1.0)
        own = (jnp.arange(r.shape[0])[:, None] == lead[None, :]).astype(r.dtype)
        return jnp.where(mask[:, None] > 0, own, w), mask

    return jax.vmap(one)(leaders, perms)


def references(cfg: Config, sc: Scene, plan: Plan):
    """Reference positions (T, n, d) of every agent, plus what the objective needs about them."""
    t = jnp.arange(cfg.steps + 1, dtype=sc.nominal.dtype) * cfg.dt
    b, db = maneuver.route(t, plan.waypoint_times, sc.waypoints)
    wt, ahead = plan.waypoint_times, maneuver.HEADING_LOOKAHEAD
    _, db_ahead = maneuver.route(jnp.clip(t, wt[0] + ahead, wt[-1] - ahead), wt, sc.waypoints)
    u = maneuver.heading(db, db_ahead)
    shape = maneuver.shape_part(t, plan.shape_times, plan.shape_keys)
    a = maneuver.rotation(u, cfg.d) @ shape if cfg.maneuver == "heading" else shape
    mk, vk = maneuver.relabel_transforms(t, plan.switch_times, sc.nominal, plan.perms, cfg.transition)
    seg = jnp.searchsorted(plan.switch_times, t, side="right")
    idx = jnp.arange(t.shape[0])
    slots = sc.nominal[plan.perms][seg]  # (T, n, d)
    inner = jnp.einsum("tij,tnj->tni", mk[seg, idx], slots) + vk[seg, idx][:, None, :]
    p_ref = jnp.einsum("tij,tnj->tni", a, inner) + b[:, None, :]
    return t, p_ref, seg, u, shape


def _derivative(x, dt):
    """Central differences on the grid, one-sided at the ends (same length as x)."""
    inner = (x[2:] - x[:-2]) / (2 * dt)
    return jnp.concatenate([(x[1:2] - x[:1]) / dt, inner, (x[-1:] - x[-2:-1]) / dt])


def _accelerations(cfg: Config, p, v, pr, vr, ar, wn, lead, mask):
    """Commanded accelerations (n, d) of all agents under one segment's roles."""
    a_lead = saturate(ar + cfg.kp_leader * (pr - p) + cfg.kv_leader * (vr - v), cfg.max_accel)
    pl, vl, al = p[lead], v[lead], a_lead[lead]
    a_fol = cfg.kp_follower * (wn @ pl - p) + cfg.kv_follower * (wn @ vl - v) + wn @ al
    return jnp.where(mask[:, None] > 0, a_lead, saturate(a_fol, cfg.max_accel))


def simulate(cfg: Config, sc: Scene, plan: Plan, smoothing=None, initial_error=None, disturbance=None) -> Trajectory:
    """The rollout as a pure function (trace it under ``jit``/``vmap``/``grad``).

    Args:
        cfg: static configuration (:func:`config`).
        sc: mission arrays (:func:`scene`).
        plan: the plan (validated).
        smoothing: ``None`` for hard switches, else the logistic width (seconds) of role blending.
        initial_error: (n, d) offset of the initial positions from the references.
        disturbance: (steps, n, d) acceleration disturbance (wind gusts).
    """
    t, p_ref, seg, u, shape = references(cfg, sc, plan)
    v_ref = _derivative(p_ref, cfg.dt)
    a_ref = _derivative(v_ref, cfg.dt)
    wn, masks = role_maps(sc.nominal, plan.leaders, plan.perms)
    dtype = sc.nominal.dtype
    if disturbance is None:
        disturbance = jnp.zeros((cfg.steps, cfg.n, cfg.d), dtype)
    steps_t = t[:-1]
    if smoothing is None:
        weights = jax.nn.one_hot(seg[:-1], plan.leaders.shape[0], dtype=dtype)
    else:
        edges = jnp.concatenate([jnp.array([-jnp.inf], dtype), plan.switch_times, jnp.array([jnp.inf], dtype)])
        sig = jax.nn.sigmoid((steps_t[:, None] - edges[None, :]) / smoothing)
        weights = sig[:, :-1] - sig[:, 1:]

    def body(state, xs):
        p, v = state
        pr, vr, ar, w_seg, k, dist = xs
        if smoothing is None:
            a = _accelerations(cfg, p, v, pr, vr, ar, wn[k], plan.leaders[k], masks[k])
        else:
            each = jax.vmap(lambda wk, lk, mk: _accelerations(cfg, p, v, pr, vr, ar, wk, lk, mk))(wn, plan.leaders, masks)
            a = jnp.tensordot(w_seg, each, 1)
        v1 = saturate(v + (a + dist) * cfg.dt, cfg.max_speed)
        p1 = p + 0.5 * (v + v1) * cfg.dt
        return (p1, v1), (p1, v1, (v1 - v) / cfg.dt)

    p0 = p_ref[0] if initial_error is None else p_ref[0] + initial_error
    v0 = jnp.zeros_like(p0)
    xs = (p_ref[:-1], v_ref[:-1], a_ref[:-1], weights, seg[:-1], disturbance)
    _, (ps, vs, accs) = jax.lax.scan(body, (p0, v0), xs, unroll=cfg.unroll)
    pos = jnp.concatenate([p0[None], ps])
    vel = jnp.concatenate([v0[None], vs])
    acc = jnp.concatenate([accs, accs[-1:]])
    wn_t, mask_t = wn[seg], masks[seg]
    lead_pos = jnp.take_along_axis(pos, plan.leaders[seg][:, :, None], axis=1)
    ferr = jnp.linalg.norm(pos - jnp.einsum("tnl,tld->tnd", wn_t, lead_pos), axis=-1)
    return Trajectory(t, pos, vel, acc, p_ref, v_ref, mask_t, plan.perms[seg], seg, u, shape, ferr)


@functools.partial(jax.jit, static_argnames=("cfg", "soft"))
def _simulate_jit(cfg, sc, plan, smoothing, initial_error, disturbance, soft):
    return simulate(cfg, sc, plan, smoothing if soft else None, initial_error, disturbance)


def as_device_plan(plan: Plan, dtype=None) -> Plan:
    dtype = dtype or jnp.result_type(float)
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    i = lambda x: jnp.asarray(x, jnp.int32)  # noqa: E731
    return Plan(f(plan.waypoint_times), f(plan.shape_times), f(plan.shape_keys), f(plan.switch_times),
                i(plan.leaders), i(plan.perms))


def rollout(mission: Mission, plan: Plan, *, switch_smoothing: float | None = None,
            initial_error=None, disturbance=None) -> Trajectory:
    """Roll ``plan`` out on ``mission`` (validated first); jit-compiled, cached per mission shape.

    ``switch_smoothing``: ``None`` (hard switches) or the logistic width in seconds of the role
    blending around each switch time (e.g. 0.1), which makes the result differentiable in the
    switch times. Returns a :class:`Trajectory` of JAX arrays.
    """
    plan = validate_plan(mission, plan)
    if switch_smoothing is not None and not (np.isfinite(switch_smoothing) and switch_smoothing > 0):
        raise MissionError(f"switch_smoothing = {switch_smoothing!r} must be None or a positive number of seconds")
    cfg, sc = config(mission), scene(mission)
    dtype = sc.nominal.dtype
    ie = None if initial_error is None else _checked(initial_error, (mission.n, mission.d), "initial_error", dtype)
    dist = None if disturbance is None else _checked(disturbance, (mission.steps, mission.n, mission.d), "disturbance", dtype)
    smoothing = jnp.asarray(1.0 if switch_smoothing is None else switch_smoothing, dtype)
    return _simulate_jit(cfg, sc, as_device_plan(plan, dtype), smoothing, ie, dist, switch_smoothing is not None)


def _checked(x, shape, name, dtype):
    a = np.asarray(x, dtype=np.float64)
    if a.shape != shape:
        raise MissionError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise MissionError(f"{name}: contains non-finite values")
    return jnp.asarray(a, dtype)
