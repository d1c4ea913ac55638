"""The command line as a hostile user meets it: clean errors (exit 2), no overwrites, Ctrl-C."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT

from rhf_opt.cli import main
from rhf_opt.interop import read_plan

EXP4 = str(ROOT / "problems" / "exp4_pentagon.toml")


def run(argv, capsys):
    rc = main(argv)
    return rc, capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, match",
    [
        (["simulate", EXP4, "--plan", "PLAN", "--out", "OUT", "--horizon", "0"], "--horizon: 0 must be at least 1"),
        (["simulate", EXP4, "--plan", "PLAN", "--out", "OUT", "--horizon", "-1"], "--horizon: -1 must be at least 1"),
        (["montecarlo", EXP4, "--out", "OUT", "--runs", "0"], "--runs: 0 must be at least 1"),
        (["montecarlo", EXP4, "--out", "OUT", "--batch", "0"], "--batch: 0 must be at least 1"),
        (["montecarlo", EXP4, "--out", "OUT", "--seed", "-1"], "--seed: -1 must be at least 0"),
        (["animate", "DIR", "--frames", "0"], "--frames: 0 must be at least 2"),
        (["simulate", EXP4, "--plan", "PLAN", "--out", "OUT", "--wind", "nan"], "--wind: nan must be a finite number"),
        (["optimize", EXP4, "--out", "OUT", "--iterations", "x"], "--iterations: 'x' is not an integer"),
    ],
)
def test_bad_numbers_are_usage_errors(argv, match, tmp_path, capsys):
    argv = [a.replace("OUT", str(tmp_path / "o")) for a in argv]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert match in capsys.readouterr().err


@pytest.fixture(scope="module")
def exp4_plan(tmp_path_factory):
    from rhf_opt.mission import load_mission
    from rhf_opt.planning import fixed_plan

    m = load_mission(EXP4)
    path = tmp_path_factory.mktemp("plan") / "plan.json"
    path.write_text(json.dumps({"mission": m.name, **fixed_plan(m).to_dict()}))
    return path


def test_out_under_a_file_and_physical_magnitudes(exp4_plan, tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    rc, err = run(["simulate", EXP4, "--plan", str(exp4_plan), "--out", str(tmp_path / "afile" / "sub")], capsys)
    assert rc == 2 and "is a file, not a folder" in err
    rc, err = run(["simulate", EXP4, "--plan", str(exp4_plan), "--out", str(tmp_path / "w"), "--wind", "1e308"], capsys)
    assert rc == 2 and "disturbance.wind = 1e+308 must be a number from 0 to 50" in err


def test_every_file_a_command_writes_is_checked_first(exp4_plan, tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "speeds.png").write_text("mine")  # not one of the three result files, still not overwritten
    rc, err = run(["simulate", EXP4, "--plan", str(exp4_plan), "--out", str(out)], capsys)
    assert rc == 2 and "already holds speeds.png" in err and (out / "speeds.png").read_text() == "mine"
    cmp_out = tmp_path / "cmp"
    (cmp_out / "optimized").mkdir(parents=True)
    (cmp_out / "optimized" / "plan.json").write_text("{}")
    t0 = time.perf_counter()
    rc, err = run(["compare", EXP4, "--out", str(cmp_out), "--quiet"], capsys)
    assert rc == 2 and "optimized: already holds plan.json" in err
    assert not (cmp_out / "fixed").exists() and time.perf_counter() - t0 < 30  # refused before any optimization
    (cmp_out / "optimized" / "plan.json").unlink()
    (cmp_out / "report.html").write_text("mine")  # the methods' page is checked as well
    rc, err = run(["compare", EXP4, "--out", str(cmp_out), "--quiet"], capsys)
    assert rc == 2 and "already holds report.html" in err and (cmp_out / "report.html").read_text() == "mine"


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_in_optimize_writes_the_best_plan_and_exits_with_its_code(tmp_path, signum, code):
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "rhf_opt.cli",
        "optimize",
        EXP4,
        "--out",
        str(out),
        "--iterations",
        "400",
        "--no-figures",
    ]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    proc.stderr.read(1)  # the progress bar has started: the search is under way
    time.sleep(1.0)
    proc.send_signal(signum)
    time.sleep(0.3)
    proc.send_signal(signum)  # a second signal still leaves the best plan
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == code, err[-2000:]
    assert "Traceback" not in err and "interrupted; wrote" in err
    met = json.loads((out / "metrics.json").read_text())
    assert met["interrupted"] is True and met["interrupted_in"] in ("search", "continuous", "evaluation")
    from rhf_opt.mission import load_mission

    read_plan(out / "plan.json", load_mission(EXP4))  # a valid plan for the mission
    assert (out / "trajectories.csv").stat().st_size > 0 and not (out / ".rhf-opt.lock").exists()


def test_simulate_fails_a_flight_that_left_its_plan_even_when_a_fallback_brought_it_back(
    exp4_plan, tmp_path, capsys, monkeypatch
):
    import importlib

    sim = importlib.import_module("rhf_opt.flight._closed_loop")
    real = sim.make_controller

    class Runaway:  # every drone off at full acceleration, posing as OSQP
        name = "osqp"

        def __init__(self, max_accel):
            self.max_accel = max_accel

        def __call__(self, p, v, p_ref, v_ref, a_ref):
            a = np.zeros_like(p)
            a[:, 0] = self.max_accel
            return a, True

    monkeypatch.setattr(
        sim,
        "make_controller",
        lambda name, mission, horizon=20: (
            Runaway(mission.vehicle.max_accel) if name == "osqp" else real(name, mission, horizon)
        ),
    )
    rc, err = run(
        [
            "simulate",
            EXP4,
            "--plan",
            str(exp4_plan),
            "--controller",
            "osqp",
            "--out",
            str(tmp_path / "s"),
            "--no-figures",
        ],
        capsys,
    )
    met = json.loads((tmp_path / "s" / "metrics.json").read_text())
    assert met["fallbacks"][0]["to"] == "pd" and not met["ended_off_plan"]  # PD brought every drone back
    assert rc == 3 and met["diverged"] and "left its plan at t = " in err and "back on it at the end" in err


def test_simulate_flies_the_missions_events_and_a_collision_fails(tmp_path, capsys):
    from rhf_opt.mission import load_mission
    from rhf_opt.plan import initial_plan

    mission = tmp_path / "line.toml"
    mission.write_text(
        'name = "line"\n'
        '[formation]\nshape = "square"\nsize = 1.2\n'
        "[time]\ndt = 0.05\nhorizon = 30.0\n"
        "[route]\nwaypoints = [[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]]\nspeed = 1.5\n"
        '[[events]]\nkind = "obstacle"\ntime = 2.0\n'
        'obstacle = { type = "cylinder", center = [8.0, 0.0], radius = 0.2 }\n'
    )
    m = load_mission(mission)
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps({"mission": m.name, **initial_plan(m).to_dict()}))
    out = tmp_path / "flight"
    argv = ["simulate", str(mission), "--plan", str(plan), "--controller", "pd", "--out", str(out), "--quiet"]
    rc, err = run([*argv, "--no-figures"], capsys)
    assert rc == 3 and "collisions in flight" in err and "events[0] (cylinder)" in err
    met = json.loads((out / "metrics.json").read_text())
    assert met["events"] == [
        {"event": 0, "kind": "obstacle", "obstacle": "events[0] (cylinder)", "time_s": 2.0, "detected_s": 2.0}
    ]
    assert met["min_clearance_m"] < 0 and not met["feasible"]
