"""Failures: survivors' leader sets, inserted reorganizations, events, the closed loop's failures."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rhf_opt import FormationError
from rhf_opt.flight import FlightSettings, simulate
from rhf_opt.flight._failures import events_for, survivor_leader_sets, with_failure
from rhf_opt.geometry import viable_leader_sets
from rhf_opt.mission import Failure, config, mission_from_dict, scene
from rhf_opt.plan import as_arrays, initial_plan
from rhf_opt.planning import fixed_plan
from rhf_opt.simulation import Events
from rhf_opt.simulation import run_rollout as run_rollout

SMALL_3D = {
    "name": "small3d",
    "formation": {"shape": "bipyramid", "size": 2.0, "leaders": 4},
    "time": {"dt": 0.05, "horizon": 30.0},
    "route": {"waypoints": [[0.0, 0.0, 2.0], [14.0, 0.0, 2.0], [14.0, 12.0, 2.5]], "speed": 1.5},
    "maneuver": {"optimize_shape": False},
    "reorganization": {"heartbeat_timeout": 0.2},
    "bounds": {"floor": 0.3},
}


def test_survivor_sets_exclude_the_lost_agent_and_span():
    m = mission_from_dict(SMALL_3D)
    for lost in range(m.n):
        sets = survivor_leader_sets(m, list(range(m.n)), lost)
        assert sets and all(lost not in s and len(s) == 4 for s in sets)


def test_too_few_survivors_must_land():
    m = mission_from_dict({**SMALL_3D, "formation": {"shape": "pyramid", "size": 2.0, "leaders": 4}})
    with pytest.raises(FormationError, match="must land"):
        survivor_leader_sets(m, list(range(5)), 4)  # the apex: the four base drones are coplanar


def test_with_failure_inserts_reorganization():
    m = mission_from_dict(SMALL_3D)
    plan = fixed_plan(m)
    lead = [int(i) for i in plan.leaders[0]]
    f = Failure("leader", lead[0], 8.0)
    p = with_failure(m, plan, f, survivor_leader_sets(m, plan.perms[0], lead[0], 1)[0])
    assert p.n_segments == 2 and np.isclose(p.switch_times[0], 8.0 + m.heartbeat_timeout)
    assert p.leaders[0].tolist() == lead  # the plan before detection is untouched
    assert lead[0] not in p.leaders[1]


def test_with_failure_keeps_the_segment_active_at_detection_until_then():
    m = mission_from_dict(SMALL_3D)
    base = fixed_plan(m)
    lead0 = [int(i) for i in base.leaders[0]]
    lead1 = next(list(s) for s in viable_leader_sets(m.nominal, m.n_leaders) if list(s) != lead0)
    plan = initial_plan(m, switch_times=[4.0], leaders=[lead0, lead1], perms=[base.perms[0]] * 2)
    f = Failure("leader", lead1[0], 8.0)
    p = with_failure(m, plan, f)
    np.testing.assert_allclose(p.switch_times, [4.0, 8.0 + m.heartbeat_timeout])
    assert p.leaders[0].tolist() == lead0 and p.leaders[1].tolist() == sorted(lead1)
    assert lead1[0] not in p.leaders[2]


def test_closed_loop_leader_failure():
    m = mission_from_dict(SMALL_3D)
    plan = fixed_plan(m)
    lead = int(plan.leaders[0][0])
    f = Failure("leader", lead, 6.0)
    met_re_run = simulate(m, plan, "pd", failure=f, settings=FlightSettings(reorganize=True))
    met_fx_run = simulate(m, plan, "pd", failure=f, settings=FlightSettings(reorganize=False))
    assert met_re_run.stats["solver_failures"] == 0
    # reorganized survivors stay in formation; followers of the lost leader do not
    assert met_re_run.metrics["max_formation_error_m"] < met_fx_run.metrics["max_formation_error_m"]


def test_follower_in_dropout_dead_reckons_its_leaders():
    m = mission_from_dict(SMALL_3D)
    plan = fixed_plan(m)
    follower = next(i for i in range(m.n) if i not in plan.leaders[0])
    f = Failure("dropout", follower, 5.0, 2.0)
    alive, listening = events_for(m, f)
    traj = jax.jit(lambda p, ev: run_rollout(config(m), scene(m), p, events=ev))(
        as_arrays(plan), Events(jnp.asarray(alive), jnp.asarray(listening))
    )
    during = (np.asarray(traj.t) >= 5.0) & (np.asarray(traj.t) < 7.0)
    err = np.asarray(traj.formation_error)[during, follower]
    # holding the last heard positions instead leaves it 1.35 m behind
    assert err.max() < 0.25, err.max()


def test_streamed_scenario_scores_equal_the_materialized_outcome():
    # the Monte Carlo evaluator accumulates outcome and objective inside the loop; the same
    # scenarios rolled out whole and scored by `outcome` and the objective agree
    from rhf_opt.flight._failures import detection_time, evaluator, outcome, with_noop_switch
    from rhf_opt.score import context
    from rhf_opt.score._objective import objective_terms, total
    from rhf_opt.simulation._rollout import run_rollout_batch

    m = mission_from_dict(SMALL_3D)
    plan = initial_plan(m)
    fails = [Failure("leader", 0, 9.0), Failure("follower", 4, 12.0), Failure("dropout", 4, 6.0, 2.0)]
    plans = [with_failure(m, plan, f) if f.kind != "dropout" else with_noop_switch(m, plan, f) for f in fails]
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *[as_arrays(p) for p in plans])
    rng = np.random.default_rng(0)
    errors = jnp.asarray(rng.normal(scale=0.05, size=(3, m.n, m.d)))
    gusts = jnp.asarray(rng.normal(scale=0.5, size=(3, m.steps, m.n, m.d)))
    masks = [events_for(m, f) for f in fails]
    alive, listening = (jnp.asarray(np.stack([x[i] for x in masks])) for i in (0, 1))
    t_fail = jnp.asarray([f.time for f in fails])
    t_detect = jnp.asarray([detection_time(m, f) for f in fails])
    got = evaluator(m)(stacked, errors, gusts, alive, listening, t_fail, t_detect)
    ctx, w = context(m), dict(m.weights)
    trajs = jax.jit(
        lambda pl, e, g, al, li: run_rollout_batch(
            ctx.cfg, ctx.scene, pl, plan_axis=0, initial_error=e, disturbance=g, events=Events(al, li)
        )
    )(stacked, errors, gusts, alive, listening)

    @jax.jit  # compiled once for the three scenarios (op by op it took most of this test's time)
    def materialized(pl, traj, alive_final, t_fail_, t_detect_):
        ref = outcome(m, pl, traj, alive_final, t_fail_, t_detect_)
        return {**ref, "objective": total(w, objective_terms(ctx, w, pl, traj))}

    for b in range(3):
        item = jax.tree_util.tree_map(lambda x, b=b: x[b], (stacked, trajs))
        ref = materialized(*item, alive[b, -1], t_fail[b], t_detect[b])
        for k, v in ref.items():
            np.testing.assert_allclose(
                np.asarray(got[k][b], float), np.asarray(v, float), rtol=1e-12, atol=1e-12, err_msg=k
            )
    # a mission that differs only in numbers (radius, threshold, a weight, gains) reuses the compilation
    from rhf_opt.flight import _failures as failures
    from rhf_opt.mission._schema import DEFAULT_WEIGHTS

    active = next(k for k, v in DEFAULT_WEIGHTS.items() if v > 0)
    other = mission_from_dict(
        {
            **SMALL_3D,
            "vehicle": {**SMALL_3D.get("vehicle", {}), "radius": 0.09},
            "control": {"kp_follower": 5.0},
            "reorganization": {**SMALL_3D.get("reorganization", {}), "formation_error_threshold": 0.3},
            "objective": {active: 3 * DEFAULT_WEIGHTS[active]},
        }
    )
    size = failures._evaluate._cache_size()
    again = evaluator(other)(stacked, errors, gusts, alive, listening, t_fail, t_detect)
    assert failures._evaluate._cache_size() == size
    assert not np.allclose(np.asarray(again["objective"]), np.asarray(got["objective"]))
