"""The continuous decision variables of a fit and the plan they describe.

A fit's variables ``theta`` are unconstrained: leg durations by softplus (at least 0.05 s), shape
keyframes as ``R(a) diag(s) R(b)`` with ``s`` within the mission's scale
(:func:`rhf_opt.plan.keyframe_matrices`), switch times as increasing fractional waypoint indices (a
softmax of gaps, so a switch may sit anywhere along the route and stays put on its leg as the
timing changes) and blend times by softplus (at least ``min_transition``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..plan._keyframes import keyframe_matrices, keyframe_params
from ..plan._plan import Plan, capped_blends

#: The shortest leg duration (s) a fit may choose.
MIN_LEG = 0.05


def held(x, free):
    """``x`` with its gradient multiplied by ``free`` (0 holds a variable, same value)."""
    return jax.tree_util.tree_map(lambda v: free * v + (1 - free) * jax.lax.stop_gradient(v), x)


def plan_of(theta: dict, problem) -> Plan:
    """The plan that the variables ``theta`` describe, on ``problem.base`` (a
    :class:`rhf_opt.planning.FitProblem`)."""
    base = problem.base
    dur = jax.nn.softplus(theta["legs"]) + MIN_LEG
    times = jnp.concatenate([jnp.zeros(1, dur.dtype), jnp.cumsum(dur)])
    plan = dataclasses.replace(base, waypoint_times=times)
    if problem.shaped:
        keys = keyframe_matrices(held(theta["keys"], problem.free[0]), problem.scale)
        if problem.anchors is None:
            at = base.shape_times
        else:
            index = jnp.arange(times.shape[0], dtype=times.dtype)
            at = jnp.interp(jnp.asarray(problem.anchors, times.dtype), index, times)
        plan = dataclasses.replace(plan, shape_keys=keys, shape_times=at)
    if problem.switched:
        w, edge = times.shape[0], problem.switch_edge
        frac = jnp.cumsum(jax.nn.softmax(held(theta["switch"], problem.free[1])))[:-1]
        index = edge + (w - 1 - 2 * edge) * frac
        switch = jnp.interp(index, jnp.arange(w, dtype=times.dtype), times)
        blends = problem.min_transition + jax.nn.softplus(held(theta["blend"], problem.free[1]))
        # a switch waits for the blend before it: a longer blend ends at the next switch
        plan = dataclasses.replace(plan, switch_times=switch, transitions=capped_blends(switch, blends))
    return plan


def _inv_softplus(x):
    return np.log(np.expm1(np.maximum(x, 1e-6)))


def initial_variables(plan: Plan, problem, scale, rng: np.random.Generator, *, jitter: bool) -> dict:
    """The variables of ``plan`` (the inverse of :func:`plan_of`); free keyframes start a little
    off the plan's (``jitter``: a seeded 1e-3 perturbation that breaks symmetric ties)."""
    times = np.asarray(plan.waypoint_times)
    theta = {"legs": _inv_softplus(np.diff(times) - MIN_LEG)}
    if problem.shaped:
        p = keyframe_params(plan.shape_keys, scale)
        theta["keys"] = {k: v + (1e-3 * rng.standard_normal(v.shape) if jitter else 0.0) for k, v in p.items()}
    if problem.switched:
        w, edge = len(times), problem.switch_edge
        index = np.interp(np.asarray(plan.switch_times), times, np.arange(w))
        frac = np.clip((index - edge) / (w - 1 - 2 * edge), 1e-6, 1 - 1e-6)
        gaps = np.maximum(np.diff(np.concatenate([[0.0], frac, [1.0]])), 1e-6)
        theta["switch"] = np.log(gaps)
        theta["blend"] = _inv_softplus(np.asarray(plan.transitions) - problem.min_transition)
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.result_type(float)), theta)
