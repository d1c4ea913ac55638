import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st


@settings(max_examples=20)
@given(st.integers(1, 5), st.integers(2, 6), st.integers(0, 2**31 - 1))
def test_materialize_is_exact_and_stays_a_dot(rows, k, seed):
    from rhf_opt._xla import computed_once

    x = jnp.asarray(np.random.default_rng(seed).normal(scale=1e3, size=(rows, 3, k)))
    np.testing.assert_array_equal(np.asarray(jax.jit(computed_once)(x)), np.asarray(x))
    # the mechanism: XLA keeps the product with the identity as a dot (else nothing is stored)
    assert " dot(" in jax.jit(lambda y: computed_once(jnp.sin(y)) * 2).lower(x).compile().as_text()
