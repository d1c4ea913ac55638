import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from conftest import TURNING

from rhf_opt.mission import mission_from_dict
from rhf_opt.plan import as_arrays
from rhf_opt.planning import (
    FitSettings,
    Options,
    RunContext,
    SearchSettings,
    fit_continuous,
    fixed_plan,
    heuristic_plan,
    population_search,
    solve,
)
from rhf_opt.planning._problem import fit_problem, hard_rank
from rhf_opt.planning._schedules import per_turn
from rhf_opt.planning._search import SCORE_DTYPE, Flat, _flatten, hard_violation, rank_keys
from rhf_opt.planning._variables import initial_variables
from rhf_opt.score import PlanScorer, stack, violations
from rhf_opt.simulation import rollout

SMALL = Options(search=SearchSettings(generations=6, population=6))


@pytest.fixture(scope="module")
def mission():
    return mission_from_dict(TURNING)


def _starts(m):
    return {"fixed": per_turn(m, fixed_plan(m)), "heuristic": heuristic_plan(m)}


def _keys(m, plans):
    scores = PlanScorer(m, len(plans), SCORE_DTYPE)(stack([as_arrays(p) for p in plans]))
    arrival = np.array([p.waypoint_times[-1] for p in plans])
    return rank_keys(scores["objective"], hard_violation(m, arrival, scores))


def test_search_is_deterministic_and_never_worse_than_its_starts(mission):
    starts = _starts(mission)
    found, log = population_search(mission, starts, SMALL, seed=3)
    again, _ = population_search(mission, starts, SMALL, seed=3)
    assert list(found) == list(again)
    for label in found:
        for f in dataclasses.fields(found[label].plan):
            assert np.array_equal(getattr(found[label].plan, f.name), getattr(again[label].plan, f.name))
    assert log["generations"] == SMALL.search.generations
    assert log["evaluations"] == len(starts) * (1 + SMALL.search.generations * SMALL.search.population)
    best = next(iter(found.values()))
    assert best.key <= min(_keys(mission, list(starts.values())))
    # the key it reports is the one its plan scores
    (key,) = _keys(mission, [best.plan])
    assert key[0] == best.key[0] and key[1] == pytest.approx(best.key[1], rel=1e-5)


def test_search_stops_at_its_deadline(mission):
    found, log = population_search(mission, _starts(mission), SMALL, context=RunContext(deadline=0.0))
    assert log["generations"] == 0 and found  # the starts themselves, scored


def test_rank_keys_put_feasible_plans_first():
    keys = rank_keys(np.array([5.0, 1.0, 0.5, np.nan, 2.0]), np.array([0.0, 0.2, 0.0, 0.0, 0.1]))
    order = sorted(range(5), key=keys.__getitem__)
    assert order == [2, 0, 4, 1, 3]
    assert keys[3] == (True, math.inf)


def test_hard_violation_agrees_with_the_safety_check(mission):
    ok = per_turn(mission, fixed_plan(mission))
    fast = dataclasses.replace(ok, waypoint_times=ok.waypoint_times * 0.4, switch_times=ok.switch_times * 0.4)
    scores = PlanScorer(mission, 2)(stack([as_arrays(ok), as_arrays(fast)]))
    v = hard_violation(mission, np.array([ok.waypoint_times[-1], fast.waypoint_times[-1]]), scores)
    for plan, value in zip((ok, fast), v):
        found = {x["constraint"] for x in violations(mission, plan, rollout(mission, plan))}
        assert (value > 0) == bool(found)
    assert v[0] == 0 and v[1] > 0


def test_flat_variables_round_trip(mission):
    plan = heuristic_plan(mission)
    problem = fit_problem(mission, plan, Options(), free_shape=True, free_switches=True)
    theta = initial_variables(plan, problem, mission.scale, None, jitter=False)
    flat = Flat.of(theta)
    back = flat.unflatten(_flatten(theta))
    assert set(back) == set(theta)
    for k in theta:
        assert np.array_equal(np.asarray(back[k]), np.asarray(theta[k]))


def test_optimized_reports_its_search_and_never_loses_to_it(mission):
    res = solve(mission, ("optimized",), options=dataclasses.replace(SMALL, fit=FitSettings(iterations=8)))
    met = res["optimized"].stats
    assert "search" not in res["optimized"].metrics
    assert met["search"]["generations"] == SMALL.search.generations
    assert met["search"]["evaluations"] > 0
    assert met["search"]["best_by"] in ("fixed", "heuristic", "fitted", "search", "refined")
    starts = {c["start"] for c in met["candidates"]}
    assert {"fixed", "heuristic"} <= starts and any(s.startswith("search ") for s in starts)
    best = min((not c["feasible"], c["objective"]) for c in met["candidates"])
    chosen = res["optimized"].metrics
    assert (not chosen["feasible"], chosen["objective"]) <= best


def test_a_refinement_starts_on_its_plan_and_never_ends_worse():
    mission = mission_from_dict({**TURNING, "maneuver": {"transition": 1.5}})  # a free shape
    options = dataclasses.replace(SMALL, fit=FitSettings(iterations=4, polish_iterations=2))
    start = as_arrays(heuristic_plan(mission))

    def first(jitter):  # stopped before its first step: the fit's start
        return fit_continuous(mission, start, options=options, jitter=jitter, context=RunContext(stop=lambda: True))[0]

    def moved(plan):
        return np.max(np.abs(np.asarray(plan.shape_keys) - np.asarray(start.shape_keys)))

    assert moved(first(False)) < 1e-9 < 1e-5 < moved(first(True))

    def rank(plan):
        return hard_rank(fit_problem(mission, plan, options), as_arrays(plan), options.fit.violation_tol)

    (was_unmet, was), (unmet, now) = rank(start), rank(fit_continuous(mission, start, options=options, jitter=False)[0])
    assert unmet <= was_unmet and (unmet < was_unmet or now <= was + 1e-9 * abs(was))


def test_budget_ends_the_optimizer_early_with_a_plan(mission):
    res = solve(mission, ("optimized",), budget=1e-3)
    assert res["optimized"].stats["search"]["generations"] < Options().search.generations
    assert np.isfinite(res["optimized"].metrics["objective"])
    with pytest.raises(Exception, match="budget"):
        solve(mission, ("optimized",), budget=-1.0)


def _moved(doc: dict, shift: float) -> dict:
    return {**doc, "route": {**doc["route"], "waypoints": [[c + shift for c in w] for w in doc["route"]["waypoints"]]}}


def test_a_bundled_mission_moved_by_a_nanometre_keeps_its_objective():
    path = Path(__file__).parents[2] / "problems" / "paper_sim3d.toml"
    doc = tomllib.loads(path.read_text(encoding="utf-8"))
    j = [
        solve(mission_from_dict(d, path), ("optimized",))["optimized"].metrics["objective"]
        for d in (doc, _moved(doc, 1e-9))
    ]
    assert abs(j[1] - j[0]) < 0.03 * j[0]
