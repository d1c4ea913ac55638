"""Obstacles from map files: formats, placement, the distance grid against the exact distance,
the named errors, and the same forest as cylinders and as its scan."""

import copy
import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT
from hypothesis import given
from hypothesis import strategies as st

from rhf_opt.errors import MissionError
from rhf_opt.flight import FlightSettings, simulate
from rhf_opt.interop import read_plan, write_run
from rhf_opt.mission import load_mission, mission_from_dict, signed_distance
from rhf_opt.mission._clearance import exact_distances
from rhf_opt.mission._grid import distance_grid, grid_distance
from rhf_opt.mission._map import obstacle_map
from rhf_opt.mission._scan import scan_points, write_cloud
from rhf_opt.plan import initial_plan
from rhf_opt.planning import evaluate

#: a 2D pentagon crossing a region where one post of radius 0.25 stands beside the route
POST = np.array([3.0, 2.2])


def _post_points(spacing=0.02, height=None):
    a = np.linspace(0, 2 * np.pi, int(2 * np.pi * 0.25 / spacing), endpoint=False)
    ring = POST + 0.25 * np.stack([np.cos(a), np.sin(a)], -1)
    if height is None:
        return ring
    return np.concatenate([np.column_stack([ring, np.full(len(ring), z)]) for z in np.linspace(0, height, 20)])


def _mission(map_entry, **route):
    return mission_from_dict(
        {
            "name": "post",
            "formation": {"shape": "pentagon", "size": 1.0, "leaders": 3},
            "time": {"dt": 0.05, "horizon": 20.0},
            "route": {"waypoints": route.get("waypoints", [[0.0, 0.0], [6.0, 0.0]]), "speed": 1.0},
            "obstacles": [{"type": "map", "extent": [[-1.0, -2.0], [7.0, 3.0]], **map_entry}],
        }
    )


def _write(path, points):
    if path.suffix == ".npy":
        np.save(path, points)
    elif path.suffix == ".csv":
        path.write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in points[:, :2]))
    elif path.suffix == ".xyz":
        path.write_text("\n".join(" ".join(map(str, p)) for p in points))
    elif path.suffix == ".ply":
        write_cloud(path, points)
    elif path.suffix == ".pcd":
        from pypcd4 import PointCloud

        xyz = points if points.shape[1] == 3 else np.column_stack([points, np.zeros(len(points))])
        PointCloud.from_xyz_points(xyz.astype(np.float32)).save(path)
    return path


@pytest.mark.parametrize("suffix", [".npy", ".csv", ".xyz", ".ply", ".pcd"])
def test_every_point_cloud_format_reads_the_same_post(tmp_path, suffix):
    m = _mission({"file": str(_write(tmp_path / f"post{suffix}", _post_points()))})
    (cloud,) = m.maps
    assert cloud.kind == "points" and len(cloud.points) == len(_post_points())
    # the exact distance from the post's centre is its radius (to float32 storage)
    assert cloud.distance(POST) == pytest.approx(0.25, abs=1e-5)
    assert m.obstacle_names[-1] == f"obstacles[0] (map post{suffix})"


def test_a_mesh_is_its_surface_and_an_occupancy_grid_its_cells(tmp_path):
    import trimesh

    box = trimesh.creation.box(extents=(0.5, 0.5, 2.0))
    box.apply_translation([3.0, 2.2, 1.0])
    box.export(tmp_path / "box.stl")
    m3 = mission_from_dict(
        {
            "name": "box",
            "formation": {"shape": "pyramid", "size": 0.8, "leaders": 4},
            "time": {"dt": 0.05, "horizon": 20.0},
            "route": {"waypoints": [[0.0, 0.0, 1.0], [6.0, 0.0, 1.0]], "speed": 1.0},
            "obstacles": [{"type": "map", "file": str(tmp_path / "box.stl"), "extent": [[-1, -2, 0], [7, 3, 3]]}],
        }
    )
    (mesh,) = m3.maps
    assert mesh.kind == "mesh" and mesh.slack == 0.0 and mesh.surface.solid
    # the face nearest (3, 1, 1) is at y = 1.95: the distance to the triangles, exactly
    assert float(mesh.distance([3.0, 1.0, 1.0])) == pytest.approx(0.95, abs=1e-6)  # STL holds float32
    # inside the closed box: minus the distance to its nearest face (x = 3.25)
    assert float(mesh.distance([3.1, 2.2, 1.0])) == pytest.approx(-0.15, abs=1e-6)

    occ = np.zeros((40, 30), dtype=bool)
    occ[26:34, 19:25] = True  # a block of cells of 0.2 m from x = 5.2..6.8 (origin -0 ...)
    np.savez(tmp_path / "grid.npz", occupancy=occ, origin=np.array([-2.0, -2.0]), resolution=0.2)
    m2 = _mission({"file": str(tmp_path / "grid.npz")}, waypoints=[[0.0, 0.0], [6.0, -1.0]])
    (grid,) = m2.maps
    assert grid.kind == "occupancy" and len(grid.points) == occ.sum()
    # the block's nearest cell edge to (4, 1.8) is at x = 3.2: the cell-centre distance less half a diagonal
    assert float(grid.distance([4.0, 1.8])) <= 4.0 - 3.2 + 1e-9


def test_placement_turns_moves_and_slices(tmp_path):
    pts = _post_points(height=3.0) - np.r_[POST, 0.0]  # the post about the origin, 3 m tall
    f = _write(tmp_path / "post.npy", pts)
    m = _mission({"file": str(f), "offset": POST.tolist(), "yaw_deg": 90.0, "z_range": [0.5, 2.5]})
    (cloud,) = m.maps
    assert cloud.points.shape[1] == 2
    assert cloud.distance(POST) == pytest.approx(0.25, abs=1e-6)
    with pytest.raises(MissionError, match=r"obstacles\[0\]\.file: no point lies within z_range"):
        _mission({"file": str(f), "z_range": [5.0, 6.0]})


@given(st.integers(0, 2**31 - 1), st.sampled_from([2, 3]))
def test_the_grid_never_reads_a_point_farther_from_the_map_than_it_is(seed, d):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 2, (30, d))
    m = obstacle_map("m", "m", "points", pts, 0.0, 0.15, 0.0)
    grid, origin, step = distance_grid([m], np.zeros(d) - 0.5, np.full(d, 2.5), cap=1.0)
    probe = rng.uniform(-0.4, 2.4, (400, d))
    exact, read = m.distance(probe), np.asarray(grid_distance(grid, origin, step, probe))
    assert np.all(read <= exact + 1e-9)  # conservative
    # away from occupied nodes (none among the cell's corners) and short of the cap, tight: at most
    # a cell's diagonal below (half for interpolation, half the shift that makes it conservative)
    diagonal = step * np.sqrt(d)
    free = (exact > 1.5 * diagonal) & (exact < 0.8)
    assert np.all(read[free] >= exact[free] - diagonal - 1e-9)


@pytest.mark.parametrize(
    ("entry", "match"),
    [
        ({"file": "post.txt"}, r"unknown map format '\.txt'"),
        ({"file": "missing.npy"}, r"missing\.npy does not exist"),
        ({"file": "../post.npy"}, r"keep map files beside or below the mission file"),
        ({"file": "empty.npy"}, r"empty\.npy holds no points"),
        ({"file": "nan.npy"}, r"point 3 is \[nan, 0\.0\] \(not finite\)"),
        ({"file": "post.npy", "resolution": 0.0}, r"obstacles\[0\]\.resolution: .* must be positive"),
        ({"file": "post.npy", "offset": [1.0]}, r"obstacles\[0\]\.offset: expected 2 numbers"),
        ({"file": "post.npy", "resolution": 0.005, "extent": None}, r"more than 1 GB; resolution = .* m would fit"),
    ],
)
def test_bad_maps_are_named(tmp_path, monkeypatch, entry, match):
    monkeypatch.chdir(tmp_path)
    np.save("post.npy", _post_points())
    np.save("empty.npy", np.zeros((0, 2)))
    nan = _post_points()
    nan[3] = [np.nan, 0.0]
    np.save("nan.npy", nan)
    doc = {
        "name": "post",
        "formation": {"shape": "pentagon", "size": 1.0, "leaders": 3},
        "time": {"dt": 0.05, "horizon": 900.0},
        "route": {"waypoints": [[0.0, 0.0], [300.0, 0.0]], "speed": 1.0},
        "obstacles": [{"type": "map", "extent": [[-1.0, -200.0], [301.0, 200.0]], **entry}],
    }
    if entry.get("extent", 1) is None:
        del doc["obstacles"][0]["extent"]
        doc["route"]["waypoints"] = [[3.0, 1.0], [300.0, 400.0]]
        match = r"route\.waypoints: waypoint 1 at \[300\.0, 400\.0\] lies outside the maps' extent"
    with pytest.raises(MissionError, match=match):
        mission_from_dict(doc)


def test_a_grid_too_large_for_memory_is_refused_with_the_resolution_that_fits(tmp_path):
    np.save(tmp_path / "post.npy", _post_points())
    doc = {
        "name": "big",
        "formation": {"shape": "pentagon", "size": 1.0, "leaders": 3},
        "time": {"dt": 0.05, "horizon": 900.0},
        "route": {"waypoints": [[0.0, 0.0], [300.0, 300.0]], "speed": 1.0},
        "obstacles": [
            {"type": "map", "file": str(tmp_path / "post.npy"), "resolution": 0.005, "extent": [[-5, -5], [305, 305]]}
        ],
    }
    with pytest.raises(MissionError, match=r"obstacles\[0\]\.resolution: .* GB, more than 1 GB; resolution = "):
        mission_from_dict(doc)


def test_a_waypoint_inside_occupied_space_is_named(tmp_path):
    f = _write(tmp_path / "post.npy", _post_points())
    with pytest.raises(MissionError, match=r"waypoint 1 at \[3\.0, 2\.2\] is .* from obstacles\[0\] \(map post\.npy\)"):
        _mission({"file": str(f), "inflate": 0.2}, waypoints=[[0.0, 0.0], [3.0, 2.2], [6.0, 0.0]])


def test_a_leg_through_an_obstacle_wider_than_the_formation_is_a_warning(tmp_path):
    doc = {
        "name": "wall",
        "formation": {"shape": "pentagon", "size": 1.0, "leaders": 3},
        "time": {"dt": 0.05, "horizon": 30.0},
        "route": {"waypoints": [[0.0, 0.0], [10.0, 0.0]], "speed": 1.0},
        "obstacles": [{"type": "sphere", "center": [5.0, 0.3], "radius": 2.0}],
    }
    path = tmp_path / "wall.toml"
    from rhf_opt.mission import to_toml

    path.write_text(to_toml(doc))
    out = subprocess.run([sys.executable, "-m", "rhf_opt.cli", "check", str(path)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "warning: route leg 0 (waypoint 0 to 1) runs 1.70 m deep through obstacles[0] (sphere)" in out.stderr
    assert json.loads(out.stdout)["warnings"]
    thin = copy.deepcopy(doc)
    thin["obstacles"][0]["radius"] = 0.1  # a pole the pentagon passes around on both sides
    path.write_text(to_toml(thin))
    out = subprocess.run([sys.executable, "-m", "rhf_opt.cli", "check", str(path)], capture_output=True, text=True)
    assert out.returncode == 0 and "warning" not in out.stderr


def test_scan_writes_a_cloud_of_the_obstacles_surfaces(tmp_path):
    mission = load_mission(ROOT / "problems" / "forest.toml")
    pts = scan_points(mission, spacing=0.05, noise=0.0)
    # every point lies on a trunk's surface
    assert np.abs(exact_distances(mission, pts)[:, : mission.environment.n_obstacles].min(axis=1)).max() < 1e-9
    out = tmp_path / "scan.ply"
    cmd = [sys.executable, "-m", "rhf_opt.cli", "scan", str(ROOT / "problems" / "forest.toml"), "--out", str(out)]
    done = subprocess.run([*cmd, "--noise", "0.02", "--seed", "3"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["points"] == len(pts)
    again = subprocess.run(cmd, capture_output=True, text=True)  # never overwritten without --force
    assert again.returncode != 0 and "exists; pass --force" in again.stderr


def test_the_bundled_scan_and_its_cylinders_measure_the_same_clearance():
    cyl = load_mission(ROOT / "problems" / "forest.toml")
    scan = load_mission(ROOT / "problems" / "forest_scan.toml")
    plan = initial_plan(cyl)
    _, _, m_cyl = evaluate(cyl, plan)
    _, _, m_scan = evaluate(scan, plan)
    # the scan's points lie within noise (2 cm, 4 sigma) of the true trunks: so do the clearances
    assert m_scan["min_clearance_m"] == pytest.approx(m_cyl["min_clearance_m"], abs=0.08)
    # the grid the rollout reads is conservative against the scan's own exact distance
    traj, _, _ = evaluate(scan, plan)
    pos = np.asarray(traj.positions)[::10]
    read = np.asarray(signed_distance(scan.environment, pos))
    assert np.all(read <= exact_distances(scan, pos).min(axis=-1) + 1e-9)


def test_a_run_folder_carries_its_map_and_the_mpc_keeps_clear_of_it(tmp_path):
    scan = load_mission(ROOT / "problems" / "forest_scan.toml")
    plan = initial_plan(scan)
    traj, _, met = evaluate(scan, plan)
    write_run(tmp_path, scan, plan, traj, met)
    assert (tmp_path / "forest_scan.ply").read_bytes() == (ROOT / "problems" / "forest_scan.ply").read_bytes()
    again = load_mission(tmp_path / "mission.toml")
    assert len(again.maps[0].points) == len(scan.maps[0].points)
    read_plan(tmp_path / "plan.json", again)
    fm_run = simulate(scan, plan, "osqp", settings=FlightSettings(horizon=10))
    assert not fm_run.metrics["diverged"] and fm_run.metrics["collisions"] == 0
    assert fm_run.metrics["min_clearance_m"] >= min(met["min_clearance_m"], scan.vehicle.safety_margin) - 0.02


@pytest.mark.slow
def test_the_scans_optimized_plan_matches_the_cylinders_and_clears_the_true_trunks():
    from rhf_opt.planning import optimize

    cyl = load_mission(ROOT / "problems" / "forest.toml")
    scan = load_mission(ROOT / "problems" / "forest_scan.toml")
    res_cyl, res_scan = optimize(cyl, "optimized"), optimize(scan, "optimized")
    assert res_scan.feasible and res_cyl.feasible
    assert res_scan.metrics["objective"] == pytest.approx(res_cyl.metrics["objective"], rel=0.1)
    _, _, on_true = evaluate(cyl, res_scan.plan)
    assert on_true["collisions"] == 0 and on_true["min_clearance_m"] > 0
