import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rhf_opt.plan import _keyframes as shape_keys


@settings(max_examples=30, deadline=None)
@given(st.sampled_from([2, 3]), st.integers(0, 2**31 - 1))
def test_keyframes_stay_within_the_scale(d, seed):
    rng = np.random.default_rng(seed)
    q = 3
    params = {
        "left": rng.normal(0, 2, (q, shape_keys.n_angles(d))),
        "stretch": rng.normal(0, 4, (q, d)),
        "right": rng.normal(0, 2, (q, shape_keys.n_angles(d))),
    }
    keys = np.asarray(shape_keys.keyframe_matrices(jax.tree_util.tree_map(jnp.asarray, params), jnp.array([0.5, 1.5])))
    sv = np.linalg.svd(keys, compute_uv=False)
    assert np.all(sv >= 0.5 - 1e-9) and np.all(sv <= 1.5 + 1e-9)
    assert np.all(np.linalg.det(keys) > 0)  # never a reflection
    back = shape_keys.keyframe_matrices(
        jax.tree_util.tree_map(jnp.asarray, shape_keys.keyframe_params(keys, (0.5, 1.5))), jnp.array([0.5, 1.5])
    )
    np.testing.assert_allclose(np.asarray(back), keys, atol=1e-6)  # params() inverts keys()


def test_keyframe_gradient_matches_finite_differences_at_identity_and_away():
    """At the identity (where the polar parametrization is degenerate) and at a random keyframe:
    the gradient is finite and agrees with central differences of the same function."""
    scale = jnp.array([0.5, 1.5])
    weights = jnp.asarray(np.random.default_rng(3).normal(size=(1, 3, 3)))
    f = lambda p: jnp.sum(weights * shape_keys.keyframe_matrices(p, scale) ** 2)  # noqa: E731
    rng = np.random.default_rng(0)
    turned = np.linalg.qr(rng.normal(size=(3, 3)))[0] @ np.diag([0.7, 1.1, 1.3])
    turned *= np.sign(np.linalg.det(turned))
    for start in (np.eye(3), turned):
        p = jax.tree_util.tree_map(jnp.asarray, shape_keys.keyframe_params(start[None], (0.5, 1.5)))
        g = jax.grad(f)(p)
        for name in p:
            flat, grad = np.asarray(p[name]).ravel(), np.asarray(g[name]).ravel()
            assert np.all(np.isfinite(grad)), name
            for i in range(len(flat)):
                h = 1e-6
                up, down = flat.copy(), flat.copy()
                up[i] += h
                down[i] -= h
                at = lambda x: f({**p, name: jnp.asarray(x.reshape(np.shape(p[name])))})  # noqa: E731, B023
                assert float(grad[i]) == pytest.approx(float(at(up) - at(down)) / (2 * h), abs=1e-6), (name, i)
