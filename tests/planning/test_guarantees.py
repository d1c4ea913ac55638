import json
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from conftest import ROOT
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rhf_opt.mission import mission_from_dict, random_mission, to_toml
from rhf_opt.planning import BeamSettings, FitSettings, Options, optimize, solve


def _grid(rows, cols, spacing):
    return [[spacing * i, spacing * j] for i in range(rows) for j in range(cols)]


GATED = {
    "name": "gated",
    "formation": {"shape": "square", "size": 1.2, "leaders": 3},
    "time": {"dt": 0.05, "horizon": 16.0},
    "route": {"waypoints": [[0.0, 0.0], [12.0, 0.0]], "speed": 1.2},
    "obstacles": [{"type": "gate", "center": [6.0, 0.0], "width": 1.4, "wall": 2.0}],
}


#: Small random missions of one size (4 drones, 2 turns, one horizon, no obstacles): the
#: examples share one compilation, so the default run stays fast; the slow test below draws from
#: the whole class.
SMALL = dict(dims=(2,), drones=(4, 4), turns=(2, 2), leg=(5.0, 7.0), horizon=40.0, obstacles=False)


def _never_worse(seed, iterations, **narrow):
    doc = random_mission(seed, **narrow)
    m = mission_from_dict(tomllib.loads(to_toml(doc)), f"{doc['name']}.toml")  # the generator round-trips
    res = solve(m, options=Options(beam=BeamSettings(width=2), fit=FitSettings(iterations=iterations)))
    opt = res["optimized"].metrics
    best = min(res["fixed"].metrics["objective"], res["heuristic"].metrics["objective"])
    if res["fixed"].feasible or not opt["feasible"]:  # feasible first, then the objective
        assert opt["objective"] <= best + 1e-12
    assert opt["feasible"] or not res["fixed"].feasible
    starts = {c["start"] for c in res["optimized"].stats["candidates"]}
    assert starts >= {"fixed", "heuristic"} and any(s.startswith("search ") for s in starts)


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
    res = optimize(m, "fixed", options=Options(fit=FitSettings(iterations=3)))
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
    res = optimize(m, "optimized", options=Options(fit=FitSettings(iterations=30)))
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
