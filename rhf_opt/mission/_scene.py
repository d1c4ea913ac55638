"""A mission as a compiled computation sees it: the static (hashable) numbers that shape the
program, and the arrays that flow through it (pytrees: batch them, differentiate them). Gains and
limits are arrays, so missions that differ only in them share one compilation."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._environment import Environment
from ._mission import Mission


class Config(NamedTuple):
    """The static (hashable) part of a mission that shapes the compiled rollout."""

    n: int
    d: int
    steps: int
    dt: float
    maneuver: str


class AgentParams(NamedTuple):
    """The agent model's numbers (:mod:`rhf_opt.simulation`), traced: 0-d arrays (or arrays that
    broadcast against the loop's (n, d[, B]) states)."""

    kp_leader: jax.Array
    kv_leader: jax.Array
    kp_follower: jax.Array
    kv_follower: jax.Array
    max_speed: jax.Array
    max_accel: jax.Array


@dataclasses.dataclass(frozen=True)
class Scene:
    """The array part of a mission (a pytree; batch it to vary the shape scale or the forest)."""

    nominal: jax.Array  # (n, d)
    waypoints: jax.Array  # (W, d)
    environment: Environment
    agent: AgentParams


jax.tree_util.register_dataclass(Scene, data_fields=["nominal", "waypoints", "environment", "agent"], meta_fields=[])


def config(mission: Mission) -> Config:
    """The mission's :class:`Config`."""
    return Config(mission.n, mission.d, mission.steps, mission.dt, mission.maneuver)


def scene(mission: Mission, dtype=None) -> Scene:
    """The mission's :class:`Scene` as JAX arrays of ``dtype`` (default JAX's default float)."""
    dtype = dtype or jnp.result_type(float)
    cast = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    g, v = mission.gains, mission.vehicle
    agent = AgentParams(*map(cast, (g.kp_leader, g.kv_leader, g.kp_follower, g.kv_follower, v.max_speed, v.max_accel)))
    return Scene(
        cast(mission.nominal), cast(mission.waypoints), jax.tree_util.tree_map(cast, mission.environment), agent
    )
