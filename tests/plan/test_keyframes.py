import jax
import jax.numpy as jnp
import numpy as np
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


def test_keyframe_gradient_is_finite_at_identity():
    p = jax.tree_util.tree_map(jnp.asarray, shape_keys.keyframe_params(np.eye(3)[None], (0.5, 1.5)))
    g = jax.grad(lambda p: jnp.sum(shape_keys.keyframe_matrices(p, jnp.array([0.5, 1.5])) ** 2))(p)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(g))
