import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from rhf_opt._xla import computed_once


def _sines(wrap, x) -> float:
    """How many sines XLA's compiled program evaluates for ``sin(x)`` read by three consumers."""

    def program(y):
        z = wrap(jnp.sin(y))
        return z[2:] * z[1:-1] + 3.0 * z[:-2] + jnp.cumsum(z, 0)[2:]

    cost = jax.jit(program).lower(x).compile().cost_analysis()
    return (cost[0] if isinstance(cost, list) else cost)["transcendentals"]


@settings(max_examples=20)
@given(st.integers(1, 5), st.integers(2, 6), st.integers(0, 2**31 - 1))
def test_computed_once_is_exact(rows, k, seed):
    x = jnp.asarray(np.random.default_rng(seed).normal(scale=1e3, size=(rows, 3, k)))
    np.testing.assert_array_equal(np.asarray(jax.jit(computed_once)(x)), np.asarray(x))


def test_computed_once_is_computed_once():
    """XLA fuses the sine into each consumer (evaluating it again in each); through
    ``computed_once`` it is evaluated once per element and stored."""
    x = jnp.asarray(np.random.default_rng(0).normal(size=(64, 3)))
    assert _sines(lambda z: z, x) > x.size  # the premise: fused, recomputed
    assert _sines(computed_once, x) == x.size
