"""The affine maneuver as functions of time, vectorized over a time grid (JAX, traceable).

* ``route``: the formation's centre b(t), a cubic Hermite spline through the waypoints at the
  plan's waypoint times (Catmull-Rom tangents inside, at rest at both ends), and its velocity.
* ``heading``: unit vector of the horizontal direction of travel, from db/dt (MODEL.md section 4).
* ``shape_part``: S(t), smoothstep interpolation between the plan's keyframes (C1 in time).
* ``relabel_transforms``: for each segment, the transition (M(t), m(t)) that re-expresses the
  maneuver after a role change (MODEL.md section 3) so that no reference jumps, blended to the
  identity over the mission's ``transition`` time.

Agent i's reference in segment k is ``A(t) (M_k(t) r[perm_k[i]] + m_k(t)) + b(t)`` with
``A = R(heading) S`` (or ``A = S`` for free maneuvers).
"""

from __future__ import annotations

import jax.numpy as jnp

#: Seconds from either end of the route at which the heading at rest is read off db/dt.
HEADING_LOOKAHEAD = 0.5


def smoothstep(x):
    x = jnp.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def route(t, knots, points):
    """b(t) (T, d) and db/dt (T, d) of the Hermite route through ``points`` at times ``knots``."""
    w = points.shape[0]
    gap = knots[2:] - knots[:-2]
    inner = (points[2:] - points[:-2]) / gap[:, None]
    tangents = jnp.concatenate([jnp.zeros_like(points[:1]), inner, jnp.zeros_like(points[:1])])
    tc = jnp.clip(t, knots[0], knots[-1])
    j = jnp.clip(jnp.searchsorted(knots, tc, side="right", method="compare_all") - 1, 0, w - 2)
    h = knots[j + 1] - knots[j]
    s = ((tc - knots[j]) / h)[:, None]
    p0, p1, m0, m1 = points[j], points[j + 1], tangents[j] * h[:, None], tangents[j + 1] * h[:, None]
    b = (2 * s**3 - 3 * s**2 + 1) * p0 + (s**3 - 2 * s**2 + s) * m0 + (-2 * s**3 + 3 * s**2) * p1 + (s**3 - s**2) * m1
    db = ((6 * s**2 - 6 * s) * p0 + (3 * s**2 - 4 * s + 1) * m0 + (6 * s - 6 * s**2) * p1 + (3 * s**2 - 2 * s) * m1) / h[:, None]
    moving = ((t >= knots[0]) & (t <= knots[-1]))[:, None]
    return b, jnp.where(moving, db, 0.0)


def heading(db, db_ahead):
    """Unit horizontal direction of travel (T, 2).

    ``db`` is db/dt on the grid and ``db_ahead`` db/dt at the grid clipped to
    [t_0 + HEADING_LOOKAHEAD, t_W - HEADING_LOOKAHEAD]: their sum has the direction of db/dt
    while the formation moves, and stays defined (and continuous) at rest at both ends.
    """
    u = db[:, :2] + db_ahead[:, :2] + jnp.array([1e-9, 0.0])
    return u / jnp.sqrt(jnp.sum(u**2, -1, keepdims=True))


def rotation(u, d: int):
    """Heading rotations (T, d, d) from unit vectors u (T, 2): yaw about z in 3D."""
    c, s = u[:, 0], u[:, 1]
    if d == 2:
        return jnp.stack([jnp.stack([c, -s], -1), jnp.stack([s, c], -1)], -2)
    z, o = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, -s, z], -1), jnp.stack([s, c, z], -1), jnp.stack([z, z, o], -1)], -2)


def shape_part(t, times, keys):
    """S(t) (T, d, d): smoothstep between consecutive keyframes, held before the first/after the last."""
    q = keys.shape[0]
    if q == 1:
        return jnp.broadcast_to(keys[0], (t.shape[0],) + keys.shape[1:])
    j = jnp.clip(jnp.searchsorted(times, t, side="right", method="compare_all") - 1, 0, q - 2)
    s = smoothstep((t - times[j]) / (times[j + 1] - times[j]))[:, None, None]
    return keys[j] + s * (keys[j + 1] - keys[j])


def relabel_maps(nominal, perms):
    """(T_k, c_k) for k >= 1 with r[perm_{k-1}] = r[perm_k] T_k^T + c_k (least squares, exact for symmetries)."""
    slots = nominal[perms]  # (K, n, d)
    pbar = jnp.concatenate([slots, jnp.ones(slots.shape[:2] + (1,), slots.dtype)], -1)
    x = jnp.linalg.pinv(pbar[1:]) @ slots[:-1]  # (K-1, d+1, d)
    d = nominal.shape[1]
    return jnp.swapaxes(x[:, :d], 1, 2), x[:, d]


def relabel_transforms(t, switch_times, nominal, perms, transition: float):
    """M_k(t) (K, T, d, d) and m_k(t) (K, T, d) for every segment k (segment 0: identity)."""
    k_count, d = perms.shape[0], nominal.shape[1]
    eye = jnp.eye(d, dtype=t.dtype)
    ms = [jnp.broadcast_to(eye, t.shape + (d, d))]
    vs = [jnp.zeros(t.shape + (d,), t.dtype)]
    if k_count == 1:
        return jnp.stack(ms), jnp.stack(vs)
    tk, ck = relabel_maps(nominal, perms)
    carry_m, carry_v = eye, jnp.zeros(d, t.dtype)  # M_{k-1}, m_{k-1} evaluated at tau_k
    for k in range(1, k_count):
        tau = switch_times[k - 1]
        g_m, g_v = carry_m @ tk[k - 1], carry_m @ ck[k - 1] + carry_v
        sig = smoothstep((t - tau) / transition)[:, None, None]
        ms.append((1 - sig) * g_m + sig * eye)
        vs.append((1 - sig[:, :, 0]) * g_v)
        if k + 1 < k_count:
            s_next = smoothstep((switch_times[k] - tau) / transition)
            carry_m, carry_v = (1 - s_next) * g_m + s_next * eye, (1 - s_next) * g_v
    return jnp.stack(ms), jnp.stack(vs)
