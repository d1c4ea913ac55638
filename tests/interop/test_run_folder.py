"""Run folders are validated on read: a damaged file is one line naming the file, line and field."""

import json
import shutil

import pytest
from conftest import ROOT

from rhf_opt.errors import MissionError
from rhf_opt.interop import read_plan, read_run


def _copy(run_folder, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(run_folder, out)
    return out


def test_a_whole_run_folder_reads_back(run_folder):
    run = read_run(run_folder)
    t, pos = run.trajectories["t"], run.trajectories["positions"]
    assert pos.shape == (run.mission.steps + 1, run.mission.n, 3) and t[1] - t[0] == pytest.approx(run.mission.dt)
    assert run.plan.n_segments == 3 and run.metrics["feasible"] in (True, False)


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda text: text[: len(text) // 2], r"line \d+: (\d+ fields, expected 13|the file ends inside a sample)"),
        (
            lambda text: text.replace(text.split("\n")[7].split(",")[5], "nan", 1),
            r"line \d+: \w+ = 'nan' is not a finite",
        ),
        (lambda text: text.replace("leader", "boss", 1), r"line \d+: role = 'boss', expected leader or follower"),
        (lambda text: text.replace("t,agent", "time,agent", 1), r"line 1: expected the header"),
        (lambda text: "", r"line 1: expected the header"),
    ],
)
def test_a_damaged_trajectories_csv_is_named(run_folder, tmp_path, damage, message):
    out = _copy(run_folder, tmp_path)
    path = out / "trajectories.csv"
    path.write_text(damage(path.read_text()))
    with pytest.raises(MissionError, match=message) as exc:
        read_run(out)
    assert str(exc.value).startswith(str(path)) and "\n" not in str(exc.value)


def test_a_cut_row_names_its_line(run_folder, tmp_path):
    out = _copy(run_folder, tmp_path)
    path = out / "trajectories.csv"
    lines = path.read_text().split("\n")
    path.write_text("\n".join(lines[:40]) + "\n" + lines[40][:20] + "\n")  # killed mid-copy
    with pytest.raises(MissionError, match=r"line 41: \d fields, expected 13"):
        read_run(out)


@pytest.mark.parametrize(
    "plan, message",
    [
        ("", "not valid JSON"),
        (b'{"mission": "\xbe"}', "not valid JSON"),  # bytes that are not UTF-8
        ("{}", "malformed plan data"),
        (None, r"plan.waypoint_times: contains a non-finite value"),
    ],
)
def test_a_damaged_plan_is_named(run_folder, tmp_path, plan, message):
    out = _copy(run_folder, tmp_path)
    if plan is None:
        data = json.loads((out / "plan.json").read_text())
        data["waypoint_times"][1] = float("nan")
        plan = json.dumps(data)
    (out / "plan.json").write_bytes(plan if isinstance(plan, bytes) else plan.encode())
    with pytest.raises(MissionError, match=message):
        read_run(out)


def test_a_damaged_metrics_json_is_named(run_folder, tmp_path):
    out = _copy(run_folder, tmp_path)
    (out / "metrics.json").write_text('{"objective": 1.0')
    with pytest.raises(MissionError, match="metrics.json: not valid JSON"):
        read_run(out)


def test_a_run_folder_records_the_inputs_as_loaded_not_as_they_are_at_the_end(tmp_path):
    """The mission and its map changed, then deleted, while a run works: the folder holds the bytes
    that ran, and a folder whose map is then swapped is refused by every reader."""
    import numpy as np
    from conftest import RUN_MISSION_TOML

    from rhf_opt.interop import write_run
    from rhf_opt.interop._run_folder import changed_inputs
    from rhf_opt.mission import load_mission
    from rhf_opt.plan import initial_plan
    from rhf_opt.score import metrics
    from rhf_opt.simulation import rollout

    src = tmp_path / "src"
    (src / "maps").mkdir(parents=True)
    cloud = np.array([[2.0, 2.5], [2.1, 2.5], [2.0, 2.6]])
    np.save(src / "maps" / "posts.npy", cloud)
    entry = 'type = "map"\nfile = "maps/posts.npy"\nextent = [[-3.0, -3.0], [9.0, 6.0]]\n'
    text = RUN_MISSION_TOML + "\n[[obstacles]]\n" + entry
    (src / "m.toml").write_text(text)
    mission = load_mission(src / "m.toml")
    plan = initial_plan(mission)
    traj = rollout(mission, plan)
    met = metrics(mission, plan, traj)
    # mid-run: the radius edited, the map replaced by a wall across the route, then both deleted
    (src / "m.toml").write_text(text.replace("size = 1.2", "size = 3.0"))
    np.save(src / "maps" / "posts.npy", np.array([[3.0, 0.0], [3.0, 0.1]]))
    (src / "m.toml").unlink()
    (src / "maps" / "posts.npy").unlink()
    out = tmp_path / "run"
    out.mkdir()
    write_run(out, mission, plan, traj, met)
    assert (out / "mission.toml").read_text() == text
    assert np.array_equal(np.load(out / "maps" / "posts.npy"), cloud)
    run = read_run(out)
    assert run.metrics["min_clearance_m"] == pytest.approx(met["min_clearance_m"])
    assert changed_inputs(run.mission, out / "plan.json") == []
    np.save(out / "maps" / "posts.npy", np.array([[3.0, 0.0], [3.0, 0.1]]))
    with pytest.raises(MissionError, match=r"posts.npy: not the file this run was made with"):
        read_run(out)


def test_check_warns_when_a_plan_was_made_with_other_inputs(run_folder, tmp_path, capsys):
    import json

    from rhf_opt.cli import main

    copy = _copy(run_folder, tmp_path)
    text = (copy / "mission.toml").read_text()
    assert main(["check", str(copy / "mission.toml"), "--plan", str(copy / "plan.json")]) == 0
    assert "warning" not in capsys.readouterr().err
    (copy / "mission.toml").write_text(text.replace("horizon = 12.0", "horizon = 13.0"))
    assert main(["check", str(copy / "mission.toml"), "--plan", str(copy / "plan.json")]) == 0
    out, err = capsys.readouterr()
    assert "mission.toml is not the file" in err and "plan.json was made with" in err
    assert json.loads(out)["changed_inputs"] == [str(copy / "mission.toml")]
    with pytest.raises(MissionError, match=r"mission.toml: not the file this run was made with"):
        read_run(copy)


def test_bad_plans_are_refused_with_the_file_named(tmp_path):
    from rhf_opt.mission import load_mission
    from rhf_opt.planning import fixed_plan

    m = load_mission(ROOT / "problems" / "exp4_pentagon.toml")
    data = {"mission": m.name, **fixed_plan(m).to_dict()}
    cases = {
        "float": (
            lambda d: d["segments"][0].__setitem__("leaders", [0.5, 1, 2]),
            r"leaders\[0\] = 0.5 is not an agent index",
        ),
        "string": (
            lambda d: d["segments"][0].__setitem__("leaders", ["0", 1, 2]),
            r"leaders\[0\] = '0' is not an agent index",
        ),
        "huge": (lambda d: d["segments"][0].__setitem__("leaders", [0, 1, 2**40]), r"leaders\[2\] = 1099511627776"),
        "mission": (lambda d: d.__setitem__("mission", "other"), "a plan for mission 'other', not for 'exp4_pentagon'"),
    }
    for name, (mutate, match) in cases.items():
        d = json.loads(json.dumps(data))
        mutate(d)
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(d))
        with pytest.raises(MissionError, match=f"{name}.json: .*{match}"):
            read_plan(path, m)
