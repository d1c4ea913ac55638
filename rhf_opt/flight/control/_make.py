"""The controllers by name, built for a mission."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from ...errors import MissionError
from ...mission._environment import signed_distance
from ...mission._mission import Mission
from ._osqp import LinearMPC
from ._pd import PDTracker
from ._protocol import Controller
from ._settings import CasadiSettings

#: The controllers :func:`make_controller` builds (``rhf-opt simulate --controller``).
CONTROLLERS = ("osqp", "casadi", "casadi_rti", "pd")


def floor_altitude(mission: Mission) -> float:
    """The lowest altitude an MPC lets a drone's centre plan for: its body ``safety_margin`` above
    the floor, the margin the planner and the hard check keep."""
    return float(mission.environment.bounds[0]) + mission.vehicle.radius + mission.vehicle.safety_margin


#: One point's distance to the environment and its gradient, over points (m, d): compiled once
#: per environment shape, not per controller (the closed loop builds one per run and fallback).
_field = jax.jit(jax.vmap(jax.value_and_grad(lambda env, q: signed_distance(env, q), argnums=1), in_axes=(None, 0)))


def clearance_field(mission: Mission):
    """The MPCs' view of the obstacles (analytic and maps; the floor has its own rows): a function
    of points (m, d) returning their distance less the body radius and margin (m,) and its
    gradient (m, d); None when the mission has no obstacle."""
    env, v = mission.environment, mission.vehicle
    if env.n_obstacles == 0 and env.grid.size == 0:
        return None
    free = dataclasses.replace(env, bounds=np.array([-np.inf, np.inf]))
    need = v.radius + v.safety_margin

    def clearance(points):
        dist, grad = _field(free, np.asarray(points, dtype=np.float64))
        return np.asarray(dist) - need, np.asarray(grad)

    return clearance


def make_controller(name: str, mission: Mission, horizon: int = 20) -> Controller:
    """The controller ``name`` (one of :data:`CONTROLLERS`) for ``mission``'s drones, with an MPC
    horizon of ``horizon`` steps."""
    v, g, dt = mission.vehicle, mission.gains, mission.dt
    if name == "pd":
        return PDTracker(g.kp_leader, g.kv_leader, v.max_accel)
    # both MPCs keep the margin the planner and the hard check keep, in the separation's metric
    common = dict(
        separation=2 * v.radius + v.safety_margin, metric=mission.separation_metric, clearance=clearance_field(mission)
    )
    limits = (mission.n, mission.d, dt, horizon, v.max_speed, v.max_accel)
    if name == "osqp":
        return LinearMPC(*limits, floor=floor_altitude(mission), **common)
    if name in ("casadi", "casadi_rti"):
        from ._casadi import QuadrotorMPC  # CasADi's import is slow: only when asked for

        mode = "converged" if name == "casadi" else "rti"
        return QuadrotorMPC(
            *limits,
            settings=CasadiSettings(mode=mode),
            cylinders=mission.environment.cylinders,
            radius=v.radius,
            margin=v.safety_margin,
            **common,
        )
    raise MissionError(f"controller = {name!r}: expected one of {', '.join(CONTROLLERS)}")
