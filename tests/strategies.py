"""Hypothesis strategies for formation geometry."""

import numpy as np
from hypothesis import assume
from hypothesis import strategies as st

from rhf_opt.geometry._affine import affine_rank


@st.composite
def configurations(draw, min_n=None, max_n=9, dims=(2, 3)):
    """A well-conditioned (n, d) configuration that affinely spans R^d."""
    d = draw(st.sampled_from(dims))
    n = draw(st.integers(min_value=min_n or d + 2, max_value=max_n))
    seed = draw(st.integers(0, 2**32 - 1))
    r = np.random.default_rng(seed).uniform(-3, 3, size=(n, d))
    s = np.linalg.svd(r - r.mean(0), compute_uv=False)
    assume(s[-1] > 0.3)
    return r


@st.composite
def leader_sets(draw, r, exact=False):
    """A leader set of r that affinely spans (size d+1 if ``exact``)."""
    n, d = r.shape
    k = d + 1 if exact else draw(st.integers(d + 1, n - 1))
    seed = draw(st.integers(0, 2**32 - 1))
    lead = tuple(sorted(np.random.default_rng(seed).choice(n, size=k, replace=False).tolist()))
    sub = r[list(lead)]
    assume(affine_rank(sub) == d + 1)
    # keep the leader simplex well conditioned so that float comparisons are meaningful
    s = np.linalg.svd(sub - sub.mean(0), compute_uv=False)
    assume(s[-1] > 0.2)
    return lead


@st.composite
def affine_maps(draw, d, singular=None):
    """A (A, b) pair; ``singular`` None draws both kinds."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(d, d))
    make_singular = draw(st.booleans()) if singular is None else singular
    if make_singular:
        u, s, vt = np.linalg.svd(a)
        s[draw(st.integers(1, d - 1)) :] = 0.0
        a = u @ np.diag(s) @ vt
    return a, rng.normal(size=d) * 5
