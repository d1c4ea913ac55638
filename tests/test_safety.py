"""Issue 10: the optimizer is never worse than its baselines and never hands back an unsafe plan
as a good one (feasible / violations, exit 3), bounded keyframes, gates, random missions."""

import dataclasses
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rhf_opt.errors import MissionError
from rhf_opt.mission import mission_from_dict, obstacle_distances, random_mission, signed_distance, to_toml
from rhf_opt.plan import _keyframes as shape_keys
from rhf_opt.plan import as_arrays, initial_plan, with_noop_switches
from rhf_opt.planning import (
    Options,
    blend_fits,
    collapse,
    evaluate,
    fit_problem,
    fixed_plan,
    hard_score,
    heuristic_plan,
    optimize,
    solve,
)
from rhf_opt.score import metrics, violations
from rhf_opt.simulation import rollout

ROOT = Path(__file__).resolve().parents[1]


def _grid(rows, cols, spacing):
    return [[spacing * i, spacing * j] for i in range(rows) for j in range(cols)]


# ---------------------------------------------------------------------------------------------
# Bounded keyframes


@settings(max_examples=30, deadline=None)
@given(st.sampled_from([2, 3]), st.integers(0, 2**31 - 1))
def test_keyframes_stay_within_the_scale(d, seed):
    rng = np.random.default_rng(seed)
    q = 3
    params = {
        "left": rng.normal(0, 2, (q, shape_keys.n_angles(d))),
        "stretch": rng.normal(0, 4, (q, d)),
        "right": rng.normal(0, 2, (q, shape_keys.n_angles(d))),
    }
    keys = np.asarray(shape_keys.keyframe_matrices(jax.tree_util.tree_map(jnp.asarray, params), jnp.array([0.5, 1.5])))
    sv = np.linalg.svd(keys, compute_uv=False)
    assert np.all(sv >= 0.5 - 1e-9) and np.all(sv <= 1.5 + 1e-9)
    assert np.all(np.linalg.det(keys) > 0)  # never a reflection
    back = shape_keys.keyframe_matrices(
        jax.tree_util.tree_map(jnp.asarray, shape_keys.keyframe_params(keys, (0.5, 1.5))), jnp.array([0.5, 1.5])
    )
    np.testing.assert_allclose(np.asarray(back), keys, atol=1e-6)  # params() inverts keys()


def test_keyframe_gradient_is_finite_at_identity():
    p = jax.tree_util.tree_map(jnp.asarray, shape_keys.keyframe_params(np.eye(3)[None], (0.5, 1.5)))
    g = jax.grad(lambda p: jnp.sum(shape_keys.keyframe_matrices(p, jnp.array([0.5, 1.5])) ** 2))(p)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(g))


# ---------------------------------------------------------------------------------------------
# Gates, the safety check and its report


GATED = {
    "name": "gated",
    "formation": {"shape": "square", "size": 1.2, "leaders": 3},
    "time": {"dt": 0.05, "horizon": 16.0},
    "route": {"waypoints": [[0.0, 0.0], [12.0, 0.0]], "speed": 1.2},
    "obstacles": [{"type": "gate", "center": [6.0, 0.0], "width": 1.4, "wall": 2.0}],
}


def test_gate_is_a_wall_with_an_opening():
    m = mission_from_dict(GATED)
    assert m.obstacle_names == ("obstacles[0] (gate)",) * 2
    sd = np.asarray(signed_distance(m.environment, jnp.array([[6.0, 0.0], [6.0, 1.2], [6.0, -2.0], [6.0, 3.0]])))
    assert sd[0] > 0.6 and sd[1] < 0 and sd[2] < 0 and sd[3] > 0  # opening, walls, beyond the walls
    three = dict(
        GATED,
        formation={"shape": "pyramid", "size": 1.2, "leaders": 4},
        route={"waypoints": [[0.0, 0.0, 2.0], [12.0, 0.0, 2.0]], "speed": 1.2},
        obstacles=[{"type": "gate", "center": [6.0, 0.0, 2.0], "width": 1.4, "height": 1.2}],
    )
    m3 = mission_from_dict(three)
    d = np.asarray(obstacle_distances(m3.environment, jnp.array([[6.0, 0.0, 2.0], [6.0, 0.0, 3.0]])))
    assert d.shape == (2, 4 + 2) and d[0, :4].min() > 0.5 and d[1, :4].min() < 0  # the lintel blocks z = 3
    with pytest.raises(MissionError, match=r"obstacles\[0\]\.width"):
        mission_from_dict(dict(GATED, obstacles=[{"type": "gate", "center": [6.0, 0.0]}]))


def test_violations_name_agents_obstacles_and_times():
    m = mission_from_dict(GATED)
    plan = fixed_plan(m)  # the 1.7 m wide square at full size cannot pass a 1.4 m opening
    traj = rollout(m, plan)
    found = violations(m, plan, traj)
    assert found and found[0]["constraint"] == "clearance" and found[0]["obstacle"] == "obstacles[0] (gate)"
    assert {"constraint", "time_s", "agents", "value", "limit"} <= set(found[0])
    assert 3.0 < found[0]["time_s"] < 12.0 and found[0]["value"] < 0.1
    met = metrics(m, plan, traj)
    assert met["feasible"] is False and met["n_violations"] == len(found)
    wide = mission_from_dict(dict(GATED, obstacles=[{"type": "gate", "center": [6.0, 0.0], "width": 3.0}]))
    assert metrics(wide, fixed_plan(wide), rollout(wide, fixed_plan(wide)))["violations"] == []


def test_separation_violation_is_found():
    m = mission_from_dict(GATED)
    plan = fixed_plan(m)
    traj = rollout(m, plan)
    pos = np.asarray(traj.positions).copy()
    pos[100, 1] = pos[100, 0] + [0.2, 0.0]  # agents 0 and 1 overlap at t = 5 s
    bad = dataclasses.replace(traj, positions=pos)
    sep = [v for v in violations(m, plan, bad) if v["constraint"] == "separation"]
    assert sep and sep[0]["agents"] == [0, 1] and abs(sep[0]["time_s"] - 5.0) < 1e-9
    assert abs(sep[0]["value"] - (0.2 - 2 * m.vehicle.radius)) < 1e-9


def test_safety_margin_and_scale_are_validated():
    with pytest.raises(MissionError, match="vehicle.safety_margin"):
        mission_from_dict(dict(GATED, vehicle={"safety_margin": -0.1}))
    with pytest.raises(MissionError, match="vehicle.safety_margin"):  # the nominal shape itself would violate it
        mission_from_dict(dict(GATED, vehicle={"safety_margin": 1.0}))
    with pytest.raises(MissionError, match="maneuver.scale"):
        mission_from_dict(dict(GATED, maneuver={"scale": [1.2, 1.5]}))
    m = mission_from_dict(dict(GATED, vehicle={"safety_margin": 0.3}, maneuver={"scale": [0.6, 1.2]}))
    assert m.vehicle.safety_margin == 0.3 and m.scale == (0.6, 1.2)


def test_horizon_check_agrees_with_the_initial_timing():
    # 24 m at 1.2 m/s is 20 s of cruise, but starting and stopping at rest takes 1.5x on a lone leg
    doc = dict(
        GATED,
        route={"waypoints": [[0.0, 0.0], [24.0, 0.0]], "speed": 1.2},
        time={"dt": 0.05, "horizon": 25.0},
        obstacles=[],
    )
    with pytest.raises(MissionError, match="starting and stopping at rest, it takes 30.0 s"):
        mission_from_dict(doc)


def test_no_op_switches_are_not_reorganizations():
    m = mission_from_dict(GATED)
    one = fixed_plan(m)
    padded = initial_plan(m, switch_times=[5.0], leaders=np.repeat(one.leaders, 2, 0), perms=np.repeat(one.perms, 2, 0))
    met = metrics(m, padded, rollout(m, padded))
    assert met["n_reorganizations"] == 0 and met["switch_times_s"] == []
    assert collapse(padded).n_segments == 1
    np.testing.assert_allclose(
        np.asarray(rollout(m, collapse(padded)).positions), np.asarray(rollout(m, padded).positions), atol=1e-12
    )


def test_inert_padding_rolls_out_exactly_the_shorter_plan():
    # a heuristic schedule (real switches) padded with segments after the horizon: same rollout
    # and objective as the plan itself, which is how a collapsed plan is scored without compiling
    m = mission_from_dict(GATED)
    plan = heuristic_plan(m)
    padded = with_noop_switches(plan, m.steps * m.dt + 1.0 + np.arange(2), 1.0)
    assert padded.n_segments == plan.n_segments + 2
    traj, j, _ = evaluate(m, plan)
    traj_p, j_p, _ = hard_score(fit_problem(m, padded, Options()), as_arrays(padded))
    np.testing.assert_allclose(np.asarray(traj_p.positions), np.asarray(traj.positions), atol=1e-12)
    assert j_p == pytest.approx(j, abs=1e-12)


def test_a_relabelling_too_fast_for_the_vehicles_is_not_a_candidate():
    doc = {
        "name": "wide",
        "formation": {"nominal": _grid(4, 5, 1.5), "leaders": 3},
        "vehicle": {"max_speed": 2.0},
        "time": {"dt": 0.05, "horizon": 60.0},
        "route": {"waypoints": [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0]], "speed": 1.4},
        "maneuver": {"transition": 4.0},
    }
    m = mission_from_dict(doc)
    n = m.n
    half_turn = tuple(n - 1 - i for i in range(n))  # the grid turned by 180 degrees
    assert not blend_fits(m, tuple(range(n)), half_turn, np.pi / 2)  # 90 deg turn: a 90 deg residual swing
    slow = mission_from_dict(dict(doc, vehicle={"max_speed": 5.0}))
    assert blend_fits(slow, tuple(range(n)), half_turn, np.pi / 2)


# ---------------------------------------------------------------------------------------------
# The optimizer's promises


#: Small random missions of one size (4 drones, 2 turns, one horizon, no obstacles): the
#: examples share one compilation, so the default run stays fast; the slow test below draws from
#: the whole class.
SMALL = dict(dims=(2,), min_drones=4, max_drones=4, max_turns=2, leg=(5.0, 7.0), horizon=40.0, obstacles=False)


def _never_worse(seed, iterations, **narrow):
    doc = random_mission(seed, **narrow)
    m = mission_from_dict(tomllib.loads(to_toml(doc)), f"{doc['name']}.toml")  # the generator round-trips
    res = solve(m, iterations=iterations, beam=2)
    opt = res["optimized"].metrics
    best = min(res["fixed"].metrics["objective"], res["heuristic"].metrics["objective"])
    if res["fixed"].feasible or not opt["feasible"]:  # feasible first, then the objective
        assert opt["objective"] <= best + 1e-12
    assert opt["feasible"] or not res["fixed"].feasible
    assert {c["start"] for c in opt["candidates"]} >= {"fixed", "heuristic", "beam 1"}


@settings(max_examples=2, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.integers(0, 10_000))
def test_optimized_is_never_worse_than_the_baselines(seed):
    _never_worse(seed, 6, **SMALL)


@pytest.mark.slow
@settings(max_examples=4, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.integers(0, 10_000))
def test_optimized_is_never_worse_on_any_random_mission(seed):
    _never_worse(seed, 20)


def test_fixed_flies_the_nominal_shape():
    doc = random_mission(1, **SMALL)  # the property test's mission size: its compilation is reused
    m = mission_from_dict(doc)
    assert m.optimize_shape
    res = optimize(m, "fixed", iterations=3)
    np.testing.assert_allclose(res.plan.shape_keys, np.broadcast_to(np.eye(2), res.plan.shape_keys.shape), atol=1e-9)


def test_twenty_drones_plan_is_feasible():
    doc = {
        "name": "grid20_small",
        "formation": {"nominal": _grid(4, 5, 1.2), "leaders": 3},
        "vehicle": {"max_speed": 2.0, "max_accel": 3.0},
        "time": {"dt": 0.08, "horizon": 34.08},
        "route": {"waypoints": [[0.0, 0.0], [12.0, 0.0], [12.0, 12.0], [20.0, 16.0]], "speed": 1.4},
        "maneuver": {"transition": 2.0},
        "reorganization": {"max": 2},
        "obstacles": [{"type": "gate", "center": [12.0, 6.0], "yaw_deg": 90.0, "width": 4.0, "wall": 2.0}],
    }
    m = mission_from_dict(doc)
    res = optimize(m, "optimized", iterations=30)
    assert res.feasible, res.metrics["violations"][:3]
    assert res.metrics["collisions"] == 0


def test_impassable_gate_is_reported_infeasible_with_exit_3(tmp_path):
    doc = dict(GATED, obstacles=[{"type": "gate", "center": [6.0, 0.0], "width": 0.45, "wall": 2.0}])
    path = tmp_path / "impassable.toml"
    path.write_text(to_toml(doc), encoding="utf-8")
    out = tmp_path / "run"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "rhf_opt.cli",
            "optimize",
            str(path),
            "--out",
            str(out),
            "--iterations",
            "3",
            "--quiet",
            "--no-figures",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 3, proc.stderr
    assert "infeasible" in proc.stderr and "obstacles[0] (gate)" in proc.stderr
    assert len([line for line in proc.stderr.splitlines() if line.startswith("  ")]) <= 6
    met = json.loads((out / "metrics.json").read_text())
    assert met["feasible"] is False and met["violations"] and (out / "plan.json").is_file()
