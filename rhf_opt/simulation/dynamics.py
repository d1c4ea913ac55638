"""The agent model, written once: the plant with its vehicle limits, the leader's PD law, the
follower law, what a follower hears of its leaders, and a failed agent's braking.

The JAX rollout calls these inside its scan (batch-last arrays, (n, d[, B])), with the smooth
(differentiable) limits; the closed loop (:func:`rhf_opt.flight.simulate`) calls the same step, leader
law and braking on NumPy arrays with the vehicle's hard limits (``flown``), so a plan is flown on
the model it was optimized on, its limits made exact, and only the controller differs. The plant, the two control laws,
braking and dead reckoning work on NumPy or JAX arrays (NumPy in, NumPy out); the mixing and
hearing of leader states are JAX (the scan's).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np


def _is_jax(x) -> bool:
    return isinstance(x, jax.Array)


def safe_norm(x, axis: int = -1):
    """|x| along ``axis`` (kept), with a floor that keeps its gradient finite at 0."""
    xp = jnp if _is_jax(x) else np
    return xp.sqrt((x * x).sum(axis, keepdims=True) + 1e-12)


def saturate(x, limit, axis: int = -1):
    """Smooth norm limit x / (1 + (|x|/limit)^8)^(1/8) of the vectors along ``axis``: identity
    well below ``limit``, tends to ``limit`` above it. Written with squares and square roots (no
    fractional power: this runs in the scan body)."""
    if _is_jax(x):
        return _saturate(axis, x, limit)
    q = (x * x).sum(axis, keepdims=True) / (limit * limit)
    q = q * q
    return x / np.sqrt(np.sqrt(np.sqrt(1.0 + q * q)))


def _saturation(x, limit, axis: int):
    """(q, 1 + q^4, the scale (1 + q^4)^(-1/8)) with q = |x|^2 / limit^2."""
    q = (x * x).sum(axis, keepdims=True) / (limit * limit)
    u = 1.0 + (q * q) * (q * q)
    return q, u, jax.lax.rsqrt(jnp.sqrt(jnp.sqrt(u)))


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _saturate(axis, x, limit):
    return x * _saturation(x, limit, axis)[2]


@_saturate.defjvp
def _saturate_jvp(axis, primals, tangents):
    # the derivative in closed form, dc/dq = -c q^3 / (2 (1 + q^4)): autodiff's chain through
    # the three roots made six small kernels per limit in the loop's backward pass
    x, limit = primals
    dx, dlimit = tangents
    q, u, c = _saturation(x, limit, axis)
    dq = 2.0 * ((x * dx).sum(axis, keepdims=True) / (limit * limit) - q * dlimit / limit)
    return x * c, c * dx - x * (0.5 * c * q * q * q / u * dq)


def clip_norm(x, limit, axis: int = -1):
    """Hard norm limit: scale the vectors along ``axis`` down to norm ``limit`` where they exceed it."""
    xp = jnp if _is_jax(x) else np
    norm = xp.sqrt((x * x).sum(axis, keepdims=True))
    return x * xp.minimum(1.0, limit / xp.maximum(norm, 1e-12))


def plant_velocity(v, a, dt: float, max_speed: float, max_accel: float):
    """The next velocity (n, d[, B]) of the differentiable plant (the rollout's) under both
    vehicle limits, smooth: the speed limit, then the net change of velocity limited to
    max_accel. Saturating the speed alone would act as a drag on top of the commanded
    acceleration (braking harder than the vehicle can near its top speed). The smooth limit
    still discounts every speed a little (4% per step at 90% of max_speed): the price of
    gradients, which the flown vehicle (:func:`flown_velocity`) does not pay."""
    v_limited = saturate(v + a * dt, max_speed, axis=1)
    return v + saturate((v_limited - v) / dt, max_accel, axis=1) * dt


def flown_velocity(v, a, dt: float, max_speed: float):
    """The next velocity of the vehicle as flown (the closed loop): the command, already held
    to max_accel by the controller, plus wind, with the speed clipped hard at max_speed."""
    return clip_norm(v + a * dt, max_speed, axis=1)


def plant_step(p, v, a, dt: float, max_speed: float, max_accel: float, flown: bool = False):
    """Positions and velocities after one step of acceleration ``a`` (commands plus wind): the
    next velocity of the rollout's plant (:func:`plant_velocity`) or, with ``flown``, of the
    vehicle as flown (:func:`flown_velocity`); positions by the trapezoidal rule."""
    v1 = flown_velocity(v, a, dt, max_speed) if flown else plant_velocity(v, a, dt, max_speed, max_accel)
    return p + 0.5 * (v + v1) * dt, v1


def brake(v, kv: float, max_accel: float):
    """A failed agent's command: brake to a hover at the leader's velocity gain."""
    return saturate(-kv * v, max_accel, axis=1)


def leader_command(p, v, p_ref, v_ref, a_ref, kp: float, kv: float, max_accel: float, limit=saturate):
    """A leader's PD tracking of its reference plus the reference's feed-forward acceleration."""
    return driven_command(p, v, reference_drive(p_ref, v_ref, a_ref, kp, kv), kp, kv, max_accel, limit)


def reference_drive(p_ref, v_ref, a_ref, kp: float, kv: float):
    """a_ref + kp p_ref + kv v_ref: the terms of the leader law that depend on the reference
    alone (the rollout forms them for the whole grid before its loop: one array instead of three
    per step, and one cotangent)."""
    return a_ref + kp * p_ref + kv * v_ref


def driven_command(p, v, drive, kp: float, kv: float, max_accel: float, limit=saturate):
    """The leader law from its :func:`reference_drive`: limit(drive - kp p - kv v)."""
    return limit(drive - kp * p - kv * v, max_accel, axis=1)


def leader_mix(wn, select_t, x):
    """sum_l wn[i, l] x[leader l] for x (n, F[, B]): two fused broadcast-and-sum reductions.

    ``select_t`` (n, n_l[, B]) is the transposed one-hot selection of the leaders, ``wn``
    (n, n_l[, B]) the follower weights (:func:`rhf_opt.plan.role_maps`): O(n n_l F B), on
    CPU several times cheaper inside the loop than dots or gathers."""
    return leader_states_and_mix(wn, select_t, x)[1]


def leader_states_and_mix(wn, select_t, x):
    """(the leaders' rows x[leader l] (n_l, F[, B]), :func:`leader_mix`)."""
    lead = jnp.sum(jnp.expand_dims(select_t, 2) * jnp.expand_dims(x, 1), axis=0)
    return lead, jnp.sum(jnp.expand_dims(wn, 2) * lead[None], axis=1)


def follower_command(p, v, target, kp: float, kv: float, max_accel: float):
    """The double-integrator follower law (Zhao 2018 eq. 25) towards ``target`` = the weighted
    leader states [p, v, a] (n, 3d[, B]) as heard."""
    d = p.shape[1]
    a = kp * (target[:, :d] - p) + kv * (target[:, d : 2 * d] - v) + target[:, 2 * d :]
    return saturate(a, max_accel, axis=1)


def dead_reckoned(p, v, elapsed):
    """Leader states last heard ``elapsed`` seconds ago, carried on at constant velocity."""
    return p + v * elapsed


def hear(x, held, stale, age, wn, select_t, alive, listening, dt: float):
    """What followers hear of their leaders this step, and the communication state after it.

    ``x`` (n, 3d[, B]) is what every agent broadcasts now ([p, v, a_lead]); ``held`` the last
    broadcast of each agent (a failed agent's, ``alive`` 0, stays frozen); ``stale`` what every
    follower last heard before a dropout, ``age + dt`` seconds ago. A follower whose link is
    down (``listening`` 0) dead-reckons those leader states at constant velocity.
    Returns (the weighted leader states each follower hears (n, 3d[, B]), (held, stale, age)).
    """
    d = x.shape[1] // 3
    held = jnp.where(alive > 0, x, held)
    live = leader_mix(wn, select_t, held)
    vel = stale[:, d : 2 * d]
    reckoned = jnp.concatenate([dead_reckoned(stale[:, :d], vel, age + dt), vel, jnp.zeros_like(vel)], 1)
    old = leader_mix(wn, select_t, reckoned)
    listen = jnp.expand_dims(listening, 1) > 0
    everyone = jnp.all(listen, axis=0, keepdims=True)
    stale = jnp.where(everyone, held, stale)
    age = jnp.where(everyone, 0.0, age + dt)
    return jnp.where(listen, live, old), (held, stale, age)
