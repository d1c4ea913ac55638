"""Have XLA:CPU compute an intermediate array once and store it.

XLA fuses cheap producers (gathers, spline arithmetic, small tables built from iotas and
compares) into every consumer, and XLA:CPU drops ``jax.lax.optimization_barrier`` before
fusion. An array read by several consumers, by a stencil or through a broadcast is then
recomputed in each: the references' route and heading were evaluated about ten times per grid
point and the role table once per element of the blend (the single forward rollout measured
10-25% faster with them stored). A product with the identity is a dot, which XLA:CPU neither
fuses with its operands nor folds, and it is exact for finite values.
"""

from __future__ import annotations

import jax.numpy as jnp


def computed_once(x):
    """``x`` (..., k) unchanged (exact for finite entries), computed once (module docstring; for
    k >= 2: XLA turns a 1 x 1 identity into a multiplication)."""
    return jnp.matmul(x, jnp.eye(x.shape[-1], dtype=x.dtype))
