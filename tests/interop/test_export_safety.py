"""Nothing unsafe is exported: an infeasible plan, a run folder whose files disagree, written
curves that break a constraint as the vehicle flies them, coordinates float32 cannot hold."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import RUN_MISSION_TOML

from rhf_opt.cli import main
from rhf_opt.errors import MissionError, UnsafeExport
from rhf_opt.interop import write_run
from rhf_opt.interop.export import _crazyswarm2, export_crazyswarm2, export_mcap, export_px4
from rhf_opt.mission import load_mission
from rhf_opt.plan import initial_plan
from rhf_opt.score import metrics
from rhf_opt.simulation import rollout

EXPORTS = {"crazyswarm2": export_crazyswarm2, "px4": export_px4, "mcap": export_mcap}
#: a post beside the route: the initial plan's agent 4 flies into it
POST = '\n[[obstacles]]\ntype = "cylinder"\ncenter = [2.0, 0.55]\nradius = 0.2\n'


def _run(root, extra=""):
    root.mkdir(parents=True, exist_ok=True)
    (root / "src.toml").write_text(RUN_MISSION_TOML + extra)
    mission = load_mission(root / "src.toml")
    plan = initial_plan(mission)
    traj = rollout(mission, plan)
    (root / "run").mkdir()
    write_run(root / "run", mission, plan, traj, metrics(mission, plan, traj))
    return root / "run"


@pytest.fixture(scope="module")
def infeasible(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("infeasible"), POST)


@pytest.mark.parametrize("fmt", list(EXPORTS))
def test_an_infeasible_plan_is_refused_in_every_format_unless_allowed(infeasible, tmp_path, fmt, capsys):
    assert main(["export", str(infeasible), "--format", fmt, "--out", str(tmp_path / "a")]) == 3
    err = capsys.readouterr().err
    assert "refused: " in err and "the worst (plan): clearance (obstacles[0] (cylinder)): agent 4" in err
    assert not (tmp_path / "a" / "export.json").exists()
    assert main(["export", str(infeasible), "--format", fmt, "--out", str(tmp_path / "b"), "--allow-infeasible"]) == 0
    assert "warning: wrote an infeasible export (--allow-infeasible)" in capsys.readouterr().err
    record = json.loads((tmp_path / "b" / "export.json").read_text())
    assert record["feasible"] is False and record["allow_infeasible"] is True
    assert record["violations"][0]["constraint"] == "clearance" and record["violations"][0]["found_in"] == "plan"


def test_a_run_folder_whose_files_disagree_is_refused(run_folder, tmp_path, capsys):
    edited = tmp_path / "edited"
    shutil.copytree(run_folder, edited)
    lines = (edited / "trajectories.csv").read_text().splitlines()
    row = lines[100].split(",")
    row[5] = f"{float(row[5]) + 5.0:.5f}"  # agent 2 moved 5 m
    lines[100] = ",".join(row)
    (edited / "trajectories.csv").write_text("\n".join(lines) + "\n")
    assert main(["export", str(edited), "--out", str(tmp_path / "x")]) == 2
    assert "trajectories.csv: not the file this run wrote" in capsys.readouterr().err
    # a plan.json edited under unchanged trajectories: they are no longer its rollout
    replanned = tmp_path / "replanned"
    shutil.copytree(run_folder, replanned)
    plan = json.loads((replanned / "plan.json").read_text())
    plan["keyframes"][0]["A"][0][0] *= 1.2
    (replanned / "plan.json").write_text(json.dumps(plan))
    assert main(["export", str(replanned), "--format", "px4", "--out", str(tmp_path / "y")]) == 2
    assert "from plan.json's rollout: the two files disagree" in capsys.readouterr().err


def test_written_curves_are_checked_as_the_vehicle_flies_them(run_folder, tmp_path, monkeypatch):
    """A fit within its tolerance (1.5 m; the shift is 1.08 m) that brings drone 0 beside drone 1:
    the plan is feasible, the written polynomials (evaluated in float32) are not, and the export
    says where."""
    fit = _crazyswarm2.fit_trajectory
    run = json.loads((run_folder / "plan.json").read_text())
    assert run["mission"] == "run_small"
    mission = load_mission(run_folder / "mission.toml")
    start = np.asarray(rollout(mission, initial_plan(mission)).positions)[0]
    shift = 0.9 * (start[1] - start[0])
    calls = []

    def toward_drone_1(t, pos, *args):
        poly = fit(t, pos, *args)
        if not calls:  # drone 0's first fit
            poly.coefficients[:, :2, 0] += shift
        calls.append(1)
        return poly

    monkeypatch.setattr(_crazyswarm2, "fit_trajectory", toward_drone_1)
    with pytest.raises(UnsafeExport, match=r"the worst \(written\): separation: agents \[0, 1\]"):
        export_crazyswarm2(run_folder, tmp_path / "cs", tolerance=1.5)
    calls.clear()
    record = export_crazyswarm2(run_folder, tmp_path / "cs", tolerance=1.5, allow_infeasible=True)
    assert record["violations"][0]["found_in"] == "written" and not record["feasible"]


def test_the_default_tolerance_is_a_fifth_of_the_margin(run_folder, tmp_path):
    record = export_crazyswarm2(run_folder, tmp_path / "cs")
    assert record["tolerance_m"] == pytest.approx(load_mission(run_folder / "mission.toml").vehicle.safety_margin / 5)
    assert record["max_position_error_m"] <= record["tolerance_m"] and record["feasible"]


@pytest.mark.parametrize("fmt", ["crazyswarm2", "px4"])
def test_an_altitude_float32_cannot_hold_at_the_error_allowed_is_refused(run_folder, tmp_path, fmt):
    with pytest.raises(MissionError, match=r"a coordinate reaches 1e\+06 m, where the vehicle's float32 arithmetic"):
        EXPORTS[fmt](run_folder, tmp_path / "x", altitude=1e6)
    assert EXPORTS[fmt](run_folder, tmp_path / "ok", altitude=100.0)["feasible"]


def test_options_a_format_ignores_are_refused(run_folder, tmp_path, capsys):
    assert main(["export", str(run_folder), "--rate", "30", "--out", str(tmp_path / "x")]) == 2
    assert "--rate: Crazyswarm2 flies polynomials" in capsys.readouterr().err
    assert main(["export", str(run_folder), "--format", "px4", "--tolerance", "0.1", "--out", str(tmp_path / "y")]) == 2
    assert "--tolerance: only crazyswarm2 fits curves" in capsys.readouterr().err
