"""Who listens to whom, who may lead, and which relabellings keep the shape (paper Section IV).

* ``power_centric_edges``: the paper's Theorem 3 topology, every leader to every follower.
* ``viable_leader_sets``: Theorem 1, subsets whose slots affinely span R^d.
* ``viable_role_permutations``: Theorem 2, the affine symmetry group of the nominal shape.
* ``reexpress``: the maneuver rewritten for a new role assignment so that nobody jumps.
* ``best_leader_set``: a fast scored choice of a viable leader set (for reorganization).
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial import cKDTree

from ..errors import FormationError
from . import _checks
from ._affine import MAX_FOLLOWER_GAIN, affine_rank, fit_affine

#: Relative distance under which two transformed slots count as the same slot.
SYMMETRY_RTOL = 1e-7


def power_centric_edges(n: int, leaders) -> list[tuple[int, int]]:
    """Directed edges ``(tail j, head i)`` from every leader j to every follower i.

    Ordered by follower, then by leader, both ascending. Followers never listen to followers,
    so ``Omega_FF = I`` for the directed stress (the paper's Theorem 3).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise FormationError(f"n = {n!r} must be a positive integer number of agents")
    lead = sorted(_checks.indices(leaders, int(n), "leaders"))
    lead_set = set(lead)
    return [(j, i) for i in range(int(n)) if i not in lead_set for j in lead]


def _check_n_leaders(r: np.ndarray, n_leaders) -> int:
    n, d = r.shape
    if isinstance(n_leaders, bool) or not isinstance(n_leaders, (int, np.integer)):
        raise FormationError(f"n_leaders = {n_leaders!r} must be an integer")
    if not d + 1 <= n_leaders <= n:
        raise FormationError(
            f"n_leaders = {n_leaders}: a leader set in R^{d} needs between d+1 = {d + 1} and n = {n} agents"
        )
    return int(n_leaders)


def viable_leader_sets(nominal, n_leaders: int) -> list[tuple[int, ...]]:
    """Every subset of ``n_leaders`` slots that affinely spans R^d (Theorem 1), lexicographic."""
    r = _checks.points(nominal, "nominal")
    k = _check_n_leaders(r, n_leaders)
    d = r.shape[1]
    return [c for c in itertools.combinations(range(len(r)), k) if affine_rank(r[list(c)]) == d + 1]


def best_leader_set(nominal, n_leaders: int, score) -> tuple[int, ...]:
    """The viable leader set chosen greedily by ``score`` (n,), highest first.

    Agents are taken in decreasing score; one that does not raise the affine rank is skipped
    while rank d+1 is still to be reached with the slots left. This is the matroid greedy
    algorithm on affine independence, so the first d+1 picks are a maximum-score affine basis;
    the rest are the best-scoring remaining agents. O(n d^2) work, no enumeration. The result
    is sorted ascending. Typical scores: position along the direction of travel (leaders at the
    front), or ``-distance`` to a point. Scores closer than ``TIE`` (1e-9) per index step count
    as tied, and the lower index goes first (rounding noise of a symmetric shape decides nothing).
    """
    r = _checks.points(nominal, "nominal")
    k = _check_n_leaders(r, n_leaders)
    s = np.asarray(score, dtype=np.float64)
    if s.shape != (len(r),) or not np.all(np.isfinite(s)):
        raise FormationError(f"score: expected {len(r)} finite numbers, got {np.asarray(score)!r}")
    return greedy_leaders(r, k, s)


#: Scores closer than this per index step count as tied: the lower index wins.
TIE = 1e-9


def _affine_gain(r: np.ndarray, leaders) -> float:
    """The gain (2-norm) of the map from the leaders' positions to the others' by affine
    coordinates (minimum-norm where there are more than d+1 leaders): how much a leader's error
    moves a follower."""
    lead = list(leaders)
    rest = np.setdiff1d(np.arange(len(r)), lead)
    if not len(rest):
        return 0.0
    a = np.vstack([r[lead].T, np.ones(len(lead))])
    b = np.vstack([r[rest].T, np.ones(len(rest))])
    return float(np.linalg.norm(np.linalg.pinv(a) @ b, 2))


def _greedy(r: np.ndarray, k: int, order: list[int], tol: float) -> tuple[int, ...] | None:
    n, d = r.shape
    chosen = [order[0]]
    basis = np.zeros((0, d))  # orthonormal basis of span{r_j - r_first}
    for i in order[1:]:
        v = r[i] - r[chosen[0]]
        v = v - basis.T @ (basis @ v)
        norm = float(np.sqrt(v @ v))
        if norm > tol:
            basis = np.vstack([basis, v / norm])
            chosen.append(i)
            if len(basis) == d:
                break
    if len(basis) < d:
        return None
    taken = set(chosen)
    rest = [i for i in order if i not in taken]
    return tuple(sorted(chosen + rest[: k - len(chosen)]))


#: The greedy leader set asks each new leader for a new direction of at least this fraction of
#: the shape's extent; while the set would localize followers with a gain above
#: MAX_FOLLOWER_GAIN, the next larger fraction is tried (a shape whose front is thin,
#: such as a ring's arc over a few layers, needs leaders further back).
DIRECTION_FRACTIONS = (1e-3, 1e-2, 0.05, 0.1, 0.2, 0.3)


def greedy_leaders(r: np.ndarray, k: int, score: np.ndarray) -> tuple[int, ...]:
    """:func:`best_leader_set` on validated input (r (n, d), d+1 <= k <= n, finite score (n,))."""
    n, d = r.shape
    # near-ties (floating noise in a symmetric shape) go to the lower index, not to the noise
    order = [int(i) for i in np.argsort(-(score - TIE * np.arange(n)), kind="stable")]
    extent = max(float(np.ptp(r, axis=0).max()), 1e-300)
    first = None
    for fraction in DIRECTION_FRACTIONS:
        found = _greedy(r, k, order, fraction * extent)
        if found is None:
            break
        first = first or found
        if _affine_gain(r, found) <= MAX_FOLLOWER_GAIN:
            return found
    if first is None:
        raise FormationError(f"nominal: the {n} slots do not affinely span R^{d}; no viable leader set")
    return first


def front_leader_sets(r: np.ndarray, k: int, score: np.ndarray, count: int, exclude=()) -> list[tuple[int, ...]]:
    """Up to ``count`` distinct viable leader sets of ``k`` slots ranked by ``score`` (validated
    input as :func:`greedy_leaders`): the greedy set, then each next one with the previous set's
    weakest leader moved behind every other slot. Slots in ``exclude`` are never chosen; fewer
    sets come back when the others do not span R^d or no new set comes out."""
    keep = np.setdiff1d(np.arange(len(r)), np.asarray(exclude, dtype=int))
    s = np.asarray(score, dtype=np.float64)[keep]
    behind = float(np.ptp(s)) + 1.0
    out: list[tuple[int, ...]] = []
    for _ in range(count):
        try:
            local = greedy_leaders(r[keep], k, s)
        except FormationError:
            break
        cand = tuple(int(keep[i]) for i in local)
        if cand in out:
            break
        out.append(cand)
        s = s.copy()
        s[min(local, key=lambda i: s[i])] -= behind
    return out


def viable_role_permutations(nominal) -> list[tuple[int, ...]]:
    """Every permutation ``pi`` with ``nominal[list(pi)]`` in the affine image of ``nominal``.

    The affine symmetry group of the shape (Theorem 2), identity first, then lexicographic.
    Agent i holding slot ``pi[i]`` means ``r[pi[i]] = T r[i] + c`` for one affine map (T, c).

    An affine map that sends the slot set onto itself fixes its centroid and its covariance, so
    after whitening (centre, then ``C^(-1/2)``) it is an orthogonal map: it keeps every slot's
    norm and every inner product. The map is fixed by the images of d linearly independent
    slots; those are taken from the rarest norm shells, and their images are searched depth
    first among the slots of the same norm whose inner products agree. Each surviving map is
    checked on all slots (a k-d tree) in the original coordinates. For a shape without
    symmetry this is one candidate; for a regular n-gon about 2n: no enumeration of n!/(n-d-1)!
    tuples, so 100 agents take milliseconds.
    """
    r = _checks.points(nominal, "nominal")
    n, d = r.shape
    if n < d + 1 or affine_rank(r) < d + 1:
        raise FormationError(f"nominal: the slots do not affinely span R^{d}; symmetries are undefined")
    mean = r.mean(axis=0)
    centred = r - mean
    w, v = np.linalg.eigh(centred.T @ centred / n)
    y = centred @ (v / np.sqrt(w)) @ v.T  # whitened: unit covariance
    norms = np.linalg.norm(y, axis=1)
    tol = 1e-5 * max(float(norms.max()), 1.0)  # looser than the final check: never prunes a symmetry
    shell = np.abs(norms[:, None] - norms[None, :]) < tol
    order = sorted(range(n), key=lambda i: (int(shell[i].sum()), -norms[i]))
    basis: list[int] = []
    for i in order:  # d well-conditioned directions, rarest shells first
        q = np.linalg.qr(y[basis].T)[0] if basis else np.zeros((d, 0))
        if np.linalg.norm(y[i] - q @ (q.T @ y[i])) > 1e-3 * norms.max():
            basis.append(i)
            if len(basis) == d:
                break
    if len(basis) < d:  # numerically flat after whitening (extreme coordinates): no map to search
        return [tuple(range(n))]
    gram = y[basis] @ y[basis].T
    options = [np.flatnonzero(shell[b]) for b in basis]
    pbar = np.hstack([r, np.ones((n, 1))])
    frame = np.vstack([pbar[basis], np.append(mean, 1.0)])  # d slots and the (fixed) centroid
    tree = cKDTree(r)
    scale = float(np.max(np.linalg.norm(centred, axis=1)))
    perms: set[tuple[int, ...]] = set()

    def search(chosen: list[int]) -> None:
        k = len(chosen)
        if k == d:
            x = np.linalg.solve(frame, np.vstack([r[chosen], mean]))
            dist, slot = tree.query(pbar @ x)
            if np.all(dist < SYMMETRY_RTOL * scale) and len(set(slot.tolist())) == n:
                perms.add(tuple(int(s) for s in slot))
            return
        for j in options[k]:
            if j not in chosen and all(abs(y[j] @ y[c] - gram[k, m]) < tol for m, c in enumerate(chosen)):
                search(chosen + [int(j)])

    search([])
    identity = tuple(range(n))
    return [identity] + sorted(perms - {identity})


def reexpress(A, b, nominal, perm_old, perm_new) -> tuple[np.ndarray, np.ndarray]:
    """Re-express the maneuver ``(A, b)`` for a new role assignment without position jumps.

    With the old roles agent i is at ``A r[perm_old[i]] + b``. If ``r[perm_old] = r[perm_new] T^T
    + c`` (the two assignments differ by a symmetry), the same positions are
    ``A2 r[perm_new[i]] + b2`` with ``A2 = A T`` and ``b2 = A c + b`` (docs/design.md section 3,
    written with T the map from the new labelling to the old). ``A`` may be singular.
    """
    r = _checks.points(nominal, "nominal")
    n, d = r.shape
    a = np.asarray(A, dtype=np.float64)
    bb = np.asarray(b, dtype=np.float64)
    if a.shape != (d, d) or not np.all(np.isfinite(a)):
        raise FormationError(f"A: expected a finite ({d}, {d}) matrix, got {np.asarray(A)!r}")
    if bb.shape != (d,) or not np.all(np.isfinite(bb)):
        raise FormationError(f"b: expected {d} finite numbers, got {np.asarray(b)!r}")
    p_old = _checks.permutation(perm_old, n, "perm_old")
    p_new = _checks.permutation(perm_new, n, "perm_new")
    t, c, residual = fit_affine(r[list(p_new)], r[list(p_old)])
    scale = float(np.max(np.linalg.norm(r - r.mean(axis=0), axis=1)))
    if residual > 1e-6 * scale:
        raise FormationError(
            f"perm_new = {list(p_new)} is not an affine relabelling of perm_old = {list(p_old)} "
            f"(misfit {residual:.3g}): the formation would have to jump"
        )
    return a @ t, a @ c + bb
