"""The agent pairs the objective's separation term and the batched scores watch.

A pair whose nominal slots lie far apart cannot come close in any plan the optimizer builds:
every reference is ``A(t) (M(t) r_slot + m(t)) + b(t)`` with ``A``'s singular values at least
the smallest shape scale ``s`` (``maneuver.scale``, or the keyframes' own), ``M(t)`` a symmetry
of the slots or a blend of one with the identity (:func:`rhf_opt.plan.relabel_transforms`:
rigid turns, or linear blends, which :func:`rhf_opt.plan.check_plan` allows only where they keep
the shape, whose singular values stay at least ``sigma``), and separation
measured with the vertical divided by ``vehicle.downwash``. So two agents' references stay at
least ``kappa |r_i - r_j|`` apart, ``kappa = s * sigma / downwash`` (:func:`contraction`), and
their positions at least that less twice the error by which each may stray from its reference.
The watched pairs are those for which this bound, with :data:`ERROR_ALLOWANCE` for the error,
could fall below two radii, the margin and the penalty's buffer. A plan whose drones stray
further than that is far off its formation (the formation-error term grows with it), and the
hard check (:func:`rhf_opt.score.violations`) measures every pair whatever this list holds.
"""

from __future__ import annotations

import numpy as np

from ..geometry._affine import fit_affine
from ..geometry._topology import viable_role_permutations
from ..mission._mission import Mission
from ..plan._check import blend_keeps_shape, rigid_turn

#: Up to this many agents every pair is watched (a few thousand pairs cost little).
ALL_PAIRS_AGENTS = 60
#: How far (m) a drone may stray from its reference for the bound to hold.
ERROR_ALLOWANCE = 0.5


def _smallest_scale(mission: Mission) -> float:
    if mission.optimize_shape or not mission.keyframes:
        return float(mission.scale[0]) if mission.optimize_shape else 1.0
    return min(float(np.linalg.svd(k.matrix, compute_uv=False).min()) for k in mission.keyframes)


def contraction(mission: Mission) -> float:
    """The factor ``kappa`` (see the module doc): no plan brings two agents' references closer
    than ``kappa`` times their nominal distance, in the separation's metric."""
    nominal, d = mission.nominal, mission.d
    sigma = 1.0
    for perm in viable_role_permutations(nominal):
        t, _, _ = fit_affine(nominal[list(perm)], nominal)
        sigma = min(sigma, float(np.linalg.svd(t, compute_uv=False).min()))  # the slots it moves to
        if not rigid_turn(t) and blend_keeps_shape(nominal, perm):  # a linear blend the plans may hold
            for s in np.linspace(0.0, 1.0, 21):
                sigma = min(sigma, float(np.linalg.svd((1 - s) * t + s * np.eye(d), compute_uv=False).min()))
    return _smallest_scale(mission) * sigma / mission.vehicle.downwash


def separation_pairs(mission: Mission, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The watched pairs (i, j), i < j, as two index arrays (every pair up to
    :data:`ALL_PAIRS_AGENTS` agents); ``margin`` is the gap the separation term asks for."""
    i, j = np.triu_indices(mission.n, 1)
    if mission.n <= ALL_PAIRS_AGENTS:
        return i, j
    need = 2 * mission.vehicle.radius + margin + 2 * ERROR_ALLOWANCE
    nominal = np.linalg.norm(mission.nominal[i] - mission.nominal[j], axis=1)
    keep = contraction(mission) * nominal < need
    return i[keep], j[keep]
