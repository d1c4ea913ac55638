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
  with the other two methods' schedules; then the continuous phase from several starts (the best
  beam schedules and both baselines' plans): route timing, shape keyframes, switch times anywhere
  along the route and blend times. The plan returned is the best feasible one by the
  hard-switch objective, so it is never worse than either baseline.

Every discrete candidate is a viable leader set and a symmetry of the shape whose relabelling
blend keeps the shape and fits the vehicles' speed, so det(Omega_FF) > 0 (1 in the power-centric
topology) and r in A(r_o) hold by construction; both are checked again on the result.

The continuous phase (:func:`rhf_opt.planning.fit_continuous`) is Adam through the rollout with
smoothed switches on an augmented Lagrangian of the safety constraints (separation, clearance,
vehicle limits, arrival within the horizon), then an L-BFGS polish; its settings are
:class:`rhf_opt.planning.Options`. Every result is checked hard (:func:`rhf_opt.score.violations`):
``Result.feasible`` and ``violations``.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import time
from typing import Any, NamedTuple

import numpy as np

from .. import interrupts
from .._arguments import as_mission, as_plan
from ..errors import MissionError
from ..geometry import Formation, viable_role_permutations
from ..mission import Mission
from ..plan import Plan, as_arrays, check_plan, with_noop_switches
from ..score import det_omega_ff
from ..score import metrics as hard_metrics
from ._beam import beam_search
from ._fit import fit_continuous, fit_problem, hard_score
from ._options import Options
from ._schedules import collapse, fixed_plan, heuristic_plan, per_turn

METHODS = ("fixed", "heuristic", "optimized")


@dataclasses.dataclass(frozen=True)
class Result:
    """What :func:`optimize` returns. ``history`` has one dict per optimizer iteration;
    ``interrupted_in`` names the phase a Ctrl-C stopped ("search": the plan is the fixed
    baseline; "continuous": the best plan so far; "evaluation"), or None. ``feasible`` is
    ``metrics["feasible"]``: every safety constraint holds with the mission's margin (what
    fails is in ``metrics["violations"]``)."""

    method: str
    plan: Plan
    trajectory: Any
    metrics: dict
    history: list
    interrupted_in: str | None = None

    @property
    def interrupted(self) -> bool:
        return self.interrupted_in is not None

    @property
    def feasible(self) -> bool:
        return bool(self.metrics["feasible"])


def _hard_rollout(mission: Mission, plan: Plan, options: Options) -> tuple[Any, float]:
    """Trajectory and hard-switch objective of a (validated) plan."""
    traj, j, _ = hard_score(fit_problem(mission, plan, options), as_arrays(plan))
    return traj, float(j)


def evaluate(mission: Mission, plan: Plan, options: Options | None = None) -> tuple[Any, float, dict]:
    """Hard-switch rollout, objective and metrics (with the safety check) of a plan."""
    mission = as_mission(mission)
    plan = as_plan(plan, mission)
    traj, j = _hard_rollout(mission, plan, options or Options())
    return traj, j, hard_metrics(mission, plan, traj, j)


def check_result(mission: Mission, plan: Plan) -> None:
    """Re-check the paper's constraints on a result: det(Omega_FF) > 0 and r in A(r_o)."""
    check_plan(mission, plan)
    symmetries = set(viable_role_permutations(mission.nominal))
    for k, (lead, perm) in enumerate(zip(plan.leaders, plan.perms)):
        f = Formation.create(mission.nominal, lead.tolist(), perm.tolist())
        det = det_omega_ff(f)
        if not det > 0 or tuple(perm.tolist()) not in symmetries:
            raise MissionError(f"result segment {k}: det(Omega_FF) = {det} or roles {perm.tolist()} violate eq. (8)")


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
    traj, j = _hard_rollout(mission, padded, options)
    lean = Candidate(short, traj, hard_metrics(mission, short, traj, j))
    return lean if _rank(lean.metrics) <= _rank(full.metrics) else full


def _options(options: Options | None, iterations, beam) -> Options:
    """``options`` (default :class:`Options`) with the ``iterations`` and ``beam`` shorthands."""
    options = Options() if options is None else options
    if not isinstance(options, Options):
        raise TypeError(f"options: expected rhf_opt.planning.Options, got {type(options).__name__}")
    changes = {k: v for k, v in (("iterations", iterations), ("beam", beam)) if v is not None}
    return dataclasses.replace(options, **changes) if changes else options


def _check_args(methods, seed) -> None:
    for method in methods:
        if method not in METHODS:
            raise MissionError(f"method = {method!r}: expected one of {', '.join(METHODS)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise MissionError(f"seed = {seed!r} must be a non-negative integer")


def solve(
    mission: Mission,
    methods=METHODS,
    *,
    seed: int = 0,
    options: Options | None = None,
    iterations: int | None = None,
    beam: int | None = None,
    progress: bool = False,
    time_limit: float | None = None,
) -> dict[str, Result]:
    """Plan a mission with several methods at once (what ``rhf-opt compare`` runs): the baselines
    are fitted once and serve both as results and as the optimized method's candidates. See
    :func:`optimize` for the arguments; returns one :class:`Result` per method, in ``methods``
    order."""
    mission = as_mission(mission)
    if isinstance(methods, str):
        methods = (methods,)
    with interrupts.stop_requests():
        return _solve(mission, tuple(methods), seed, options, iterations, beam, progress, time_limit)


def _solve(mission, methods, seed, options, iterations, beam, progress, time_limit) -> dict[str, Result]:
    _check_args(methods, seed)
    options = _options(options, iterations, beam)
    t0 = time.perf_counter()
    deadline = None if time_limit is None else t0 + time_limit
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=None, desc=f"{mission.name} [{', '.join(methods)}]", leave=False)
    say = (lambda msg: (bar.set_postfix_str(msg), bar.update(1))) if bar is not None else None
    stop = interrupts.requested
    fit = functools.partial(fit_continuous, mission, options=options, seed=seed, deadline=deadline, stop=stop)
    need = set(methods) | ({"fixed", "heuristic"} if "optimized" in methods else set())
    fitted: dict[str, tuple[Plan, list]] = {}  # label -> (plan, history)
    elapsed: dict[str, float] = {}
    stopped = None
    partial: set[str] = set()  # fits a Ctrl-C cut short
    log: list = []
    schedules = {"fixed": per_turn(mission, fixed_plan(mission))}

    def fit_all(pool, starts: dict, **free):
        """Fit the labelled start plans side by side; record each, then stop if one was cut."""

        def one(label, start):
            t, hist = time.perf_counter(), []
            tagged = None if say is None else (lambda msg: say(f"{label}: {msg}"))
            plan, cut = fit(start, history=hist, progress=tagged, **free)
            return plan, hist, cut, time.perf_counter() - t

        jobs = {label: pool.submit(one, label, start) for label, start in starts.items()}
        for label, job in jobs.items():
            plan, hist, cut, elapsed[label] = job.result()
            fitted[label] = (plan, hist)
            if cut:
                partial.add(label)
        if partial:
            raise KeyboardInterrupt

    try:
        with concurrent.futures.ThreadPoolExecutor(options.fit_threads) as pool:
            if "heuristic" in need:
                schedules["heuristic"] = heuristic_plan(mission)
            fit_all(
                pool,
                {label: schedules[label] for label in ("fixed", "heuristic") if label in need},
                free_shape=False,
                free_switches=False,
            )
            if "optimized" in methods:
                starts, log = beam_search(
                    mission, list(schedules.values()), options.beam, say, keep=options.beam_starts, stop=stop
                )
                fit_all(pool, {f"beam {i + 1}": start for i, start in enumerate(starts)})
    except KeyboardInterrupt:
        stopped = "continuous" if fitted else "search"
    if bar is not None:
        bar.close()
    # a further signal waits (it is recorded, not acted on) for the best plan's numbers
    if not fitted:  # interrupted before any fit ended: the unfitted fixed schedule
        fitted["fixed"] = (fixed_plan(mission), [])
    # every candidate has the same segment count: one compiled rollout scores them all
    done = {label: _candidate(mission, plan, options) for label, (plan, _) in fitted.items()}
    best = min(done, key=lambda k: _rank(done[k].metrics))
    for label in {m if m in done and m != "optimized" else best for m in methods}:
        done[label] = _best_form(mission, done[label], options)
    stopped = stopped or ("evaluation" if interrupts.requested() else None)
    out = {}
    for method in methods:
        if method == "optimized":
            label = best
            extra = {
                "start": label,
                "candidates": [
                    {"start": k, "objective": e.metrics["objective"], "feasible": e.metrics["feasible"]}
                    for k, e in done.items()
                ],
            }
            history = [{"phase": "beam", **entry} for entry in log]
            history += [{"start": k, **h} for k, (_, hs) in fitted.items() for h in hs]
            wall = time.perf_counter() - t0
        elif method in done:
            label, extra, history, wall = method, {}, fitted[method][1], elapsed.get(method, time.perf_counter() - t0)
        else:  # interrupted before this method's fit: its best stand-in is what exists
            label = best
            extra, history, wall = {"start": label}, [], time.perf_counter() - t0
        ev = done[label]
        # a method is interrupted when its own work was cut (the optimized method's is everything)
        mine = stopped is not None and (method == "optimized" or method not in fitted or method in partial)
        cut = stopped if mine else None
        met = {
            "method": method,
            **ev.metrics,
            **extra,
            "interrupted": cut is not None,
            "interrupted_in": cut,
            "wall_time_s": wall,
        }
        out[method] = Result(method, ev.plan, ev.trajectory, met, history, cut)
    return out


def optimize(
    mission: Mission,
    method: str = "optimized",
    *,
    seed: int = 0,
    options: Options | None = None,
    iterations: int | None = None,
    beam: int | None = None,
    progress: bool = False,
    time_limit: float | None = None,
) -> Result:
    """Plan a mission with one of ``fixed``, ``heuristic`` or ``optimized`` (see the module doc).

    Deterministic for a given ``seed``; ``optimized`` fits both baselines too and never returns a
    plan ranked below them (feasible first, then the hard-switch objective). ``progress`` shows a
    tqdm bar on stderr. ``options`` holds every setting of the search and the fits (``iterations``
    and ``beam`` are shorthands for two of them). Ctrl-C or SIGTERM stops the search and returns
    the best plan found so far (``Result.interrupted``). ``time_limit`` (s) ends the continuous phase early. A plan that
    breaks a safety constraint is still returned, with ``Result.feasible`` False and the
    violations in its metrics.
    """
    return solve(
        mission,
        (method,),
        seed=seed,
        options=options,
        iterations=iterations,
        beam=beam,
        progress=progress,
        time_limit=time_limit,
    )[method]
