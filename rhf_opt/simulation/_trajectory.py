"""The trajectory type: what a rollout (or a closed-loop flight) hands to the measures."""

from __future__ import annotations

import dataclasses

import jax


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A rollout on the grid t = 0, dt, ..., steps*dt (T = steps + 1 samples)."""

    t: jax.Array  # (T,)
    positions: jax.Array  # (T, n, d)
    velocities: jax.Array  # (T, n, d)
    accelerations: jax.Array  # (T, n, d); the last sample repeats the one before
    references: jax.Array  # (T, n, d)
    reference_velocities: jax.Array  # (T, n, d)
    leader_mask: jax.Array  # (T, n): 1 for a leader (hard roles of the active segment)
    slots: jax.Array  # (T, n) int: slot held by each agent
    segment: jax.Array  # (T,) int: active segment
    heading: jax.Array  # (T, 2): unit horizontal direction of travel
    shape: jax.Array  # (T, d, d): the plan's shape part S(t) (or A(t) for free maneuvers)
    formation_error: jax.Array  # (T, n): |p_i - sum_j w_ij p_j| (0 for leaders); the last sample repeats


jax.tree_util.register_dataclass(
    Trajectory, data_fields=[f.name for f in dataclasses.fields(Trajectory)], meta_fields=[]
)
