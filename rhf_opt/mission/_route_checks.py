"""Checks that read several tables at once: can this formation fly this route at all?

Each is a necessary condition, so a mission it refuses has no plan; a mission it accepts may still
be hard (the optimizer reports what it could not meet).
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry import fit_affine, viable_role_permutations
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
