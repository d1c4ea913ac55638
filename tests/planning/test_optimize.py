import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, TURNING

from rhf_opt import Formation, in_affine_image
from rhf_opt.errors import MissionError
from rhf_opt.interop import read_trajectories
from rhf_opt.mission import mission_from_dict
from rhf_opt.planning import METHODS, FitSettings, Options, fixed_plan, heuristic_plan, optimize, solve
from rhf_opt.planning._schedules import turn_waypoints

METRIC_KEYS = {
    "path_length_m",
    "path_length_spread_m",
    "mean_speed_mps",
    "mean_speed_spread_mps",
    "mission_time_s",
    "min_clearance_m",
    "min_separation_m",
    "collisions",
    "n_reorganizations",
    "det_omega_ff_min",
    "max_formation_error_m",
    "reached_all_waypoints",
    "objective",
}


@pytest.fixture(scope="module")
def results():
    m = mission_from_dict(TURNING)
    return m, solve(m, METHODS, options=Options(fit=FitSettings(iterations=12)))


def test_schedules():
    m = mission_from_dict(TURNING)
    assert turn_waypoints(m) == [1, 2]
    assert fixed_plan(m).n_segments == 1
    h = heuristic_plan(m)
    assert h.n_segments == 3 and np.all(h.perms == np.arange(4))


def test_optimizer_result_satisfies_constraints(results):
    m, res = results
    for method, r in res.items():
        assert METRIC_KEYS <= set(r.metrics), method
        assert r.stats["method"] == method and "method" not in r.metrics
        for lead, perm in zip(r.plan.leaders, r.plan.perms):
            f = Formation.create(m.nominal, lead.tolist(), perm.tolist())  # viable leaders
            fol = list(f.followers)
            assert np.linalg.det(f.stress[np.ix_(fol, fol)]) > 0  # det(Omega_FF) > 0
            assert in_affine_image(m.nominal, m.nominal[perm])  # r in A(r_o)
        assert r.metrics["det_omega_ff_min"] > 0
        history = r.stats["history"]
        assert history and all(np.isfinite(h.get("objective", 0.0)) for h in history)


def test_optimized_beats_fixed_on_turns(results):
    _, res = results
    opt, fixed = res["optimized"].metrics, res["fixed"].metrics
    assert opt["objective"] <= min(r.metrics["objective"] for r in res.values()) + 1e-9
    assert opt["path_length_spread_m"] < fixed["path_length_spread_m"]
    assert opt["n_reorganizations"] >= 1 and fixed["n_reorganizations"] == 0
    assert opt["collisions"] == 0


def test_deterministic(results):
    m, res = results
    again = optimize(m, "optimized", options=Options(fit=FitSettings(iterations=12)))
    np.testing.assert_array_equal(again.plan.perms, res["optimized"].plan.perms)
    np.testing.assert_allclose(again.plan.waypoint_times, res["optimized"].plan.waypoint_times)


def test_bad_method():
    m = mission_from_dict(TURNING)
    with pytest.raises(MissionError, match="method = 'best'"):
        optimize(m, "best")


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "rhf_opt.cli", *args], capture_output=True, text=True, timeout=600)


def test_cli_optimize_writes_files_and_refuses_overwrite(tmp_path):
    mission = tmp_path / "m.toml"
    mission.write_text(
        'name = "cli"\n[formation]\nshape = "square"\n[time]\ndt = 0.05\nhorizon = 20.0\n'
        "[route]\nwaypoints = [[0.0, 0.0], [6.0, 0.0], [6.0, 6.0]]\nspeed = 1.0\n"
    )
    out = tmp_path / "run"
    res = run_cli("optimize", str(mission), "--out", str(out), "--iterations", "3", "--quiet", "--method", "heuristic")
    assert res.returncode == 0, res.stderr[-2000:]
    met = json.loads((out / "metrics.json").read_text())
    assert METRIC_KEYS <= set(met) and met["method"] == "heuristic"
    plan = json.loads((out / "plan.json").read_text())
    assert {"segments", "keyframes", "waypoint_times"} <= set(plan)
    assert all({"leaders", "permutation", "start_time"} <= set(s) for s in plan["segments"])
    traj = read_trajectories(out / "trajectories.csv")
    assert traj["positions"].shape[1:] == (4, 3) and np.all(traj["positions"][..., 2] == 0)
    assert (out / "trajectories.png").exists() and (out / "speeds.png").exists()
    assert '"label":"heuristic"' in (out / "report.html").read_text()
    again = run_cli("optimize", str(mission), "--out", str(out), "--iterations", "3", "--quiet")
    assert again.returncode == 2 and "--force" in again.stderr
    bad = run_cli("optimize", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "cannot read" in bad.stderr and "Traceback" not in bad.stderr
    plot = run_cli("plot", str(out))  # the figures are there: plot refuses to overwrite them
    assert plot.returncode == 2 and "already holds trajectories.png" in plot.stderr
    before = (out / "speeds.png").stat().st_mtime_ns
    plot = run_cli("plot", str(out), "--force")
    assert plot.returncode == 0, plot.stderr[-2000:]
    assert (out / "speeds.png").stat().st_mtime_ns > before
    bare = run_cli("optimize", str(mission), "--out", str(out), "--iterations", "3", "--quiet", "--method", "fixed",
                   "--no-figures", "--force")  # fmt: skip
    assert bare.returncode == 0, bare.stderr[-2000:]
    assert not (out / "report.html").exists() and not (out / "speeds.png").exists()  # nothing stale beside it


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    ["paper_sim3d", "exp4_pentagon", "hoop", "forest", "figure8", "digit1", "leader_failure", "grid20", "lattice50"],
)
def test_bundled_missions_compare(tmp_path, name):
    res = run_cli("compare", str(ROOT / "problems" / f"{name}.toml"), "--out", str(tmp_path / name), "--quiet")
    assert res.returncode == 0, res.stderr[-3000:]
    data = json.loads((tmp_path / name / "compare.json").read_text())
    assert set(data["methods"]) == set(METHODS)
