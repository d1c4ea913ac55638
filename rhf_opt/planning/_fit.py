"""The continuous phase: Adam through the rollout on an augmented Lagrangian of the safety
constraints, then an L-BFGS polish, from one start plan.

Gradients flow through a rollout with smoothed switches (``FitSettings.switch_smoothing``); every
point a fit keeps is judged by the hard-switch rollout. Everything a fit compiles is keyed on the
mission's shape (:class:`FitProblem`'s static fields), so every method and every start on a
mission share one compilation.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import scipy.optimize
from jax.flatten_util import ravel_pytree

from .._persistent_jit import persistent_jit
from ..mission._mission import Mission
from ..plan._plan import Plan, as_numpy
from ..simulation._rollout import run_rollout
from ._context import UNBOUNDED, RunContext
from ._options import Options
from ._problem import FitProblem, fit_problem, hard_rank, trajectory_measures
from ._variables import initial_variables, plan_of


def _lagrangian(theta, problem: FitProblem):
    """Augmented Lagrangian: the objective plus sum_c (lambda_c g_c + mu_c g_c^2 / 2) of the
    violation measures g_c. Returns (value, (J, g))."""
    plan = plan_of(theta, problem)
    j, g = trajectory_measures(plan, run_rollout(problem.ctx.cfg, problem.ctx.scene, plan, problem.smoothing), problem)
    return j + jnp.sum(problem.multipliers * g + 0.5 * problem.penalties * g * g), (j, g)


_plan_of = persistent_jit(plan_of)
_value_and_grad = persistent_jit(jax.value_and_grad(_lagrangian, has_aux=True))
_ADAM = optax.scale_by_adam()


@persistent_jit
def _adam_step(theta, state, grad, learning_rate):
    updates, state = _ADAM.update(grad, state, theta)
    return jax.tree_util.tree_map(lambda t, u: t - learning_rate * u, theta, updates), state


def fit_continuous(
    mission: Mission,
    plan: Plan,
    *,
    options: Options | None = None,
    seed: int = 0,
    free_shape: bool = True,
    free_switches: bool = True,
    jitter: bool = True,
    history=None,
    context: RunContext = UNBOUNDED,
) -> tuple[Plan, bool]:
    """Adam on the augmented Lagrangian (``options.fit.al_phases`` multiplier updates), then L-BFGS,
    on the leg durations and, where free, the shape keyframes (if the mission lets them change)
    and the switch and blend times. ``jitter`` starts the free keyframes a seeded 1e-3 off the
    plan's, which breaks the symmetric ties of a schedule's untouched nominal shape; a refinement
    of a point already found starts on it exactly, so it never returns a worse plan than its start.

    Returns the best plan seen (a met constraint set first, then the hard-switch objective) and
    whether the run was interrupted (Ctrl-C, or ``context.stop()`` turning True, polled each
    iteration); past ``context.deadline`` it returns the best plan so far, not interrupted.
    """
    options = options or Options()
    iterations = options.fit.iterations
    history = [] if history is None else history
    free_shape = free_shape and mission.optimize_shape
    problem = fit_problem(mission, plan, options, free_shape=free_shape, free_switches=free_switches)
    theta = initial_variables(plan, problem, mission.scale, np.random.default_rng(seed), jitter=free_shape and jitter)

    def key(th):
        return hard_rank(problem, _plan_of(th, problem), options.fit.violation_tol)

    best = (key(theta), theta)
    interrupted = False
    state = _ADAM.init(theta)
    last_gain = 0
    per_phase = max(1, math.ceil(iterations / options.fit.al_phases))
    try:
        for it in range(iterations):
            if context.past_deadline():
                break
            if context.stop():
                raise KeyboardInterrupt
            (value, (_, g)), grad = _value_and_grad(theta, problem)
            if not math.isfinite(float(value)):
                break  # a non-finite step: polish from the best point seen instead
            lr = options.fit.learning_rate * 0.5 * (1 + math.cos(math.pi * it / iterations))
            theta, state = _adam_step(theta, state, grad, lr)
            if (it + 1) % per_phase == 0 and it + 1 < iterations:  # method of multipliers
                problem = dataclasses.replace(
                    problem,
                    multipliers=problem.multipliers + problem.penalties * g,
                    penalties=problem.penalties * options.fit.penalty_growth,
                )
            if it % 10 == 9 or it == iterations - 1:
                k = key(theta)
                if k < best[0]:
                    if not k[0] and k[1] < best[0][1] - options.fit.stall_tol * abs(best[0][1]):
                        last_gain = it
                    best = (k, theta)
                history.append(
                    {
                        "iteration": it + 1,
                        "phase": "adam",
                        "smoothed_objective": float(value),
                        "objective": k[1],
                        "constraints_met": not k[0],
                    }
                )
                context.say(f"adam {it + 1}/{iterations}: objective {k[1]:.4f}")
                if not best[0][0] and it - last_gain >= options.fit.stall_iterations:
                    break  # constraints met and no gain for a while: on to the polish
        # L-BFGS polish of the final Lagrangian from the best point so far: SciPy's L-BFGS-B on the
        # value-and-gradient already compiled for Adam
        flat, unravel = ravel_pytree(best[1])
        first = len(history)

        def fun(x):
            (value, _), grad = _value_and_grad(unravel(jnp.asarray(x)), problem)
            return float(value), np.asarray(ravel_pytree(grad)[0], dtype=np.float64)

        def polish_step(intermediate_result):  # scipy passes the OptimizeResult by this name
            nonlocal best
            th = unravel(jnp.asarray(intermediate_result.x))
            k = key(th)
            if np.isfinite(k[1]) and k < best[0]:
                best = (k, th)
            history.append(
                {
                    "iteration": iterations + len(history) - first + 1,
                    "phase": "lbfgs",
                    "smoothed_objective": float(intermediate_result.fun),
                    "objective": k[1],
                    "constraints_met": not k[0],
                }
            )
            if context.stop():
                raise KeyboardInterrupt
            if context.past_deadline():
                raise StopIteration

        polish = {"maxiter": options.fit.polish_iterations, "maxfun": 2 * options.fit.polish_iterations}
        scipy.optimize.minimize(
            fun, np.asarray(flat, dtype=np.float64), jac=True, method="L-BFGS-B", callback=polish_step, options=polish
        )
    except KeyboardInterrupt:
        interrupted = True
    final = plan_of(best[1], problem)
    return as_numpy(final), interrupted
