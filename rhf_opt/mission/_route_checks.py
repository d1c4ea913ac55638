"""Checks that read several tables at once: can this formation fly this route at all?

Each is a necessary condition, so a mission it refuses has no plan; a mission it accepts may still
be hard (the optimizer reports what it could not meet).
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry._affine import fit_affine
from ..geometry._topology import viable_role_permutations
from ._tables import TableReader


def _turns(waypoints: np.ndarray) -> list[float]:
    """Signed horizontal turn (rad) at each interior waypoint."""
    legs = np.diff(waypoints[:, :2], axis=0)
    return [math.atan2(a[0] * b[1] - a[1] * b[0], a @ b) for a, b in zip(legs[:-1], legs[1:])]


def _symmetry_angles(nominal: np.ndarray) -> list[float]:
    """The angles of the shape's symmetries that rotate it about the vertical (0 among them)."""
    angles = [0.0]
    for perm in viable_role_permutations(nominal)[1:]:
        t, _, _ = fit_affine(nominal[list(perm)], nominal)
        planar = t[:2, :2]
        vertical = nominal.shape[1] == 2 or np.allclose(t[2], [0, 0, 1], atol=1e-9)
        if vertical and np.allclose(planar.T @ planar, np.eye(2), atol=1e-9) and np.linalg.det(planar) > 0:
            angles.append(math.atan2(t[1, 0], t[0, 0]))
    return angles


def check_turns(rd: TableReader, key: str, nominal, smallest_scale: float, max_speed: float, horizon: float, waypoints):
    """A heading-aligned formation turns with its route: at each corner its outer slot sweeps an
    arc of its radius times the turn (less what a rotation symmetry of the shape can absorb by
    relabelling). Flown at max_speed, those arcs alone must fit in the horizon."""
    radius = smallest_scale * float(np.linalg.norm(nominal[:, :2], axis=1).max())
    if len(waypoints) < 3 or radius == 0.0:
        return
    symmetries = _symmetry_angles(nominal)
    wrap = lambda a: (a + math.pi) % (2 * math.pi) - math.pi  # noqa: E731
    arc = sum(radius * min(abs(wrap(turn - s)) for s in symmetries) for turn in _turns(waypoints))
    if arc / max_speed > horizon:
        raise rd.fail(
            key,
            f"the formation ({2 * radius:.3g} m across at its smallest) cannot turn with its route: around the "
            f"corners its outer drones sweep {arc:.4g} m, {arc / max_speed:.4g} s at vehicle.max_speed, more than "
            f"time.horizon = {horizon} s",
        )


def check_height(rd: TableReader, key: str, nominal, smallest_scale: float, radius: float, margin: float, bounds):
    """A 3D formation must fit between the floor and the ceiling with its bodies and margins."""
    if nominal.shape[1] != 3 or not np.all(np.isfinite(bounds)):
        return
    height = smallest_scale * float(np.ptp(nominal[:, 2])) + 2 * (radius + margin)
    room = float(bounds[1] - bounds[0])
    if height > room:
        raise rd.fail(
            key,
            f"the formation needs {height:.3g} m between floor and ceiling (its slots, bodies and safety "
            f"margins at its smallest), more than the {room:.3g} m of bounds.floor to bounds.ceiling",
        )


def straddle_width(nominal: np.ndarray, scale: float) -> float:
    """The widest obstacle (m, its half-width) the formation can let pass between its slots: the
    largest empty circle among the slots' horizontal positions (a Delaunay circumcircle whose centre
    lies inside their hull), at ``scale``."""
    from scipy.spatial import Delaunay, QhullError

    xy = np.unique(np.round(nominal[:, :2], 9), axis=0)
    try:
        tri = Delaunay(xy)
    except (QhullError, ValueError):  # fewer than three slots apart, or all in a line
        return 0.0
    best = 0.0
    for simplex in tri.simplices:
        a, b, c = xy[simplex]
        m = np.array([b - a, c - a])
        det = 2 * (m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0])
        if abs(det) < 1e-12:
            continue
        rhs = np.array([m[0] @ m[0], m[1] @ m[1]])
        centre = a + np.array([m[1, 1] * rhs[0] - m[0, 1] * rhs[1], m[0, 0] * rhs[1] - m[1, 0] * rhs[0]]) / det
        if tri.find_simplex(centre) >= 0:
            best = max(best, float(np.linalg.norm(centre - a)))
    return best * scale


def crossing_legs(mission) -> list[str]:
    """Warnings, one per route leg whose centre line runs through an analytic obstacle deeper than
    the formation can straddle (:func:`straddle_width` at its largest scale, less a body and the
    margin): the formation must leave the leg to pass it, and an optimizer starting on the leg
    begins inside the obstacle."""
    from ._environment import obstacle_distances

    env, v = mission.environment, mission.vehicle
    if env.n_obstacles == 0:
        return []
    scale = mission.scale[1] if mission.optimize_shape else 1.0
    room = straddle_width(mission.nominal, scale) - v.radius - v.safety_margin
    out = []
    for k, (a, b) in enumerate(zip(mission.waypoints[:-1], mission.waypoints[1:])):
        line = np.linspace(a, b, max(2, int(np.linalg.norm(b - a) / 0.02) + 1))
        depth = -np.asarray(obstacle_distances(env, line))[:, : env.n_obstacles].min(axis=0)
        for o in np.flatnonzero(depth > max(room, 0.0)):
            out.append(
                f"route leg {k} (waypoint {k} to {k + 1}) runs {depth[o]:.2f} m deep through "
                f"{mission.obstacle_names[o]}, more than the formation can straddle ({max(room, 0.0):.2f} m): "
                "move the leg around it"
            )
    return out
