"""Solving the paper's eq. (8): choose leader sets, roles, the affine maneuver and switch times.

``optimize(mission, method)`` runs one of three methods through the same machinery, so their
comparison is fair:

* ``fixed`` (Zhao 2018's leader-follower affine formation): one leader set (the front of the
  shape) and one role assignment for the whole mission, flying the nominal shape (or the
  mission's keyframes); only the route timing is fitted.
* ``heuristic``: reorganize at every turn waypoint; the new leaders are the agents furthest ahead
  along the new direction of travel at that moment (the only public implementation of the idea);
  roles are not relabelled; nominal shape, fitted timing.
* ``optimized``: a beam search over role permutations (the shape's affine symmetries), leader
  sets and "no change" at each turn, candidates scored together in one batched rollout and seeded
  with the other two methods' schedules; then a population search (CMA-ES, every schedule's
  population in one batch of hard-switch rollouts, successive halving across the schedules) over
  the route timing, shape keyframes, switch times anywhere along the route and blend times of
  the best beam schedules and both baselines' fitted plans, while the best two beam schedules
  are also fitted by gradient from their own starts; then gradient fits refining the best of
  these points (the search's and the fits', by the hard-switch objective). The plan returned is
  the best feasible one by the hard-switch objective, so it is never worse than either baseline.

Every discrete candidate is a viable leader set and a symmetry of the shape whose relabelling
blend keeps the shape and fits the vehicles' speed, so det(Omega_FF) > 0 (1 in the power-centric
topology) and r in A(r_o) hold by construction; both are checked again on the result.

The gradient fits (:func:`rhf_opt.planning.fit_continuous`) are Adam through the rollout with
smoothed switches on an augmented Lagrangian of the safety constraints (separation, clearance,
vehicle limits, arrival within the horizon), then an L-BFGS polish; the settings of every phase are
:class:`rhf_opt.planning.Options`. Every result is checked hard (:func:`rhf_opt.score.violations`):
``Result.feasible`` and ``violations``.
"""

from __future__ import annotations

import concurrent.futures
import time
from typing import Any, NamedTuple

import numpy as np

from .. import interrupts
from .._arguments import integer, number
from ..errors import MissionError
from ..mission._load import as_mission
from ..mission._mission import Mission
from ..plan._plan import Plan, as_arrays, with_noop_switches
from ..result import Result
from ..score._batch import PlanScorer
from ..score._metrics import metrics as hard_metrics
from ._beam import beam_search
from ._context import RunContext
from ._fit import fit_continuous
from ._options import Options
from ._problem import fit_problem, hard_rank
from ._result import check_result, evaluate, hard_rollout
from ._schedules import collapse, fixed_plan, heuristic_plan, per_turn, retimed
from ._search import SCORE_DTYPE, population_search

METHODS = ("fixed", "heuristic", "optimized")


def _rank(met: dict) -> tuple[bool, float]:
    """Order of plans: feasible before infeasible, then the hard-switch objective."""
    return (not met["feasible"], met["objective"])


class Candidate(NamedTuple):
    """A candidate plan with its hard-switch trajectory and metrics."""

    plan: Plan
    trajectory: Any
    metrics: dict


def _candidate(mission: Mission, plan: Plan, options: Options) -> Candidate:
    check_result(mission, plan)
    traj, _, met = evaluate(mission, plan, options)
    return Candidate(plan, traj, met)


def _best_form(mission: Mission, full: Candidate, options: Options) -> Candidate:
    """An evaluated plan, or the same without its no-op switches if that is no worse (a no-op
    switch during a blend re-times the blend, so dropping it is checked, not assumed; for the
    baselines, which never relabel, it is exact)."""
    short = collapse(full.plan)
    if short.n_segments == full.plan.n_segments:
        return full
    check_result(mission, short)
    # padded after the horizon with switches that never act: the same compiled rollout
    extra = full.plan.n_segments - short.n_segments
    padded = with_noop_switches(short, mission.steps * mission.dt + 1.0 + np.arange(extra), 1.0)
    traj, j = hard_rollout(mission, padded, options)
    lean = Candidate(short, traj, hard_metrics(mission, short, traj, j))
    return lean if _rank(lean.metrics) <= _rank(full.metrics) else full


def _options(options: Options | None) -> Options:
    """``options``, default :class:`Options`."""
    options = Options() if options is None else options
    if not isinstance(options, Options):
        raise TypeError(f"options: expected rhf_opt.planning.Options, got {type(options).__name__}")
    return options


def _check_args(methods, seed) -> None:
    for method in methods:
        if method not in METHODS:
            raise MissionError(f"method = {method!r}: expected one of {', '.join(METHODS)}")
    integer("seed", seed, 0)


def solve(
    mission: Mission,
    methods=METHODS,
    *,
    seed: int = 0,
    options: Options | None = None,
    progress: bool = False,
    budget: float | None = None,
) -> dict[str, Result]:
    """Plan a mission with several methods at once (what ``rhf-opt compare`` runs): the baselines
    are fitted once and serve both as results and as the optimized method's candidates. See
    :func:`optimize` for the arguments; returns one :class:`Result` per method, in ``methods``
    order."""
    mission = as_mission(mission)
    if isinstance(methods, str):
        methods = (methods,)
    if budget is not None:
        budget = number("budget", budget, positive=True)
    with interrupts.stop_requests():
        return _solve(mission, tuple(methods), seed, _options(options), progress, budget)


class _Run:
    """The optimizer's working state: the plans fitted or found so far, by label, and what each
    phase logged (a Ctrl-C keeps everything recorded so far)."""

    def __init__(self, mission: Mission, options: Options, seed: int, context: RunContext):
        self.mission, self.options, self.seed, self.context = mission, options, seed, context
        self.plans: dict[str, Plan] = {}
        self.histories: dict[str, list] = {}
        self.elapsed: dict[str, float] = {}
        self.partial: set[str] = set()  # fits a Ctrl-C cut short
        self.beam_log: list = []
        self.search_log: dict = {"generations": 0, "evaluations": 0, "best": []}

    def fit_all(self, pool, starts: dict, **free) -> None:
        """Fit the labelled start plans side by side; record each, then stop if one was cut."""
        self.collect(self.start_fits(pool, starts, **free))

    def start_fits(self, pool, starts: dict, **free) -> dict:
        """Start fitting the labelled plans on ``pool``; :meth:`collect` takes their results."""

        def one(label, start):
            t, hist = time.perf_counter(), []
            plan, cut = fit_continuous(
                self.mission,
                start,
                options=self.options,
                seed=self.seed,
                history=hist,
                context=self.context.tagged(label),
                **free,
            )
            return plan, hist, cut, time.perf_counter() - t

        return {label: pool.submit(one, label, start) for label, start in starts.items()}

    def collect(self, jobs: dict) -> None:
        """Record the fits of :meth:`start_fits` (waiting for each), then stop if one was cut."""
        for label, job in jobs.items():
            plan, self.histories[label], cut, self.elapsed[label] = job.result()
            self.plans[label] = plan
            if cut:
                self.partial.add(label)
        if self.partial:
            raise KeyboardInterrupt

    def search(self, starts: dict[str, Plan], scorer: PlanScorer) -> list[str]:
        """The population search from ``starts``; records its best points (``search <label>``)
        and returns their labels, best first."""
        found, self.search_log = population_search(
            self.mission, starts, self.options, seed=self.seed, scorer=scorer, context=self.context
        )
        for label, f in found.items():
            self.plans[f"search {label}"] = f.plan
        if interrupts.requested():
            raise KeyboardInterrupt
        return [f"search {label}" for label in found]


def _by_hard_rank(mission: Mission, plans: dict[str, Plan], labels, options: Options) -> list[str]:
    """``labels`` in the order the fits rank their plans (:func:`hard_rank`), best first."""

    def key(label):
        problem = fit_problem(mission, plans[label], options)
        return hard_rank(problem, as_arrays(plans[label]), options.fit.violation_tol)

    return sorted(labels, key=key)


def _best_by(label: str) -> str:
    """The phase that produced a candidate: a baseline's fit, a beam schedule's fit ("fitted"),
    the search, or a refinement of one of the best of these ("refined")."""
    return label if label in ("fixed", "heuristic") else label.split(" ", 1)[0]


def _solve(mission, methods, seed, options, progress, budget) -> dict[str, Result]:
    _check_args(methods, seed)
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=None, desc=f"{mission.name} [{', '.join(methods)}]", leave=False)
    say = (lambda msg: (bar.set_postfix_str(msg), bar.update(1))) if bar is not None else None
    context = RunContext(interrupts.requested, None if budget is None else t0 + budget, say)
    run = _Run(mission, options, seed, context)
    need = set(methods) | ({"fixed", "heuristic"} if "optimized" in methods else set())
    stopped = None
    # wall time of each phase (metrics.json "search" "phases"); the fits beside the beam and the
    # search count in those phases
    phases: dict[str, float] = {}
    mark = [t0]

    def phase(name: str) -> None:
        now = time.perf_counter()
        phases[name] = round(now - mark[0], 3)
        mark[0] = now

    schedules = {"fixed": per_turn(mission, fixed_plan(mission))}
    try:
        with concurrent.futures.ThreadPoolExecutor(options.fit_threads) as pool:
            if "heuristic" in need:
                schedules["heuristic"] = heuristic_plan(mission)
            baselines = {label: schedules[label] for label in ("fixed", "heuristic") if label in need}
            fits = run.start_fits(pool, baselines, free_shape=False, free_switches=False)
            if "optimized" not in methods:
                run.collect(fits)
            else:
                # one scorer (one compilation) for the beam's stages and the search's generations
                size = (options.beam.schedules + len(baselines)) * options.search.population
                scorer = PlanScorer(mission, size, SCORE_DTYPE)
                try:  # the baselines' fits run beside the beam search
                    beams, run.beam_log = beam_search(
                        mission,
                        list(schedules.values()),
                        beam=options.beam.width,
                        keep=options.beam.schedules,
                        scorer=scorer,
                        context=context,
                    )
                finally:
                    run.collect(fits)
                phase("beam and baseline fits")
                # the beam's schedules on the fixed fit's timing (within the vehicle limits), and
                # both baselines' fitted plans where they have the beam's segments
                fitted = run.plans["fixed"]
                starts = {f"beam {i + 1}": retimed(b, fitted) for i, b in enumerate(beams)}
                starts.update({k: run.plans[k] for k in baselines if run.plans[k].n_segments == beams[0].n_segments})
                # the best schedules' own gradient fits run beside the search (on the pool's threads)
                local = run.start_fits(
                    pool, {f"fitted beam {i + 1}": b for i, b in enumerate(beams[: options.beam.fits])}
                )
                try:
                    best = run.search(starts, scorer)
                finally:
                    run.collect(local)
                phase("search and schedule fits")
                # the best few of the search's points and of the schedules' own fits, refined
                chosen = _by_hard_rank(mission, run.plans, best + list(local), options)[: options.search.refine]
                refine = {f"refined {k.removeprefix('search ')}": run.plans[k] for k in chosen}
                run.fit_all(pool, refine, jitter=False)
                phase("refinement")
    except KeyboardInterrupt:
        stopped = "continuous" if run.plans else "search"
    if bar is not None:
        bar.close()
    # a further signal waits (it is recorded, not acted on) for the best plan's numbers
    if not run.plans:  # interrupted before any fit ended: the unfitted fixed schedule
        run.plans["fixed"] = fixed_plan(mission)
    # every candidate has the same segment count: one compiled rollout scores them all
    done = {label: _candidate(mission, plan, options) for label, plan in run.plans.items()}
    best = min(done, key=lambda k: _rank(done[k].metrics))
    for label in {m if m in done and m != "optimized" else best for m in methods}:
        done[label] = _best_form(mission, done[label], options)
    stopped = stopped or ("evaluation" if interrupts.requested() else None)
    phase("evaluation")
    out = {}
    for method in methods:
        if method == "optimized":
            label = best
            search = run.search_log
            extra = {
                "start": label,
                "candidates": [
                    {"start": k, "objective": e.metrics["objective"], "feasible": e.metrics["feasible"]}
                    for k, e in done.items()
                ],
                "search": {
                    "generations": search["generations"],
                    "evaluations": search["evaluations"],
                    "best_by": _best_by(label),
                    "phases": phases,
                },
            }
            history = [{"phase": "beam", **entry} for entry in run.beam_log]
            history += [{"phase": "search", "generation": g + 1, "objective": j} for g, j in enumerate(search["best"])]
            history += [{"start": k, **h} for k, hs in run.histories.items() for h in hs]
            wall = time.perf_counter() - t0
        elif method in done:
            label, extra, history = method, {}, run.histories.get(method, [])
            wall = run.elapsed.get(method, time.perf_counter() - t0)
        else:  # interrupted before this method's fit: its best stand-in is what exists
            label = best
            extra, history, wall = {"start": label}, [], time.perf_counter() - t0
        ev = done[label]
        # a method is interrupted when its own work was cut (the optimized method's is everything)
        fitted_here = method in run.plans and method not in run.partial
        cut = stopped if stopped is not None and (method == "optimized" or not fitted_here) else None
        stats = {"method": method, **extra, "interrupted_in": cut, "wall_time_s": wall, "history": history}
        out[method] = Result(ev.plan, ev.trajectory, ev.metrics, stats)
    return out


def optimize(
    mission: Mission,
    method: str = "optimized",
    *,
    seed: int = 0,
    options: Options | None = None,
    progress: bool = False,
    budget: float | None = None,
) -> Result:
    """Plan a mission with one of ``fixed``, ``heuristic`` or ``optimized`` (see the module doc).

    Deterministic for a given ``seed``; ``optimized`` fits both baselines too and never returns a
    plan ranked below them (feasible first, then the hard-switch objective). Ctrl-C or SIGTERM
    stops the search and returns the best plan found so far (``Result.interrupted``). A plan that
    breaks a safety constraint is still returned, with ``Result.feasible`` False and the
    violations in its metrics.

    Arguments:
        mission: a :class:`~rhf_opt.Mission`, a mission file's path or a mission dict.
        method: ``"fixed"``, ``"heuristic"`` or ``"optimized"``.
        seed: the search's seed (the same mission and seed give the same plan, bit for bit).
        options: every setting of the beam, the search and the fits (default :class:`Options`).
        progress: show a tqdm bar on stderr.
        budget: seconds of wall time: the fits and the search end there with the best plan so far
            (without it the search runs its set number of generations).

    Returns:
        A :class:`rhf_opt.Result`: the plan, its hard-switch trajectory, its measures
        (``metrics``: the objective, the safety numbers, ``feasible``, ``violations``) and the
        run's ``stats`` (``method``, ``wall_time_s``, ``interrupted_in``, ``history``; for
        ``optimized`` also ``start``, ``candidates`` and ``search``).
    """
    return solve(
        mission,
        (method,),
        seed=seed,
        options=options,
        progress=progress,
        budget=budget,
    )[method]
