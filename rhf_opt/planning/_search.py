"""The population search: CMA-ES on the hard-switch objective over each schedule's continuous
variables, every schedule's population scored together in one sharded batch of hard rollouts.

Each start plan (a discrete schedule: its leader sets and roles per segment) gets a lane of
CMA-ES (pycma's ``CMAEvolutionStrategy``, ask and tell) over the fit's variables
(:func:`rhf_opt.planning.plan_of`: leg durations, switch times, blend times, free shape
keyframes), each coordinate scaled by what a small change of it means (:data:`SCALES`). A
generation asks every lane for its population and scores all of them in one batch, on the
hard-switch rollout and what judges every result: feasible by the hard safety check first
(:func:`hard_violation`), then the objective; infeasible ones by their total violation.
After each round the worse half of the schedules is dropped (successive halving) and their lanes
restart on the survivors from the survivor's best point with a smaller step, so the batch keeps
one shape (one compilation) and a schedule the beam ranked low but the search ranks high is kept.
Everything is seeded: the same mission and seed give the same plan, bit for bit.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import cma
import jax
import jax.numpy as jnp
import numpy as np

from .._persistent_jit import persistent_jit
from ..mission._mission import Mission
from ..plan._plan import Plan, as_arrays, as_numpy
from ..score._batch import PlanScorer, stack
from ..score._context import MARGIN_BUFFER
from ..score._safety import LIMIT_TOLERANCE
from ._context import UNBOUNDED, RunContext
from ._options import Options
from ._problem import FitProblem, fit_problem
from ._variables import initial_variables, plan_of

#: The sampling scale of each kind of variable (CMA-ES's per-coordinate standard deviation at a
#: step size of 1): leg durations by a fraction of the leg, switch gaps by a fraction of their
#: share (they are logarithms), blend times in seconds, keyframe rotations in radians and
#: stretches in logits.
SCALES = {"legs": 0.05, "switch": 0.25, "blend": 0.5, "left": 0.1, "right": 0.1, "stretch": 0.3}


#: The floating dtype the beam and the search score in: a rank needs no more (every candidate
#: is scored again in float64 before one is chosen), and 160 paper_sim3d plans score in 0.23 s
#: instead of 0.35 s (2 cores).
SCORE_DTYPE = jnp.float32


class Found(NamedTuple):
    """A schedule's best point of the search: its plan and rank key (infeasible?, J or violation)."""

    plan: Plan
    key: tuple[bool, float]


class Flat(NamedTuple):
    """The variables' structure, (path, shape) per leaf in flattening order (static data)."""

    leaves: tuple[tuple[tuple[str, ...], tuple[int, ...]], ...]

    @classmethod
    def of(cls, theta: dict) -> Flat:
        paths = jax.tree_util.tree_flatten_with_path(theta)[0]
        return cls(tuple((tuple(k.key for k in path), tuple(np.shape(v))) for path, v in paths))

    def unflatten(self, x) -> dict:
        """The variables dict of a flat vector ``x`` (D,)."""
        out: dict = {}
        start = 0
        for path, shape in self.leaves:
            size = math.prod(shape)
            node = out
            for key in path[:-1]:
                node = node.setdefault(key, {})
            node[path[-1]] = x[start : start + size].reshape(shape)
            start += size
        return out


def _flatten(theta: dict) -> np.ndarray:
    return np.concatenate([np.ravel(np.asarray(v, np.float64)) for v in jax.tree_util.tree_leaves(theta)])


def _scales(theta: dict, plan: Plan) -> np.ndarray:
    """Per-coordinate standard deviations (:data:`SCALES`), legs in proportion to their length."""
    legs = np.maximum(np.diff(np.asarray(plan.waypoint_times)), 0.5)
    parts = []
    for path, v in jax.tree_util.tree_flatten_with_path(theta)[0]:
        name = path[-1].key
        parts.append((SCALES[name] * (legs if name == "legs" else np.ones(np.shape(v)))).ravel())
    return np.concatenate(parts)


def hard_violation(mission: Mission, arrival: np.ndarray, scores: dict) -> np.ndarray:
    """The total violation (B,) of the hard safety check (:func:`rhf_opt.score.violations`) from
    the streamed scores of :class:`rhf_opt.score.PlanScorer`: the shortfall (m) of separation and
    clearance below the margin (with the objective's buffer), the relative excess of speed and
    acceleration over the vehicle's limits (with the check's tolerance), the closest approach (m)
    to the worst-served waypoint beyond the route's tolerance (in any order: the check also asks
    for route order, and has the last word on the plan returned) and the arrival (s) after the
    horizon; 0 when all of these hold."""
    margin, vehicle, loose = mission.vehicle.safety_margin + MARGIN_BUFFER, mission.vehicle, 1 + LIMIT_TOLERANCE
    relu = lambda x: np.maximum(x, 0.0)  # noqa: E731
    return (
        relu(margin - scores["min_separation_m"])
        + relu(margin - scores["min_clearance_m"])
        + relu(scores["max_speed_mps"] / (loose * vehicle.max_speed) - 1)
        + relu(scores["max_accel_mps2"] / (loose * vehicle.max_accel) - 1)
        + relu(scores["max_waypoint_distance_m"] - mission.waypoint_tolerance)
        + relu(arrival - mission.horizon)
    )


@functools.partial(persistent_jit, static_argnames="flat")
def _members(flat: Flat, problem: FitProblem, bases: Plan, owners, x) -> Plan:
    """The plans (B, ...) of the members ``x`` (B, D), member b a point of schedule ``bases[owners[b]]``."""

    def one(owner, xb):
        base = jax.tree_util.tree_map(lambda a: a[owner], bases)
        return plan_of(flat.unflatten(xb), dataclasses.replace(problem, base=base))

    return jax.vmap(one)(owners, x)


def rank_keys(j: np.ndarray, violation: np.ndarray) -> list[tuple[bool, float]]:
    """The order of scored plans: feasible (no violation) by J, then infeasible ones by their
    total violation; a non-finite score last."""
    keys = []
    for jb, vb in zip(j, violation):
        if not (np.isfinite(jb) and np.isfinite(vb)):
            keys.append((True, math.inf))
        else:
            keys.append((bool(vb > 0), float(vb) if vb > 0 else float(jb)))
    return keys


def _strategy(x0: np.ndarray, stds: np.ndarray, sigma: float, seed: int, popsize: int) -> cma.CMAEvolutionStrategy:
    """One CMA-ES run: no stopping rule of its own (the search sets the generations); the diagonal
    variant (separable, linear cost) where a schedule has many variables."""
    opts = {
        "seed": seed,
        "popsize": popsize,
        "CMA_stds": stds,
        "CMA_diagonal": len(x0) > 40,
        "verbose": -9,
        "tolx": 0,
        "tolfun": 0,
        "tolflatfitness": 10**9,
    }
    return cma.CMAEvolutionStrategy(x0, sigma, opts)


def _seed(seed: int, lane: int, restart: int) -> int:
    """pycma's seed of a lane's run (positive, distinct per seed, lane and restart)."""
    return 1 + (seed * 1_000_003 + lane * 7919 + restart * 104_729) % (2**31 - 2)


def population_search(
    mission: Mission,
    starts: dict[str, Plan],
    options: Options,
    *,
    seed: int = 0,
    scorer: PlanScorer | None = None,
    context: RunContext = UNBOUNDED,
) -> tuple[dict[str, Found], dict]:
    """CMA-ES over the continuous variables of each start plan (one schedule each, all with as
    many segments and keyframes), in rounds of successive halving (see the module doc).

    Returns the surviving schedules' best points (label -> :class:`Found`, best first) and the
    search's log: ``generations``, ``evaluations`` and ``best`` (the best feasible objective
    after each generation, None while nothing is feasible). Stops early, with what it found, when
    ``context.stop()`` turns true or the wall clock passes ``context.deadline``.
    ``scorer`` scores the generations (default: one sized for a generation).
    """
    labels, plans = list(starts), list(starts.values())
    problem = fit_problem(mission, plans[0], options, free_shape=mission.optimize_shape, free_switches=True)
    thetas = [initial_variables(p, problem, mission.scale, None, jitter=False) for p in plans]
    flat = Flat.of(thetas[0])
    x0s = [_flatten(t) for t in thetas]
    stds = [_scales(t, p) for t, p in zip(thetas, plans)]
    popsize, lanes_n = options.search.population, len(plans)
    scorer = scorer or PlanScorer(mission, lanes_n * popsize, SCORE_DTYPE)
    bases = jax.tree_util.tree_map(jnp.asarray, stack([as_arrays(p) for p in plans]))

    def score(owners, x) -> list[tuple[bool, float]]:
        members = _members(flat, problem, bases, jnp.asarray(owners, jnp.int32), jnp.asarray(x))
        scores = scorer(members)
        return rank_keys(
            scores["objective"], hard_violation(mission, np.asarray(members.waypoint_times[:, -1]), scores)
        )

    firsts = score(np.arange(lanes_n), np.stack(x0s))
    best = {k: (firsts[k], x0s[k]) for k in range(lanes_n)}
    lanes = [(k, _strategy(x0s[k], stds[k], 1.0, _seed(seed, k, 0), popsize)) for k in range(lanes_n)]
    alive = list(range(lanes_n))
    log = {"generations": 0, "evaluations": lanes_n, "best": []}
    rounds = math.ceil(math.log2(lanes_n)) + 1
    per_round = [options.search.generations // rounds] * rounds
    per_round[-1] += options.search.generations - sum(per_round)
    restarts = 0
    for r, generations in enumerate(per_round):
        for _ in range(generations):
            if context.stop() or context.past_deadline():
                return _found(flat, problem, plans, labels, alive, best), log
            asked = [es.ask() for _, es in lanes]
            x = np.concatenate([np.asarray(a) for a in asked])
            owners = np.repeat([owner for owner, _ in lanes], popsize)
            keys = score(owners, x)
            order = sorted(range(len(keys)), key=keys.__getitem__)
            ranks = np.empty(len(keys))
            ranks[order] = np.arange(len(keys))
            for i, (_, es) in enumerate(lanes):
                es.tell(asked[i], ranks[i * popsize : (i + 1) * popsize].tolist())
            for b, key in enumerate(keys):
                if key < best[owners[b]][0]:
                    best[owners[b]] = (key, x[b].copy())
            log["generations"] += 1
            log["evaluations"] += len(keys)
            top = min(best[k][0] for k in alive)
            log["best"].append(None if top[0] else top[1])
            state = "violation" if top[0] else "objective"
            context.say(f"search {log['generations']}/{options.search.generations}: best {state} {top[1]:.4f}")
        if r == rounds - 1 or len(alive) == 1:
            continue
        alive = sorted(alive, key=lambda k: best[k][0])[: max(1, len(alive) // 2)]
        # the dropped schedules' lanes restart on the survivors, from their best point, smaller steps
        for i, (owner, _) in enumerate(lanes):
            if owner not in alive:
                restarts += 1
                new = alive[i % len(alive)]
                es = _strategy(best[new][1], stds[new], 0.5 ** (r + 1), _seed(seed, i, restarts), popsize)
                lanes[i] = (new, es)
    return _found(flat, problem, plans, labels, alive, best), log


def _found(flat: Flat, problem: FitProblem, plans, labels, alive, best) -> dict[str, Found]:
    out = {}
    for k in sorted(alive, key=lambda k: best[k][0]):
        key, x = best[k]
        mine = dataclasses.replace(problem, base=as_arrays(plans[k]))
        out[labels[k]] = Found(as_numpy(plan_of(flat.unflatten(jnp.asarray(x)), mine)), key)
    return out
