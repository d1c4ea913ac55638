"""A batch laid over every local device: a one-dimensional ``jax.sharding.Mesh`` whose ``"batch"``
axis each device scores its own slice of (``jax.shard_map``: plain GSPMD partitioning of the loop
measured 2x slower for the gradient). The same call uses one CPU, several GPUs, or a CPU split
into several XLA devices (``rhf_opt.runtime.configure``) unchanged; the batch is padded to a
multiple of the device count (repeating its last item) and the padding dropped from the result.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

BATCH = PartitionSpec("batch")
EVERY = PartitionSpec()


class Layout(NamedTuple):
    """A batch of ``size`` items over ``mesh``, padded to ``padded``."""

    mesh: Mesh
    size: int
    padded: int

    def batched(self, x, dtype=None):
        """``x`` (size, ...) padded and split over the devices (None stays None)."""
        if x is None:
            return None
        # padded in NumPy: an eager jnp.pad would be one more small compiled call per array
        x = np.asarray(x, dtype)
        pad = [(0, self.padded - self.size)] + [(0, 0)] * (x.ndim - 1)
        return jax.device_put(np.pad(x, pad, mode="edge"), NamedSharding(self.mesh, BATCH))

    def replicated(self, tree, dtype=None):
        """Every leaf of ``tree`` on every device (in ``dtype`` where given)."""
        put = lambda x: jax.device_put(np.asarray(x, dtype), NamedSharding(self.mesh, EVERY))  # noqa: E731
        return jax.tree_util.tree_map(put, tree)

    def unpadded(self, tree):
        """The result's leaves as NumPy arrays, the padding dropped."""
        return jax.tree_util.tree_map(lambda x: np.asarray(x)[: self.size], tree)


def layout(size: int) -> Layout:
    """The layout of a batch of ``size`` items over the local devices."""
    devices = jax.devices()
    return Layout(Mesh(np.array(devices), ("batch",)), size, -(-size // len(devices)) * len(devices))
