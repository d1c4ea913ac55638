"""What the objective's terms read of a mission, as one pytree: the static configuration, the
scene (with gates deepened for the clearance term) and the numbers the penalties use."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..mission._mission import Mission
from ..mission._scene import Config, Scene, config, scene
from ._neighbours import separation_pairs

#: The penalties aim this far (m) beyond the vehicle's safety_margin, so that the optimum of the
#: sampled, smoothed terms lands inside the hard constraint (:func:`rhf_opt.score.violations`),
#: not on its edge.
MARGIN_BUFFER = 0.02
#: The clearance term sees each gate's walls this much (m) deeper on both sides of the gate plane.
#: Inside a thin wall the true distance points along the wall's normal (pushing a drone back and
#: forth as it flies through); a deeper wall makes it point to the opening, which is what the
#: shape must squeeze towards. Conservative: clear of the deeper walls is clear of the real ones.
GATE_DEPTH = 0.5


@dataclasses.dataclass(frozen=True)
class Context:
    """The mission as the objective sees it. ``cfg`` is static (it shapes the compiled program);
    the rest is traced, so missions that differ only in these numbers share one compilation."""

    cfg: Config
    scene: Scene  # with the penalty environment (:func:`penalty_environment`)
    radius: jax.Array  # m: the vehicles' body radius
    comm_range: jax.Array  # m
    horizon: jax.Array  # s
    margin: jax.Array  # m: the gap the clearance and separation terms ask for
    metric: jax.Array  # (d,): the separation's coordinate scales (the vertical over the downwash)
    pairs: tuple[jax.Array, jax.Array]  # (P,), (P,): the agent pairs the separation watches


jax.tree_util.register_dataclass(
    Context, data_fields=["scene", "radius", "comm_range", "horizon", "margin", "metric", "pairs"], meta_fields=["cfg"]
)


def penalty_environment(mission: Mission):
    """The mission's environment as the clearance term sees it: gates deepened by GATE_DEPTH."""
    env = mission.environment
    offset = len(env.spheres) + len(env.cylinders)
    rows = [k - offset for k, name in enumerate(mission.obstacle_names) if name.endswith("(gate)")]
    if not rows:
        return env
    boxes = np.array(env.boxes, dtype=np.float64)
    boxes[rows, mission.d] += GATE_DEPTH  # half extent along the gate's normal
    return dataclasses.replace(env, boxes=boxes)


def context(mission: Mission, dtype=None) -> Context:
    """The mission's :class:`Context`, as JAX arrays of ``dtype`` (default JAX's default float)."""
    dtype = dtype or jnp.result_type(float)
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    sc = dataclasses.replace(scene(mission, dtype), environment=jax.tree_util.tree_map(f, penalty_environment(mission)))
    margin = mission.vehicle.safety_margin + MARGIN_BUFFER
    among = tuple(jnp.asarray(x, jnp.int32) for x in separation_pairs(mission, margin))
    return Context(
        config(mission),
        sc,
        f(mission.vehicle.radius),
        f(mission.comm_range),
        f(mission.horizon),
        f(margin),
        f(mission.separation_metric),
        among,
    )
