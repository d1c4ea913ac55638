"""The numbers measured on a trajectory, written once: distances, pair distances, path lengths,
waypoint passage, how far the leaders are ahead, det(Omega_FF).

The objective's terms (JAX, differentiated), the streamed batch summaries
(:func:`rhf_opt.evaluate_batch`), the failure outcomes (:func:`rhf_opt.flight.outcome`), the
hard safety checks (:func:`rhf_opt.violations`) and the reports (:func:`rhf_opt.metrics`,
NumPy) all read them from here. Each function works on NumPy or JAX arrays (NumPy in, NumPy out).
Distances are exact; with ``smooth`` (what a differentiated term asks for) they carry a floor
under the square root, 1e-6 m at 0, so that their gradient stays finite where two points meet.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

#: Squared-distance floor of the smooth distances (a finite gradient of |x| at x = 0).
FLOOR = 1e-12


def _xp(x):
    return jnp if isinstance(x, jax.Array) else np


def distance(x, axis: int = -1, *, smooth: bool = False):
    """|x| along ``axis`` (removed); floored with ``smooth`` (see the module doc)."""
    return _xp(x).sqrt((x * x).sum(axis) + (FLOOR if smooth else 0.0))


def pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The agent pairs (i, j), i < j, as two static index arrays of length n(n-1)/2."""
    return np.triu_indices(n, 1)


def pair_distances(p, *, smooth: bool = False, metric=None, among=None):
    """Distances (..., n(n-1)/2) of every pair of agents (in :func:`pairs` order), or of the
    pairs ``among`` = (i, j) index arrays, p (..., n, d), with each coordinate scaled by
    ``metric`` (d,) where given (the separation's metric:
    :attr:`rhf_opt.mission.Mission.separation_metric`)."""
    i, j = pairs(p.shape[-2]) if among is None else among
    diff = p[..., i, :] - p[..., j, :]
    return distance(diff if metric is None else diff * metric, smooth=smooth)


#: Pair distances computed at once by :func:`closest_approach` (bounds its memory at 500 drones).
PAIR_BLOCK = 4_000_000


def closest_approach(p: np.ndarray, metric=None) -> tuple[np.ndarray, np.ndarray]:
    """Each pair's smallest distance over the samples of p (T, n, d) and the sample it happens at:
    two (n(n-1)/2,) arrays in :func:`pairs` order (NumPy, chunked over time)."""
    p = np.asarray(p)
    count = p.shape[1] * (p.shape[1] - 1) // 2
    worst, when = np.full(count, np.inf), np.zeros(count, dtype=int)
    chunk = max(1, PAIR_BLOCK // max(count, 1))
    for s in range(0, len(p), chunk):
        gap = pair_distances(p[s : s + chunk], metric=metric)
        k = gap.argmin(axis=0)
        low = gap[k, np.arange(count)]
        better = low < worst
        worst, when = np.where(better, low, worst), np.where(better, s + k, when)
    return worst, when


def step_lengths(p, *, smooth: bool = False):
    """Distance each agent moves from sample to sample: p (T, n, d) -> (T-1, n)."""
    return distance(p[1:] - p[:-1], smooth=smooth)


def path_lengths(p, *, smooth: bool = False):
    """Per-agent path length (n,) of positions p (T, n, d)."""
    return step_lengths(p, smooth=smooth).sum(0)


def near_waypoints(centre, waypoints, tol: float):
    """Whether the centre (..., d) is within ``tol`` of each waypoint (W, d): (..., W) bool."""
    return distance(centre[..., None, :] - waypoints) <= tol


def waypoints_reached(centre: np.ndarray, waypoints: np.ndarray, tol: float) -> list[bool]:
    """Which waypoints (W, d) the centre's path (T, d) passes within ``tol``, in route order:
    waypoint w counts only at or after the first sample that reached waypoint w - 1."""
    near = near_waypoints(centre, waypoints, tol)
    reached, k = [], 0
    for w in range(near.shape[1]):
        hits = np.flatnonzero(near[k:, w])
        reached.append(bool(hits.size))
        k = k + int(hits[0]) if hits.size else k
    return reached


def leaders_ahead(p, heading, lead):
    """How far the leaders' mean is ahead of the followers' along the heading, per sample:
    p (..., n, d), unit heading (..., 2), leader mask lead (..., n) -> (...). Without followers
    their mean counts as 0."""
    xp = _xp(p)
    proj = (p[..., :2] * heading[..., None, :]).sum(-1)
    followers = xp.maximum((1 - lead).sum(-1), 1)
    return (proj * lead).sum(-1) / lead.sum(-1) - (proj * (1 - lead)).sum(-1) / followers


def shape_scale(nominal, *, smooth: bool = False):
    """The shape's radius: the largest slot distance from its centroid, nominal (n, d) -> ()."""
    return distance(nominal - nominal.mean(0), smooth=smooth).max()


def det_omega_ff(formation) -> float:
    """det(Omega_FF) of a :class:`rhf_opt.Formation` (1 without followers): the paper's
    constraint asks for it to be positive."""
    fol = list(formation.followers)
    return float(np.linalg.det(np.asarray(formation.stress)[np.ix_(fol, fol)])) if fol else 1.0
