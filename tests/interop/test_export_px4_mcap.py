"""PX4 setpoints and ROS 2 MCAP logs: files read back independently and compared with the plan."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rhf_opt.errors import MissionError, UnsafeExport
from rhf_opt.interop import read_trajectories, write_run
from rhf_opt.interop.export import export_mcap, export_px4
from rhf_opt.interop.export._px4 import PX4_HEADER, enu_to_ned
from rhf_opt.mission import load_mission
from rhf_opt.plan import initial_plan
from rhf_opt.plan._check import segment_formations
from rhf_opt.score import metrics
from rhf_opt.simulation import rollout

ROOT = Path(__file__).parents[2]


@pytest.fixture(scope="module")
def forest_run(tmp_path_factory):
    """A 3D run folder with obstacles: forest.toml's initial plan."""
    mission = load_mission(ROOT / "problems" / "forest.toml")
    plan = initial_plan(mission)
    traj = rollout(mission, plan)
    out = tmp_path_factory.mktemp("forest") / "run"
    out.mkdir()
    write_run(out, mission, plan, traj, metrics(mission, plan, traj))
    return out


def test_enu_to_ned_swaps_north_and_east_and_flips_up():
    assert enu_to_ned(np.array([1.0, 2.0, 3.0])).tolist() == [2.0, 1.0, -3.0]


def test_px4_setpoints_follow_the_plan_in_ned(run_folder, tmp_path):
    res = export_px4(run_folder, tmp_path / "px4", rate=25.0, altitude=1.5, yaw="heading")
    data = read_trajectories(run_folder / "trajectories.csv")
    t = data["t"] - data["t"][0]
    for d in res["drones"]:
        text = (tmp_path / "px4" / d["file"]).read_text()
        assert text.splitlines()[0] == PX4_HEADER
        rows = np.loadtxt(tmp_path / "px4" / d["file"], delimiter=",", skiprows=1)
        assert np.all(np.diff(rows[:, 0]) <= 1 / 25 + 1e-9) and rows[-1, 0] == pytest.approx(t[-1], abs=1e-6)
        i = d["agent"]
        # independent check: north = the mission's y, east = x, down = -altitude (a 2D mission)
        north = np.interp(t, rows[:, 0], rows[:, 1])
        east = np.interp(t, rows[:, 0], rows[:, 2])
        assert np.max(np.abs(north - data["positions"][:, i, 1])) < 0.01
        assert np.max(np.abs(east - data["positions"][:, i, 0])) < 0.01
        assert np.allclose(rows[:, 3], -1.5)
        assert np.all(np.abs(rows[:, 10]) <= 360)
    assert res["max_position_error_m"] < 0.01
    out = subprocess.run(
        [sys.executable, str(tmp_path / "px4" / "fly_px4.py"), "--dry-run"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("first t=0.00 s") == len(res["drones"])


def test_px4_refuses_bad_rates_and_keeps_old_files(run_folder, tmp_path):
    with pytest.raises(MissionError, match="rate"):
        export_px4(run_folder, tmp_path / "a", rate=5.0)
    export_px4(run_folder, tmp_path / "b")
    with pytest.raises(MissionError, match="force"):
        export_px4(run_folder, tmp_path / "b")


def test_mcap_reads_back_as_ros2_messages(forest_run, tmp_path):
    from mcap_ros2.reader import read_ros2_messages

    # forest's fixed plan flies into a tree: a log of it is written only when asked for, and says so
    with pytest.raises(UnsafeExport, match=r"the worst \(plan\): clearance \(forest tree"):
        export_mcap(forest_run, tmp_path / "mcap", rate=10.0)
    res = export_mcap(forest_run, tmp_path / "mcap", rate=10.0, allow_infeasible=True)
    assert res["feasible"] is False and res["allow_infeasible"] is True
    data = read_trajectories(forest_run / "trajectories.csv")
    t = data["t"] - data["t"][0]
    mission = load_mission(forest_run / "mission.toml")
    n = data["positions"].shape[1]
    poses = {i: [] for i in range(n)}
    markers, paths = [], {}
    for m in read_ros2_messages(str(tmp_path / "mcap" / res["file"])):
        topic = m.channel.topic
        if topic.endswith("/pose"):
            poses[int(topic[3:].split("/")[0])].append((m.log_time_ns, m.ros_msg))
        elif topic.endswith("/path"):
            paths[topic] = m.ros_msg
        else:
            markers.append(m.ros_msg)
    assert set(paths) == {f"/cf{i}/path" for i in range(n)}
    for i, got in poses.items():
        times = np.array([ns for ns, _ in got]) / 1e9
        assert np.all(np.diff(times) <= 0.1 + 1e-9)  # >= 10 Hz
        assert got[0][1].header.frame_id == "world"
        p = np.array([[g.pose.position.x, g.pose.position.y, g.pose.position.z] for _, g in got])
        want = np.stack([np.interp(times, t, data["positions"][:, i, k]) for k in range(3)], axis=1)
        if mission.d == 2:
            want[:, 2] = 1.0  # the default altitude
        assert np.max(np.linalg.norm(p - want, axis=1)) < 0.01
    assert len(markers) == len(poses[0])
    first = {(mk.ns, mk.id): mk for mk in markers[0].markers}
    drones = [first[("drones", i)] for i in range(n)]
    lead = data["leader"][0]
    assert all((mk.color.r > mk.color.b) == bool(lead[i]) for i, mk in enumerate(drones))
    edges = segment_formations(mission, initial_plan(mission))[0].edges
    assert len(first[("edges", 0)].points) == 2 * len(edges)
    assert sum(ns == "obstacles" for ns, _ in first) == mission.environment.n_obstacles
    assert json.loads((tmp_path / "mcap" / "export.json").read_text())["topics"]["/formation/markers"] == len(markers)
