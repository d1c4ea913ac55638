import dataclasses
import os
import re
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import ROOT

from rhf_opt import viable_role_permutations
from rhf_opt.errors import MissionError
from rhf_opt.plan import as_arrays, initial_plan
from rhf_opt.plan._check import blend_keeps_shape
from rhf_opt.score import context, evaluate_batch, stack
from rhf_opt.score._objective import objective_terms, total
from rhf_opt.simulation import rollout


def _switching_plan(m):
    perms = viable_role_permutations(m.nominal)
    return initial_plan(m, leaders=[[0, 1, 4], [1, 2, 3], [0, 2, 3]], perms=[perms[0], perms[0], perms[3]])


def test_batch_matches_single(small_mission):
    m = small_mission
    plan = initial_plan(m)
    errors = np.random.default_rng(0).normal(scale=0.05, size=(3, m.n, m.d))
    out = evaluate_batch(m, plan, initial_errors=errors)
    ctx, w = context(m), dict(m.weights)
    objective = jax.jit(lambda pl, traj: total(w, objective_terms(ctx, w, pl, traj)))
    for b in range(3):
        traj = rollout(m, plan, initial_error=errors[b])
        j = objective(as_arrays(plan), traj)
        np.testing.assert_allclose(out["objective"][b], float(j), rtol=1e-10)
        np.testing.assert_allclose(out["max_formation_error_m"][b], float(traj.formation_error.max()), rtol=1e-10)
    # rotations only: a plan may not relabel by a reflection (its blend would collapse the shape)
    rotations = [q for q in viable_role_permutations(m.nominal) if blend_keeps_shape(m.nominal, q)]
    plans = [plan, initial_plan(m, perms=[rotations[0], rotations[2], rotations[4]])]
    out = evaluate_batch(m, plans)
    traj = rollout(m, plans[1])
    np.testing.assert_allclose(out["max_formation_error_m"][1], float(traj.formation_error.max()), rtol=1e-10)


def test_sharded_path_on_two_cpu_devices():
    code = (
        "import numpy as np, jax\n"
        "from rhf_opt import runtime; runtime.configure()\n"
        "assert len(jax.devices()) == 2, jax.devices()\n"
        "from rhf_opt.mission import mission_from_dict\n"
        "from rhf_opt.score import evaluate_batch\n"
        "from conftest import SMALL_MISSION\n"
        "m = mission_from_dict(SMALL_MISSION)\n"
        "e = np.random.default_rng(0).normal(scale=0.05, size=(5, m.n, m.d))\n"
        "out = evaluate_batch(m, initial_errors=e)\n"
        "ref = evaluate_batch(m, initial_errors=e[:1])\n"
        "assert out['objective'].shape == (5,)\n"
        "np.testing.assert_allclose(out['objective'][0], ref['objective'][0], rtol=1e-10)\n"
        "print('ok')\n"
    )
    env = dict(
        os.environ,
        XLA_FLAGS="--xla_force_host_platform_device_count=2",
        PYTHONPATH=f"{ROOT / 'tests'}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.strip().endswith("ok")


def test_batched_random_forests(small_mission):
    from rhf_opt.mission import Environment, random_forest

    m = small_mission
    envs = [
        dataclasses.replace(
            Environment.empty(2),
            cylinders=random_forest(s, 4, [[1, -3], [6, 4]], keep_clear=m.waypoints, clear_radius=1.5),
        )
        for s in range(3)
    ]
    m_forest = dataclasses.replace(m, environment=envs[0])
    out = evaluate_batch(m_forest, initial_plan(m), environments=stack(envs))
    assert out["min_clearance_m"].shape == (3,) and np.all(np.isfinite(out["min_clearance_m"]))
    assert len(set(np.round(out["min_clearance_m"], 9))) == 3


def test_a_float32_batch_computes_in_float32(small_mission, monkeypatch):
    # under x64 a stray float64 constant would promote the whole "float32" batch to float64: the
    # compiled batch may hold no float64 array (weak scalar literals are cast where they are used)
    import importlib

    batch = importlib.import_module("rhf_opt.score._batch")
    real, seen = batch._batched, {}

    def spy(*args):
        seen["hlo"] = real.lower(*args).as_text()
        return real(*args)

    monkeypatch.setattr(batch, "_batched", spy)
    plan = initial_plan(small_mission)
    out = batch.evaluate_batch(small_mission, [plan, plan], dtype=jnp.float32)
    assert out["objective"].dtype == np.float32
    assert re.search(r"tensor<[0-9x]+xf64>", seen["hlo"]) is None


def test_a_new_weight_value_does_not_recompile_the_batch(small_mission):
    import importlib

    batch = importlib.import_module("rhf_opt.score._batch")
    m = small_mission
    errors = np.random.default_rng(0).normal(scale=0.05, size=(2, m.n, m.d))
    first = evaluate_batch(m, initial_plan(m), initial_errors=errors)
    compiled = batch._batched._cache_size()
    heavier = dataclasses.replace(m, weights={**m.weights, "effort": 2 * m.weights["effort"] + 1.0})
    second = evaluate_batch(heavier, initial_plan(heavier), initial_errors=errors)
    assert batch._batched._cache_size() == compiled
    np.testing.assert_allclose(
        second["objective"] - first["objective"], (m.weights["effort"] + 1.0) * first["term_effort"], rtol=1e-9
    )


def test_plans_of_different_schedules_batch_together(small_mission):
    m = small_mission
    one = initial_plan(m, switch_times=[])
    two = _switching_plan(m)
    out = evaluate_batch(m, [one, two])
    for b, p in enumerate((one, two)):  # padding with switches that change nothing changes nothing
        alone = evaluate_batch(m, [p, p])
        for key in ("objective", "max_formation_error_m", "min_separation_m"):
            np.testing.assert_allclose(out[key][b], alone[key][0], rtol=1e-10, atol=1e-12)
    keys = dataclasses.replace(one, shape_times=one.shape_times[:2], shape_keys=one.shape_keys[:2])
    with pytest.raises(MissionError, match=r"plans\[1\] has 2 shape keyframes"):
        evaluate_batch(m, [one, keys])


def test_missions_that_differ_in_gains_limits_radii_and_weights_share_one_compilation():
    from conftest import SMALL_MISSION

    from rhf_opt.mission import mission_from_dict
    from rhf_opt.mission._schema import DEFAULT_WEIGHTS
    from rhf_opt.planning import _fit as optimizer
    from rhf_opt.score import _batch as batch
    from rhf_opt.simulation import _rollout as scan

    active = next(k for k, v in DEFAULT_WEIGHTS.items() if v > 0)
    other = {
        **SMALL_MISSION,
        "control": {"kp_leader": 3.0, "kv_follower": 5.0},
        "vehicle": {"max_speed": 2.5, "max_accel": 3.5, "radius": 0.09},
        "reorganization": {**SMALL_MISSION["reorganization"], "comm_range": 7.0},
        "objective": {active: 2 * DEFAULT_WEIGHTS[active]},
    }
    missions = [mission_from_dict(SMALL_MISSION), mission_from_dict(other)]
    calls = [
        (scan._run_jit, lambda m: rollout(m, initial_plan(m)).positions),
        (batch._batched, lambda m: evaluate_batch(m, [initial_plan(m)] * 2)["objective"]),
    ]
    for fn, call in calls:
        first = call(missions[0])
        size = fn._cache_size()
        second = call(missions[1])
        assert fn._cache_size() == size, fn  # the second mission found the first's compilation
        assert not np.allclose(np.asarray(first), np.asarray(second))  # and its own numbers mattered
    problems = [optimizer.fit_problem(m, initial_plan(m), optimizer.Options()) for m in missions]
    treedefs = [jax.tree_util.tree_structure(p) for p in problems]
    assert treedefs[0] == treedefs[1]  # the fit's static key: one compiled value-and-gradient for both


def test_a_batch_over_the_memory_bound_is_scored_in_equal_chunks_with_the_same_scores(small_mission, monkeypatch):
    from rhf_opt.score import _batch

    m = small_mission
    rotations = [q for q in viable_role_permutations(m.nominal) if blend_keeps_shape(m.nominal, q)]
    plans = stack([as_arrays(initial_plan(m, perms=[rotations[k % len(rotations)]] * 3)) for k in range(7)])
    whole = _batch.PlanScorer(m, 7)
    per_plan = 2 * m.steps * m.n * (4 * m.d + 2 * m.n_leaders + 1) * 8
    monkeypatch.setattr(_batch, "SCORE_MEMORY_BYTES", 3 * per_plan)  # room for 3 plans a call
    chunked = _batch.PlanScorer(m, 7)
    assert whole.size == 7 and chunked.size == 3  # 7 plans in 3 calls of 3 (the last padded)
    a, b = whole(plans), chunked(plans)
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-12, err_msg=k)
