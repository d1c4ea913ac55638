"""Monte Carlo: one sampler and two backends (batched rollout, closed loop), the CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT
from test_failures import SMALL_3D

from rhf_opt.errors import MissionError
from rhf_opt.flight import FlightSettings, montecarlo, run_scenarios, sample_scenarios
from rhf_opt.mission import mission_from_dict
from rhf_opt.planning import fixed_plan

# One mission object for the module: its batch evaluator compiles once (batches of 4 = the
# survivor candidates scored per reorganization, so that shape is shared too).
M3D = mission_from_dict(SMALL_3D)


def test_montecarlo_reorganization_beats_fixed_leaders():
    m = M3D
    out = montecarlo(m, fixed_plan(m), 24, "leader", seed=3, settings=FlightSettings(batch=4))
    assert set(out.metrics) == {"reorganize", "fixed"} and out.stats["runs"] == 24 and out.stats["failure"] == "leader"
    assert out.plan is not None and out.trajectory is None and not out.interrupted
    for stats in (out.metrics["reorganize"], out.metrics["fixed"]):
        assert {"success_rate", "ci95", "median_recovery_time_s", "collisions", "median_reorganization_ms"} <= set(
            stats
        )
        assert 0 <= stats["ci95"][0] <= stats["success_rate"] <= stats["ci95"][1] <= 1
    assert out.metrics["reorganize"]["success_rate"] >= 0.9
    assert out.metrics["fixed"]["success_rate"] <= 0.2
    assert out.metrics["reorganize"]["median_recovery_time_s"] >= m.heartbeat_timeout - 1e-9


def test_follower_loss_and_dropout_keep_flying():
    m = M3D
    for kind in ("follower", "dropout"):
        out = montecarlo(m, fixed_plan(m), 8, kind, seed=1, settings=FlightSettings(batch=4))
        assert out.metrics["reorganize"]["success_rate"] >= 0.75, (kind, out.metrics)


@pytest.mark.slow  # 2-3 min: without --plan it fits the timing first (a compilation) in a subprocess
def test_montecarlo_cli_on_bundled_failure_mission(tmp_path):
    out = tmp_path / "mc"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "rhf_opt.cli",
            "montecarlo",
            str(ROOT / "problems" / "leader_failure.toml"),
            "--runs",
            "40",
            "--out",
            str(out),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    data = json.loads((out / "montecarlo.json").read_text())
    assert data["runs"] == 40 and data["failure"] == "leader"
    assert data["reorganize"]["success_rate"] > data["fixed"]["success_rate"]
    assert (out / "recovery_times.png").exists()
    again = subprocess.run(
        [
            sys.executable,
            "-m",
            "rhf_opt.cli",
            "montecarlo",
            str(ROOT / "problems" / "leader_failure.toml"),
            "--runs",
            "4",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert again.returncode == 2 and "--force" in again.stderr


def test_montecarlo_bad_input():
    m = M3D
    with pytest.raises(MissionError, match="failure = 'meteor'"):
        montecarlo(m, fixed_plan(m), 4, "meteor")
    with pytest.raises(MissionError, match="runs = 0"):
        montecarlo(m, fixed_plan(m), 0, "leader")


def test_scenario_k_does_not_depend_on_how_many_are_drawn():
    m = M3D
    plan = fixed_plan(m)
    few = sample_scenarios(m, plan, "leader", 5, range(4))
    many = sample_scenarios(m, plan, "leader", 5, range(50))
    late = sample_scenarios(m, plan, "leader", 5, [3])
    for a, b in ((few[3], many[3]), (few[3], late[0])):
        assert a.failure == b.failure and np.array_equal(a.initial_error, b.initial_error)
    assert few[0].failure != few[1].failure  # and scenarios differ
    other = sample_scenarios(m, plan, "dropout", 5, range(4))  # each kind has its own stream
    assert other[0].failure.kind == "dropout" and not np.array_equal(other[0].initial_error, few[0].initial_error)


def test_results_do_not_depend_on_the_batching():
    m = M3D
    plan = fixed_plan(m)
    sc = sample_scenarios(m, plan, "leader", 2, range(4))
    a = run_scenarios(m, plan, sc, settings=FlightSettings(batch=4))
    b = run_scenarios(m, plan, sc, settings=FlightSettings(batch=2))
    for k in ("success", "collision", "settled", "landed"):
        assert np.array_equal(a[k], b[k]), k
    np.testing.assert_allclose(a["recovery_time_s"], b["recovery_time_s"], atol=1e-9)
    np.testing.assert_allclose(a["max_formation_error_m"], b["max_formation_error_m"], rtol=1e-9)


def test_no_failure_and_closed_loop_backend_fly_the_same_scenarios():
    m = M3D
    plan = fixed_plan(m)
    out = montecarlo(m, plan, 4, "none", seed=4, settings=FlightSettings(batch=4))
    calm = out.metrics["reorganize"]
    assert calm["success_rate"] == 1.0 and calm["median_recovery_time_s"] is None
    closed = montecarlo(m, plan, 2, "leader", seed=4, controller="pd")
    reorganized, fixed = closed.metrics["reorganize"], closed.metrics["fixed"]
    assert closed.stats["controller"] == "pd" and reorganized["success_rate"] >= fixed["success_rate"]
    assert closed.metrics["reorganize"]["median_reorganization_ms"] is not None


def test_a_loss_that_leaves_no_leader_set_is_a_failed_run_not_an_abort():
    pyramid = {**SMALL_3D, "formation": {"shape": "pyramid", "size": 2.0, "leaders": 4}}
    m = mission_from_dict(pyramid)
    out = montecarlo(m, fixed_plan(m), 8, "leader", seed=0, settings=FlightSettings(batch=8))
    stats = out.metrics["reorganize"]
    assert stats["landed"] > 0  # losing the apex leaves four coplanar drones
    assert stats["success_rate"] <= 1 - stats["landed"] / 8 + 1e-12


def test_follower_failure_needs_a_follower():
    m = mission_from_dict({**SMALL_3D, "formation": {"shape": "bipyramid", "size": 2.0, "leaders": 5}})
    with pytest.raises(MissionError, match="no follower to fail"):
        montecarlo(m, fixed_plan(m), 4, "follower")
