"""Equilibrium stress matrices and the follower map they induce.

Conventions (docs/design.md section 2): a stress matrix ``Omega`` (n, n) has ``Omega_ij = -w_ij`` on an
edge, ``Omega_ii = sum_j w_ij`` and zeros elsewhere, so that ``Omega @ [r, 1] = 0`` at the nominal
configuration ``r``. Followers are localized by ``p_F = -inv(Omega_FF) Omega_FL p_L``.

Two kinds are built:

* ``"directed"`` (Lin et al. 2016): each agent with in-neighbours solves its own weights, the
  minimum-norm solution of ``sum_j w_ij (r_j - r_i) = 0, sum_j w_ij = 1``. Rows of agents with no
  in-neighbours (leaders) are zero. With only leaders as in-neighbours (the power-centric
  topology) ``Omega_FF = I``.
* ``"undirected"`` (Zhao 2018): one symmetric weight per edge. Among all equilibrium stresses we
  pick the one maximizing the smallest eigenvalue of ``Omega`` restricted to the orthogonal
  complement of ``range([r, 1])`` (the stress is then PSD of rank n-d-1), found by a small
  log-det barrier interior-point method, and normalize the edge weights to unit 2-norm.
"""

from __future__ import annotations

from collections import defaultdict

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import FormationError
from . import _checks
from ._affine import SPAN_RTOL, affine_rank
from ._linalg import spd_solve

#: Condition number of Omega_FF above which it is treated as singular.
SINGULAR_COND = 1e12


def _pbar(r: np.ndarray) -> np.ndarray:
    return np.hstack([r, np.ones((len(r), 1))])


def _normalized(anchors, points):
    """Both centred and scaled on the anchors (a scale-free rank test and conditioning), in
    homogeneous coordinates [x, 1]."""
    xp = jnp if isinstance(anchors, jax.Array) else np
    centre = anchors.mean(0)
    scale = xp.maximum(xp.abs(anchors - centre).max(), 1e-300)

    def bar(x):
        return xp.concatenate([(x - centre) / scale, xp.ones((x.shape[0], 1), x.dtype)], 1)

    return bar(anchors), bar(points)


def barycentric_weights(anchors, points):
    """The minimum-norm affine coordinates w (m, k) of ``points`` (m, d) in ``anchors`` (k, d):
    ``w @ anchors = points`` and each row sums to 1 (where the anchors affinely span R^d; the
    least-squares fit elsewhere). These are the directed stress's weights of an agent whose
    in-neighbours are the anchors. NumPy or JAX (traceable: leader sets can be ``vmap``-ed)."""
    a, p = _normalized(anchors, points)
    if not isinstance(anchors, jax.Array):
        return p @ np.linalg.pinv(a)
    # p pinv(a) = p (a^T a)^{-1} a^T without LAPACK (see rhf_opt.geometry.spd_solve); a spans here
    at = jnp.swapaxes(a, -1, -2)
    return jnp.swapaxes(spd_solve(at @ a, jnp.swapaxes(p, -1, -2)), -1, -2) @ at


def _directed(r: np.ndarray, edges) -> np.ndarray:
    n, d = r.shape
    heads: dict[int, list[int]] = defaultdict(list)
    for j, i in edges:
        heads[i].append(j)
    # Agents that listen to the same neighbours share one pseudo-inverse: the power-centric
    # topology then costs a single one for all followers.
    groups: dict[tuple[int, ...], list[int]] = defaultdict(list)
    for i, nbrs in heads.items():
        groups[tuple(sorted(nbrs))].append(i)
    omega = np.zeros((n, n))
    for nbrs, agents in groups.items():
        sv = np.linalg.svd(_normalized(r[list(nbrs)], r[agents])[0], compute_uv=False)
        if len(nbrs) < d + 1 or sv[-1] <= SPAN_RTOL * sv[0]:
            raise FormationError(
                f"agent {agents[0]}: its in-neighbours {list(nbrs)} do not affinely span R^{d}, "
                f"so its stress weights are not determined (it needs at least {d + 1} "
                "affinely independent in-neighbours)"
            )
        w = barycentric_weights(r[list(nbrs)], r[agents])  # (len(agents), k)
        rows = np.asarray(agents)
        omega[np.ix_(rows, list(nbrs))] = -w
        omega[rows, rows] = w.sum(axis=1)
    return omega


def _incidence_stresses(r: np.ndarray, edges) -> tuple[np.ndarray, np.ndarray]:
    """Equilibrium matrix (n*d, m) and per-edge unit stress matrices (m, n, n)."""
    n, d = r.shape
    m = len(edges)
    eq = np.zeros((n * d, m))
    unit = np.zeros((m, n, n))
    for k, (i, j) in enumerate(edges):
        eq[i * d : (i + 1) * d, k] = r[j] - r[i]
        eq[j * d : (j + 1) * d, k] = r[i] - r[j]
        unit[k, i, i] = unit[k, j, j] = 1.0
        unit[k, i, j] = unit[k, j, i] = -1.0
    return eq, unit


def _logdet_pd(x: np.ndarray) -> float:
    """log det of a symmetric matrix, or -inf when it is not positive definite."""
    try:
        return 2.0 * float(np.sum(np.log(np.diag(np.linalg.cholesky(x)))))
    except np.linalg.LinAlgError:
        return -np.inf


def _max_min_eig(mats: np.ndarray, tol: float = 1e-10, max_newton: int = 60) -> tuple[np.ndarray, float]:
    """Maximize lambda_min(sum_k c_k M_k) subject to trace(sum_k c_k M_k) = 1.

    A primal log-det barrier method on (c, s): maximize ``t s + log det(M(c) - s I)`` with Newton
    steps on the equality-constrained problem, t growing tenfold until the duality gap p/t is
    under ``tol``. Returns the maximizer c and the optimal value.
    """
    q, p, _ = mats.shape
    a = np.trace(mats, axis1=1, axis2=2)
    c = a / (a @ a)
    s = np.linalg.eigvalsh(np.tensordot(c, mats, 1))[0] - 1.0
    eye = np.eye(p)
    t = 1.0
    while True:
        for _ in range(max_newton):
            x = np.tensordot(c, mats, 1) - s * eye
            xi = np.linalg.inv(x)
            xm = np.einsum("ab,kbc->kac", xi, mats)  # X^-1 M_k
            g = np.concatenate([np.einsum("kaa->k", xm), [t - np.trace(xi)]])
            h = np.empty((q + 1, q + 1))
            h[:q, :q] = -np.einsum("kab,lba->kl", xm, xm)
            h[:q, q] = h[q, :q] = np.einsum("kab,ba->k", xm, xi)
            h[q, q] = -np.trace(xi @ xi)
            # KKT system of the concave maximization with the linear constraint [a, 0] . dx = 0.
            kkt = np.zeros((q + 2, q + 2))
            kkt[: q + 1, : q + 1] = -h
            kkt[: q + 1, q + 1] = kkt[q + 1, : q + 1] = np.concatenate([a, [0.0]])
            step = np.linalg.lstsq(kkt, np.concatenate([g, [0.0]]), rcond=None)[0][: q + 1]
            decrement = float(g @ step)
            if decrement / 2 < 1e-12:
                break
            f0 = t * s + _logdet_pd(x)
            alpha = 1.0
            while alpha > 1e-12:
                c1, s1 = c + alpha * step[:q], s + alpha * step[q]
                f1 = t * s1 + _logdet_pd(np.tensordot(c1, mats, 1) - s1 * eye)
                if f1 >= f0 + 0.25 * alpha * decrement:
                    c, s = c1, s1
                    break
                alpha *= 0.5
            else:
                break
        if p / t < tol:
            return c, float(s)
        t *= 10.0


def _undirected(r: np.ndarray, edges) -> np.ndarray:
    n, d = r.shape
    if n < d + 2:
        raise FormationError(f"an undirected stress of rank n-d-1 needs at least d+2 = {d + 2} agents, got {n}")
    if affine_rank(r) < d + 1:
        raise FormationError(f"nominal: the agents do not affinely span R^{d}")
    eq, unit = _incidence_stresses(r, edges)
    u, sv, vt = np.linalg.svd(eq, full_matrices=True)
    rank = int(np.sum(sv > 1e-10 * max(sv[0], 1e-300))) if sv.size else 0
    basis = vt[rank:].T  # (m, q) basis of the equilibrium stresses
    if basis.shape[1] == 0:
        raise FormationError(
            "no nonzero equilibrium stress exists on these edges (the graph is too sparse, e.g. a "
            "tree, or not universally rigid): add edges"
        )
    qfull, _ = np.linalg.qr(_pbar(r), mode="complete")
    comp = qfull[:, d + 1 :]  # (n, n-d-1) orthonormal complement of range([r, 1])
    omegas = np.tensordot(basis.T, unit, 1)  # (q, n, n)
    mats = np.einsum("ai,kab,bj->kij", comp, omegas, comp)
    if np.allclose(np.trace(mats, axis1=1, axis2=2), 0.0, atol=1e-12):
        raise FormationError("every equilibrium stress on these edges is indefinite: no PSD stress exists")
    c, margin = _max_min_eig(mats)
    if margin <= 1e-9:
        raise FormationError(
            "no positive semidefinite stress of rank n-d-1 exists on these edges (best margin "
            f"{margin:.3g}): the graph is not universally rigid for this configuration"
        )
    w = basis @ c
    w /= np.linalg.norm(w)
    return np.tensordot(w, unit, 1)


def stress_matrix(nominal, edges, kind: str = "directed") -> np.ndarray:
    """Equilibrium stress matrix of ``nominal`` (n, d) on ``edges``.

    Args:
        nominal: (n, d) nominal configuration, d in {2, 3}.
        edges: for ``kind="directed"``, pairs ``(j, i)`` meaning agent i listens to agent j
            (tail j, head i); for ``kind="undirected"``, unordered pairs.
        kind: ``"directed"`` (Lin 2016, per-agent minimum-norm weights summing to one) or
            ``"undirected"`` (Zhao 2018, symmetric PSD of rank n-d-1, max-min-eigenvalue,
            edge weights of unit 2-norm).

    Returns:
        Omega (n, n) with ``Omega @ [nominal, 1] = 0`` and zeros off the edges.
    """
    r = _checks.points(nominal, "nominal")
    if kind not in ("directed", "undirected"):
        raise FormationError(f"kind = {kind!r}: expected 'directed' or 'undirected'")
    e = _checks.edge_list(edges, len(r), directed=kind == "directed")
    if not e:
        raise FormationError("edges: is empty; a stress needs at least one edge")
    return stress_on_edges(r, e, kind)


def stress_on_edges(r: np.ndarray, edges, kind: str) -> np.ndarray:
    """:func:`stress_matrix` on validated input (finite (n, d) r, valid non-empty edges)."""
    return _directed(r, edges) if kind == "directed" else _undirected(r, edges)


def stability_margin(omega_ff: np.ndarray) -> float:
    """min Re eig of the follower block normalized by its diagonal, ``diag(gamma)^-1 Omega_FF``.

    Positive means the followers' law (docs/design.md section 4) is exponentially stable.
    """
    gamma = np.diag(omega_ff)
    if omega_ff.size == 0:
        return float("inf")
    if np.any(gamma == 0):
        return float("-inf")
    return float(np.min(np.linalg.eigvals(omega_ff / gamma[:, None]).real))


def follower_map(stress, leaders) -> np.ndarray:
    """Follower map ``W = -inv(Omega_FF) @ Omega_FL`` (n_f, n_l), so that ``p_F = W @ p_L``.

    Followers are the agents not in ``leaders``, in ascending order; the columns of W follow
    ``leaders`` in the order given. Raises ``FormationError`` when Omega_FF is singular or
    ``det(Omega_FF) <= 0`` (the paper's constraint), reporting det and the stability margin.
    """
    try:
        omega = np.asarray(stress, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise FormationError(f"stress: cannot read as a numeric array ({exc})") from None
    if omega.ndim != 2 or omega.shape[0] != omega.shape[1]:
        raise FormationError(f"stress: expected a square (n, n) matrix, got shape {omega.shape}")
    if not np.all(np.isfinite(omega)):
        i, j = map(int, np.argwhere(~np.isfinite(omega))[0])
        raise FormationError(f"stress[{i}, {j}] = {omega[i, j]} is not finite")
    return localization_map(omega, _checks.indices(leaders, omega.shape[0], "leaders"))


def localization_map(omega: np.ndarray, lead: tuple[int, ...]) -> np.ndarray:
    """:func:`follower_map` on validated input (finite square omega, distinct in-range leaders)."""
    n = omega.shape[0]
    lead_set = set(lead)
    fol = [i for i in range(n) if i not in lead_set]
    if not fol:
        return np.zeros((0, len(lead)))
    off = omega[np.ix_(fol, fol)]
    for i in fol:
        if not np.any(omega[i]):
            raise FormationError(f"follower {i} has no in-neighbours (its stress row is zero)")
    det = float(np.linalg.det(off))
    try:
        inv = np.linalg.inv(off)
        cond = np.linalg.norm(off, 1) * np.linalg.norm(inv, 1)
    except np.linalg.LinAlgError:
        cond = np.inf
    if not cond < SINGULAR_COND:
        raise FormationError(
            f"Omega_FF is singular (det = {det:.3g}, stability margin {stability_margin(off):.3g}) "
            f"for leaders {list(lead)}: the followers are not localizable"
        )
    if det <= 0:
        raise FormationError(
            f"det(Omega_FF) = {det:.3g} <= 0 (stability margin {stability_margin(off):.3g}) for "
            f"leaders {list(lead)}: the paper's constraint det(Omega_FF) > 0 fails"
        )
    return -inv @ omega[np.ix_(fol, list(lead))]
