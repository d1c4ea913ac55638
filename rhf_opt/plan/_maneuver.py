"""The affine maneuver as functions of time, vectorized over a time grid (JAX, traceable).

* ``route``: the formation's centre b(t) through the waypoints at the plan's waypoint times:
  straight legs joined by short cubic Hermite corners (see :func:`corner_knots`), at rest at both
  ends, and its velocity.
* ``heading``: unit vector of the horizontal direction of travel, from db/dt (docs/design.md section 4).
* ``shape_part``: S(t), smoothstep interpolation between the plan's keyframes (C1 in time).
* ``relabel_transforms``: for each segment, the transition (M(t), m(t)) that re-expresses the
  maneuver after a role change (docs/design.md section 3) so that no reference jumps, blended to the
  identity (by angle for a rotation about the vertical, so the shape stays rigid; linearly
  otherwise) as the heading turns by the symmetry's angle, and within
  each switch's ``transitions`` time at the latest.

Agent i's reference in segment k is ``A(t) (M_k(t) r[perm_k[i]] + m_k(t)) + b(t)`` with
``A = R(heading) S`` (or ``A = S`` for free maneuvers).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..geometry._linalg import least_squares

#: Metres before and after an interior waypoint where the route leaves its straight legs.
ROUTE_CORNER = 2.0
#: The same for the heading: the formation turns over a longer stretch than its centre does, so
#: a sharp corner does not force a sudden rotation of the whole shape.
HEADING_CORNER = 6.0

#: Seconds over which a heading-following relabelling blend eases in after its switch.
HEADING_EASE = 0.5

#: Seconds from either end of the route at which the heading at rest is read off db/dt.
HEADING_LOOKAHEAD = 0.5


def smoothstep(x):
    x = jnp.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def interval(knots, t):
    """The interval j (T,) of sorted ``knots`` (K,) that holds each time t, knots[j] <= t <
    knots[j + 1], clamped to [0, K - 2]: the count of interior knots <= t. A plain compare and
    sum (``searchsorted``'s NaN-safe total order made it several times costlier per element)."""
    return jnp.sum(knots[None, 1:-1] <= t[:, None], axis=1, dtype=jnp.int32)


def rows(table, j):
    """table[j] (T, ...) for an index array j (T,) into a small table (K, ...): one gather for
    everything a grid point reads by the same index (and one scatter in the backward pass),
    where a gather per array measured 6-10% slower (as did a one-hot dot, whose transposes are
    skinny dots)."""
    return table[j]


def corner_knots(knots, points, corner: float, apex: bool = True):
    """Split every interior waypoint into three knots: ``corner`` metres before it on the
    incoming leg, the waypoint, and as far after it on the outgoing leg (at most 45% of
    either leg), timed at each leg's mean speed. Between corners the route is then exactly
    straight; only the short corner is curved (no overshoot of long legs). ``apex=False``
    leaves the waypoint itself out (the corner cuts inside it)."""
    legs = points[1:] - points[:-1]
    length = jnp.sqrt(jnp.sum(legs**2, -1))
    unit = legs / length[:, None]
    dur = knots[1:] - knots[:-1]
    if points.shape[0] < 3:
        return knots, points
    delta = jnp.minimum(corner, 0.45 * jnp.minimum(length[:-1], length[1:]))
    mid_p = points[1:-1]
    p3 = [mid_p - delta[:, None] * unit[:-1], mid_p, mid_p + delta[:, None] * unit[1:]]
    t3 = [knots[1:-1] - delta * dur[:-1] / length[:-1], knots[1:-1], knots[1:-1] + delta * dur[1:] / length[1:]]
    keep = [0, 1, 2] if apex else [0, 2]
    p3, t3 = jnp.stack([p3[i] for i in keep], 1), jnp.stack([t3[i] for i in keep], 1)
    d = points.shape[1]
    return (
        jnp.concatenate([knots[:1], t3.reshape(-1), knots[-1:]]),
        jnp.concatenate([points[:1], p3.reshape(-1, d), points[-1:]]),
    )


def route(t, knots, points, corner: float = None, *, apex: bool = True):
    """b(t) (T, d) and db/dt (T, d) of the route through ``points`` at times ``knots``.

    A cubic Hermite spline through the corner knots (:func:`corner_knots`, default
    ``ROUTE_CORNER``) with finite-difference tangents (the mean of the adjacent sections'
    velocities), at rest at both ends. With ``apex=False`` (the heading's route) each corner is
    one Hermite section from the incoming to the outgoing leg with the legs' velocities as its
    tangents: the direction of travel then turns monotonically, with no dip before the corner
    and no overshoot after it (a knot at the waypoint itself makes both)."""
    knots, points = corner_knots(knots, points, ROUTE_CORNER if corner is None else corner, apex=apex)
    w = points.shape[0]
    leg_v = (points[1:] - points[:-1]) / (knots[1:] - knots[:-1])[:, None]
    if apex or w < 3:
        inner = 0.5 * (leg_v[1:] + leg_v[:-1])
    else:  # knots alternate corner start (odd index: the leg before), corner end (the leg after)
        i = jnp.arange(1, w - 1)
        inner = leg_v[i - (i % 2)]
    tangents = jnp.concatenate([jnp.zeros_like(points[:1]), inner, jnp.zeros_like(points[:1])])
    tc = jnp.clip(t, knots[0], knots[-1])
    # each grid point's section: its two knots, points and tangents read in one gather
    d = points.shape[1]
    section = rows(
        jnp.concatenate([knots[:-1, None], knots[1:, None], points[:-1], points[1:], tangents[:-1], tangents[1:]], 1),
        interval(knots, tc),
    )
    k0, h = section[:, 0], section[:, 1] - section[:, 0]
    p0, p1, m0, m1 = (section[:, 2 + i * d : 2 + (i + 1) * d] for i in range(4))
    s = ((tc - k0) / h)[:, None]
    m0, m1 = m0 * h[:, None], m1 * h[:, None]
    b = (2 * s**3 - 3 * s**2 + 1) * p0 + (s**3 - 2 * s**2 + s) * m0 + (-2 * s**3 + 3 * s**2) * p1 + (s**3 - s**2) * m1
    db = (
        (6 * s**2 - 6 * s) * p0 + (3 * s**2 - 4 * s + 1) * m0 + (6 * s - 6 * s**2) * p1 + (3 * s**2 - 2 * s) * m1
    ) / h[:, None]
    moving = ((t >= knots[0]) & (t <= knots[-1]))[:, None]
    return b, jnp.where(moving, db, 0.0)


def heading(db, db_ahead):
    """Unit horizontal direction of travel (T, 2).

    ``db`` is the route's velocity (with ``HEADING_CORNER`` corners) on the grid and ``db_ahead``
    the same at the grid clipped to
    [t_0 + HEADING_LOOKAHEAD, t_W - HEADING_LOOKAHEAD]: their sum has the direction of db/dt
    while the formation moves, and stays defined (and continuous) at rest at both ends.
    """
    u = db[:, :2] + db_ahead[:, :2] + jnp.array([1e-9, 0.0], db.dtype)  # the grid's dtype (float32 stays float32)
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
    d2 = keys.shape[1] * keys.shape[2]
    flat = keys.reshape(q, d2)
    pair = rows(jnp.concatenate([times[:-1, None], times[1:, None], flat[:-1], flat[1:]], 1), interval(times, t))
    s = smoothstep((t - pair[:, 0]) / (pair[:, 1] - pair[:, 0]))[:, None]
    start = pair[:, 2 : 2 + d2]
    return (start + s * (pair[:, 2 + d2 :] - start)).reshape((t.shape[0],) + keys.shape[1:])


def relabel_maps(nominal, perms):
    """(T_k, c_k) for k >= 1 with r[perm_{k-1}] = r[perm_k] T_k^T + c_k (least squares, exact for symmetries)."""
    slots = nominal[perms]  # (K, n, d)
    pbar = jnp.concatenate([slots, jnp.ones(slots.shape[:2] + (1,), slots.dtype)], -1)
    x = least_squares(pbar[1:], slots[:-1])  # (K-1, d+1, d), without LAPACK (see rhf_opt.geometry.least_squares)
    d = nominal.shape[1]
    return jnp.swapaxes(x[:, :d], 1, 2), x[:, d]


def _rotation_angle(g):
    """The angle of ``g`` (..., d, d) about the vertical, and whether ``g`` is such a rotation."""
    theta = jnp.arctan2(g[..., 1, 0], g[..., 0, 0])
    reference = rotation(jnp.stack([jnp.cos(theta), jnp.sin(theta)], -1).reshape(-1, 2), g.shape[-1])
    return theta, jnp.sum((g - reference.reshape(g.shape)) ** 2, (-2, -1)) < 1e-12


def _blend(g, theta, is_rotation, sig):
    """Path from the carry matrices ``g`` (..., d, d) at sig = 0 to the identity at sig = 1
    (``sig`` (...,)).

    A rotation about the vertical axis by ``theta`` (the symmetries that absorb a turn) is
    interpolated by its angle, so the shape stays rigid; any other matrix linearly."""
    d = g.shape[-1]
    rot = rotation(jnp.stack([jnp.cos((1 - sig) * theta), jnp.sin((1 - sig) * theta)], -1).reshape(-1, 2), d)
    linear = (1 - sig)[..., None, None] * g + sig[..., None, None] * jnp.eye(d, dtype=g.dtype)
    return jnp.where(is_rotation[..., None, None], rot.reshape(g.shape), linear)


def _wrap(angle):
    """The angle in [-pi, pi)."""
    return jnp.remainder(angle + jnp.pi, 2 * jnp.pi) - jnp.pi


def _follow_fraction(t, psi, tau, psi0, theta, usable):
    """How much of the carry's rotation ``theta`` the heading (angle ``psi``) has turned since
    ``tau`` (when it was ``psi0``), in [0, 1], eased in over ``HEADING_EASE`` seconds (so the
    blend is C1 in the switch time: a grid point crossing tau would otherwise be a kink of the
    references); 0 where the carry is not a usable rotation. Not yet kept monotone."""
    frac = jnp.clip(_wrap(psi - psi0) / jnp.where(usable, theta, 1.0), 0.0, 1.0)
    return jnp.where(usable, frac * smoothstep((t - tau) / HEADING_EASE), 0.0)


def _segmented_running_max(x, seg):
    """The running maximum of x (T,) in [0, 1] within each segment (``seg`` (T,) non-decreasing),
    as x at the latest running argmax: one running maximum for all segments (the offset 2 seg
    keeps each segment's own), and its derivative a gather of x's (lax.cummax's own derivative
    runs an associative scan: ~90 kernels over the grid)."""
    shifted = jax.lax.stop_gradient(x) + 2 * seg
    index = jnp.arange(x.shape[0])
    peak = jax.lax.cummax(jnp.where(shifted >= jax.lax.cummax(shifted), index, 0))
    return x[peak]


def _bracket(t, x):
    """The grid points j, j + 1 (T,) around the time x and x's weight on j + 1 (clamped to the
    grid). ``t`` is a uniform grid: j = #{t <= x} - 1 read off x / dt, then moved by one where
    rounding put it on the wrong side of a grid point (no pass over the grid)."""
    last = t.shape[0] - 1
    if last == 0:
        return 0, 0, jnp.zeros_like(x)
    guess = jnp.clip(jnp.floor((x - t[0]) / (t[1] - t[0])).astype(jnp.int32), 0, last - 1)
    j = jnp.clip(guess + (t[jnp.minimum(guess + 1, last)] <= x) - (t[guess] > x), 0, last - 1)
    j1 = j + 1
    return j, j1, jnp.clip((x - t[j]) / (t[j1] - t[j]), 0.0, 1.0)


def relabel_transforms(t, seg, switch_times, nominal, perms, transitions, heading=None):
    """M(t) (T, d, d) and m(t) (T, d) of the segment ``seg`` (T,) active at each time (the
    identity in segment 0).

    The relabelling at ``switch_times[k-1]`` is blended to the identity over ``transitions[k-1]``
    seconds (a smoothstep in time). Given ``heading`` = (u (T, 2), u at the switch times (K-1, 2)),
    a rotation symmetry is instead undone exactly as the heading turns by its angle, so a
    relabelling that matches a turn keeps the shape still in the world while the formation's
    heading rotates and no drone swings round the outside of the corner: the blend is the
    signed angle the heading has turned since the switch (evaluated on the route at the switch,
    so smooth in the switch time) over the carry's angle, clipped to [0, 1] and kept monotone (a
    running maximum). Whatever the heading has not done one transition time after the switch is
    completed, timed, over the next.

    One pass over the grid: the chain of carries from switch to switch is a scalar recursion
    (each needs only its own blend at the next switch), then every grid point reads its
    segment's values by index, with one segmented running maximum and one sin/cos."""
    k_count, d = perms.shape[0], nominal.shape[1]
    eye = jnp.eye(d, dtype=t.dtype)
    if k_count == 1:
        return jnp.broadcast_to(eye, t.shape + (d, d)), jnp.zeros(t.shape + (d,), t.dtype)
    tk, ck = relabel_maps(nominal, perms)
    psi = None if heading is None else jnp.arctan2(heading[0][:, 1], heading[0][:, 0])
    psi0 = None if heading is None else jnp.arctan2(heading[1][:, 1], heading[1][:, 0])
    index = jnp.arange(t.shape[0])

    def blend_at(k, theta, usable, x):
        """Switch k's blend at the time x, interpolated between its values on the grid."""
        tau, trans = switch_times[k - 1], transitions[k - 1]
        j, j1, w = _bracket(t, x)
        if heading is None:
            on_grid = smoothstep((t[jnp.stack([j, j1])] - tau) / trans)
        else:
            follow = _follow_fraction(t, psi, tau, psi0[k - 1], theta, usable)
            # its running maximum at j as a masked reduction (no scan per switch), at j1 <= j + 1
            # from it (follow >= 0)
            run_j = jnp.max(jnp.where(index <= j, follow, 0.0))
            run = jnp.stack([run_j, jnp.maximum(run_j, follow[j1])])
            late = jnp.where(usable, trans, 0.0)
            on_grid = jnp.maximum(run, smoothstep((t[jnp.stack([j, j1])] - tau - late) / trans))
        return (1 - w) * on_grid[0] + w * on_grid[1]

    # the carries M_{k-1}, m_{k-1} at each switch k, composed with its relabelling
    carry_m, carry_v = eye, jnp.zeros(d, t.dtype)
    zero = jnp.zeros((), t.dtype)
    g_ms, g_vs, thetas, rotations = [eye], [carry_v], [zero], [jnp.array(True)]
    for k in range(1, k_count):
        g_m, g_v = carry_m @ tk[k - 1], carry_m @ ck[k - 1] + carry_v
        theta, is_rotation = _rotation_angle(g_m)
        g_ms.append(g_m)
        g_vs.append(g_v)
        thetas.append(theta)
        rotations.append(is_rotation)
        if k + 1 < k_count:
            s_next = blend_at(k, theta, is_rotation & (jnp.abs(theta) > 1e-3), switch_times[k])
            carry_m, carry_v = _blend(g_m, theta, is_rotation, s_next), (1 - s_next) * g_v
    # (K, d, d), (K, d), (K,), (K,); segment 0 the identity (a rotation by 0)
    g_m, g_v, theta, is_rotation = (jnp.stack(x) for x in (g_ms, g_vs, thetas, rotations))
    # per grid point, its segment's carry and switch (segment 0's switch values are never used:
    # its carry is I), read in one gather
    k = np.maximum(np.arange(k_count), 1) - 1
    per_segment = [g_m.reshape(k_count, d * d), g_v, theta[:, None], switch_times[k, None], transitions[k, None]]
    if heading is not None:
        per_segment.append(psi0[k, None])
    at = rows(jnp.concatenate(per_segment, 1), seg)
    g_m_t, g_v_t = at[:, : d * d].reshape(-1, d, d), at[:, d * d : d * d + d]
    theta_t, tau, trans = (at[:, d * d + d + i] for i in range(3))
    sig_timed = smoothstep((t - tau) / trans)
    if heading is not None:
        usable = (is_rotation & (jnp.abs(theta) > 1e-3))[seg]
        follow = _follow_fraction(t, psi, tau, at[:, -1], theta_t, usable)
        follow = _segmented_running_max(follow, seg)
        sig_timed = smoothstep((t - tau - jnp.where(usable, trans, 0.0)) / trans)
        sig = jnp.maximum(follow, sig_timed)
    else:
        sig = sig_timed
    sig = jnp.where(seg > 0, sig, 0.0)
    return _blend(g_m_t, theta_t, is_rotation[seg], sig), (1 - sig[:, None]) * g_v_t
