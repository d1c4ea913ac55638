"""What a fit, a search and every result are scored by: the mission's context and weighted terms, the
constraints of the augmented Lagrangian, the plan being varied and which of its parts are free.
Its static fields shape the compiled functions (one compilation per mission shape); changing the
traced ones does not recompile."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from .._persistent_jit import persistent_jit
from ..mission._mission import Mission
from ..plan._initial import keyframe_anchors
from ..plan._plan import Plan, as_arrays
from ..score._context import Context, context
from ..score._objective import Objective, objective, terms_of
from ..simulation._rollout import run_rollout
from ._options import Options

#: The safety constraints of the augmented Lagrangian (objective terms; "late" is the arrival
#: after the horizon).
AL_CONSTRAINTS = ("separation", "clearance", "limits", "late")


@dataclasses.dataclass(frozen=True)
class FitProblem:
    """A fit's inputs: static fields (what shapes the compiled functions: one compilation per
    mission shape) and traced ones (the mission's numbers, the weights, the multipliers, which
    variables are free: changing them does not recompile)."""

    # static
    constrained: tuple[str, ...]  # the constraint terms evaluated (AL_CONSTRAINTS less "late" and no-ops)
    shaped: bool  # the shape keyframes are variables
    anchors: tuple[float, ...] | None  # keyframes at these fractional waypoint indices (None: prescribed times)
    switched: bool  # the plan has switches
    smoothing: float  # s: the role blending the gradients see
    min_transition: float
    switch_edge: float
    # traced
    ctx: Context
    objective: Objective
    base: Plan
    scale: jax.Array  # (2,): bounds on the keyframes' singular values
    multipliers: jax.Array  # (C,), C = len(constrained) + 1
    penalties: jax.Array  # (C,)
    free: jax.Array  # (2,): 1 where the shape / the switches are variables, 0 where held


_STATIC = ["constrained", "shaped", "anchors", "switched", "smoothing", "min_transition", "switch_edge"]
jax.tree_util.register_dataclass(
    FitProblem,
    data_fields=[f.name for f in dataclasses.fields(FitProblem) if f.name not in _STATIC],
    meta_fields=_STATIC,
)


def fit_problem(
    mission: Mission, plan: Plan, options: Options, *, free_shape: bool = False, free_switches: bool = False
) -> FitProblem:
    """The fit of ``plan`` on ``mission`` (multipliers 0, penalties at ``options.fit.initial_penalty``)."""
    env = mission.environment
    obstacles = env.n_obstacles > 0 or env.grid.size > 0 or mission.d == 3  # 3D: the floor and ceiling
    constrained = tuple(c for c in AL_CONSTRAINTS if c != "late" and (c != "clearance" or obstacles))
    anchors = None if mission.keyframes else tuple(keyframe_anchors(mission).tolist())
    f = lambda x: jnp.asarray(x, jnp.result_type(float))  # noqa: E731
    c = len(constrained) + 1
    return FitProblem(
        constrained=constrained,
        shaped=mission.optimize_shape,
        anchors=anchors,
        switched=plan.n_segments > 1,
        smoothing=options.fit.switch_smoothing,
        min_transition=options.fit.min_transition,
        switch_edge=options.fit.switch_edge,
        ctx=context(mission),
        objective=objective(mission),
        base=as_arrays(plan),
        scale=f(mission.scale),
        multipliers=jnp.zeros(c),
        penalties=jnp.full(c, options.fit.initial_penalty),
        free=f([float(free_shape), float(free_switches)]),
    )


def scored_terms(problem: FitProblem) -> tuple[str, ...]:
    """The terms a fit's scores read: the objective's and the constraints'."""
    return tuple(dict.fromkeys(problem.objective.names + problem.constrained))


def measures(problem: FitProblem, plan, terms):
    """The objective J and the violation measures g (C,) (m, m/s, s; 0 when the constraint holds)
    from the :func:`scored_terms` of ``plan``."""
    j = problem.objective.total(terms)
    eps = 1e-6  # sqrt of a squared shortfall, smooth at 0
    g = [jnp.sqrt(terms[c] + eps * eps) - eps for c in problem.constrained]
    return j, jnp.stack(g + [jax.nn.relu(plan.waypoint_times[-1] - problem.ctx.horizon + 0.25)])


def trajectory_measures(plan, traj, problem: FitProblem):
    """:func:`measures` of a stored trajectory."""
    return measures(problem, plan, terms_of(problem.ctx, scored_terms(problem), plan, traj))


@persistent_jit
def hard_score(problem: FitProblem, plan: Plan):
    """Hard-switch rollout, J and g of a plan: the one compiled scorer of a mission shape (fits'
    checkpoints and every result)."""
    traj = run_rollout(problem.ctx.cfg, problem.ctx.scene, plan)
    return (traj, *trajectory_measures(plan, traj, problem))


def hard_rank(problem: FitProblem, plan: Plan, tol: float) -> tuple[bool, float]:
    """The order in which fits keep plans: constraints met (every g within ``tol``) before unmet,
    then the hard-switch objective; a non-finite score last."""
    _, j, g = hard_score(problem, plan)
    j, worst = float(j), float(jnp.max(g))
    if not (math.isfinite(j) and math.isfinite(worst)):
        return (True, math.inf)  # never the best seen (NaN > tol is False: it would read as met)
    return (worst > tol, j)
