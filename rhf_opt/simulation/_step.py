"""One step of the rollout's closed loop (leaders, followers, the plant) with a hand-written
reverse-mode derivative.

The rollout's gradient is dominated by its loop run backwards: autodiff's transpose of the
step holds a reduction for every broadcast and norm it meets (36 small kernels a step). The
rule here is the same chain rule written once, with the saturations' closed-form derivatives
(:func:`rhf_opt.simulation.dynamics.saturate`) and the leader mixing transposed in place. The model is
exactly :mod:`rhf_opt.simulation.dynamics`': this module only arranges its derivative.

Arrays are batch-last as in the rollout loop (:mod:`rhf_opt.simulation`): states (n, d[, B]), follower weights and
transposed leader selections (n, n_l[, B]), the leader mask (n, 1[, B]); the gains and limits
(:class:`rhf_opt.mission.AgentParams`) are 0-d or broadcast against the states, and get
cotangents of their own shapes (unused ones are removed by the compiler).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import dynamics


def _outer(a, b):
    """sum_f a[i, f] b[l, f] (n, n_l[, B]) for a (n, F[, B]), b (n_l, F[, B])."""
    return jnp.sum(jnp.expand_dims(a, 1) * jnp.expand_dims(b, 0), axis=2)


def _limited(x, limit):
    """(x scaled by the smooth limit, its scale c, q = |x|^2 / limit^2, 1 + q^4) (dynamics._saturation)."""
    q, u, c = dynamics._saturation(x, limit, 1)
    return x * c, (x, c, q, u)


def _limited_vjp(saved, g, limit):
    """Cotangents of x and of the limit (per vector, (n, 1[, B])) of the smooth limit x c(q)."""
    x, c, q, u = saved
    xg = jnp.sum(x * g, axis=1, keepdims=True)
    k = c * q * q * q / u * xg
    return c * g - x * (k / (limit * limit)), k * q / limit


def _sum_to(x, like):
    """x summed over the axes along which ``like`` was broadcast to x's shape."""
    shape = jnp.shape(like)
    if x.shape == shape:
        return x
    lead = x.ndim - len(shape)
    x = jnp.sum(x, axis=tuple(range(lead))) if lead else x
    axes = tuple(i for i, s in enumerate(shape) if s == 1 and x.shape[i] != 1)
    return (jnp.sum(x, axis=axes, keepdims=True) if axes else x).astype(jnp.result_type(like))


class _Residuals(NamedTuple):
    """What the forward step keeps for its reverse rule."""

    p: object
    v: object
    drive: object
    wn: object
    select_t: object
    mask: object
    a_lead: object
    a_follow: object
    broadcast: object
    lead: object
    target: object
    offset: object
    err: object
    sat_lead: object
    sat_follow: object
    sat_speed: object
    sat_net: object
    dist: object
    g: object


def _forward(dt, p, v, drive, wn, select_t, mask, dist, g):
    d = p.shape[1]
    a_lead, sat_lead = _limited(drive - g.kp_leader * p - g.kv_leader * v, g.max_accel)
    broadcast = jnp.concatenate([p, v, a_lead], axis=1)
    lead, target = dynamics.leader_states_and_mix(wn, select_t, broadcast)
    tp, tv, ta = target[:, :d], target[:, d : 2 * d], target[:, 2 * d :]
    a_follow, sat_follow = _limited(g.kp_follower * (tp - p) + g.kv_follower * (tv - v) + ta, g.max_accel)
    a = mask * a_lead + (1.0 - mask) * a_follow
    if dist is not None:
        a = a + dist
    v_limited, sat_speed = _limited(v + a * dt, g.max_speed)
    net, sat_net = _limited((v_limited - v) / dt, g.max_accel)
    v1 = v + net * dt
    offset = p - tp
    err = dynamics.safe_norm(offset, axis=1)
    saved = _Residuals(p, v, drive, wn, select_t, mask, a_lead, a_follow, broadcast, lead, target, offset, err,
                       sat_lead, sat_follow, sat_speed, sat_net, dist, g)  # fmt: skip
    return (p + 0.5 * (v + v1) * dt, v1, net, err[:, 0]), saved


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def step(dt: float, p, v, drive, wn, select_t, mask, dist, g):
    """One step of the closed loop without events: leaders run the PD law on their reference
    drive (:func:`rhf_opt.simulation.dynamics.driven_command`), followers the follower law on the mix of
    the leaders' broadcasts (:func:`rhf_opt.simulation.dynamics.leader_mix`), the commands blended by the
    leader mask, plus the disturbance ``dist`` (or None), through the smooth plant
    (:func:`rhf_opt.simulation.dynamics.plant_step`).

    Returns (next positions, next velocities, the net acceleration over the step (n, d[, B]),
    the formation error |p_i - sum_l w_il p_l| at the step's start (n[, B]))."""
    return _forward(dt, p, v, drive, wn, select_t, mask, dist, g)[0]


def _step_bwd(dt, saved: _Residuals, cotangents):
    r, g = saved, saved.g
    d = r.p.shape[1]
    gp1, gv1, gnet, gerr = cotangents
    # p1 = p + (v + v1) dt / 2, v1 = v + net dt
    gv1 = gv1 + 0.5 * dt * gp1
    gp, gv = gp1, 0.5 * dt * gp1 + gv1
    gnet = gnet + dt * gv1
    # net = limit((v_limited - v) / dt, max_accel), v_limited = limit(v + a dt, max_speed)
    gdiff, gaccel = _limited_vjp(r.sat_net, gnet, g.max_accel)
    gv = gv - gdiff / dt
    gw, gspeed = _limited_vjp(r.sat_speed, gdiff / dt, g.max_speed)
    gv = gv + gw
    ga = dt * gw
    # a = mask a_lead + (1 - mask) a_follow (+ dist)
    gmask = jnp.sum(ga * (r.a_lead - r.a_follow), axis=1, keepdims=True)
    gu, gaccel_f = _limited_vjp(r.sat_follow, (1.0 - r.mask) * ga, g.max_accel)
    # the follower law on the target [tp, tv, ta], and the formation error |p - tp|
    ge = gerr[:, None] / r.err * r.offset
    gp = gp - g.kp_follower * gu + ge
    gv = gv - g.kv_follower * gu
    gtarget = jnp.concatenate([g.kp_follower * gu - ge, g.kv_follower * gu, gu], axis=1)
    # target = wn lead, lead = select_t^T broadcast
    glead = jnp.sum(jnp.expand_dims(r.wn, 2) * jnp.expand_dims(gtarget, 1), axis=0)
    gwn = _outer(gtarget, r.lead)
    gselect = _outer(r.broadcast, glead)
    gbroadcast = jnp.sum(jnp.expand_dims(r.select_t, 2) * glead[None], axis=1)
    gp = gp + gbroadcast[:, :d]
    gv = gv + gbroadcast[:, d : 2 * d]
    # a_lead = limit(drive - kp p - kv v, max_accel)
    gdrive, gaccel_l = _limited_vjp(r.sat_lead, r.mask * ga + gbroadcast[:, 2 * d :], g.max_accel)
    gp = gp - g.kp_leader * gdrive
    gv = gv - g.kv_leader * gdrive
    tp, tv = r.target[:, :d], r.target[:, d : 2 * d]
    gg = type(g)(
        kp_leader=_sum_to(-gdrive * r.p, g.kp_leader),
        kv_leader=_sum_to(-gdrive * r.v, g.kv_leader),
        kp_follower=_sum_to(gu * (tp - r.p), g.kp_follower),
        kv_follower=_sum_to(gu * (tv - r.v), g.kv_follower),
        max_speed=_sum_to(gspeed, g.max_speed),
        max_accel=_sum_to(gaccel + gaccel_f + gaccel_l, g.max_accel),
    )
    # the step's inputs may broadcast against the states (a batch of states, one plan)
    rows = (_sum_to(gdrive, r.drive), _sum_to(gwn, r.wn), _sum_to(gselect, r.select_t), _sum_to(gmask, r.mask))
    return (gp, gv, *rows, None if r.dist is None else _sum_to(ga, r.dist), gg)


step.defvjp(_forward, _step_bwd)
