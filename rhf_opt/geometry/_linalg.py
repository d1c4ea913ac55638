"""Solve small symmetric positive definite systems in plain array operations.

jaxlib 0.10's batched CPU LAPACK kernels (SVD, Cholesky, LU, ...) split their batch over XLA's
intra-op thread pool and block until it is done; two computations doing so at once (the
optimizer's fits run two at a time) can occupy every thread of the pool and wait forever for
each other (observed: ``rhf-opt compare problems/lattice50.toml`` hanging in
``jax::ParallelBatchMap`` under ``lapack_dgesdd_ffi``). The rollout's least-squares problems have
d + 1 <= 4 unknowns, so an unrolled Cholesky factorization is as cheap and never calls LAPACK.
"""

from __future__ import annotations

import jax.numpy as jnp


def spd_solve(g, b):
    """g^{-1} b for symmetric positive definite g (..., c, c) and b (..., c, m), c small (the
    factorization is unrolled: c^3 / 6 scalar steps). Traceable, batched over leading axes."""
    c = g.shape[-1]
    low = [[None] * c for _ in range(c)]
    for j in range(c):
        low[j][j] = jnp.sqrt(g[..., j, j] - sum(low[j][k] ** 2 for k in range(j)))
        for i in range(j + 1, c):
            low[i][j] = (g[..., i, j] - sum(low[i][k] * low[j][k] for k in range(j))) / low[j][j]
    y = []  # L y = b
    for i in range(c):
        y.append((b[..., i, :] - sum(low[i][k][..., None] * y[k] for k in range(i))) / low[i][i][..., None])
    x = [None] * c  # L^T x = y
    for i in reversed(range(c)):
        x[i] = (y[i] - sum(low[k][i][..., None] * x[k] for k in range(i + 1, c))) / low[i][i][..., None]
    return jnp.stack(x, -2)


def least_squares(a, b):
    """argmin_x |a x - b| for a (..., m, c) of full column rank and b (..., m, q), by the normal
    equations (a^T a) x = a^T b: for well-conditioned a (centred, scaled coordinates) as accurate
    as the pseudo-inverse to ~cond(a)^2 eps."""
    at = jnp.swapaxes(a, -1, -2)
    return spd_solve(at @ a, at @ b)
