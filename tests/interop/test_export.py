"""Crazyswarm2 export: files read back the way Crazyswarm2 reads them, evaluated in float32."""

import json
import subprocess
import sys

import numpy as np
import pytest

from rhf_opt.errors import MissionError
from rhf_opt.interop import read_trajectories
from rhf_opt.interop.export import ExportError, export_crazyswarm2, fit_trajectory
from rhf_opt.interop.export._crazyswarm2 import HEADER, PIECES_MAX, heading_yaw


def load_like_crazyswarm2(path):
    """crazyflie_py's uav_trajectory.Trajectory.loadcsv."""
    return np.loadtxt(path, delimiter=",", skiprows=1, usecols=range(33), ndmin=2)


def horner32(rows, t, derivative=0):
    """Independent float32 evaluation: the piece by cumulative duration, then Horner's rule."""
    rows = rows.astype(np.float32)
    out = []
    for tt in np.asarray(t, np.float32):
        start = np.float32(0)
        k = 0
        while k < len(rows) - 1 and tt > start + rows[k, 0]:
            start += rows[k, 0]
            k += 1
        tau = np.float32(tt - start)
        vals = []
        for axis in range(4):
            c = rows[k, 1 + 8 * axis : 9 + 8 * axis]
            for _ in range(derivative):
                c = c[1:] * np.arange(1, len(c), dtype=np.float32)
            acc = np.float32(0)
            for coef in c[::-1]:
                acc = np.float32(acc * tau + coef)
            vals.append(acc)
        out.append(vals)
    return np.array(out)


@pytest.fixture(scope="module")
def exported(run_folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "cs2"
    return out, export_crazyswarm2(run_folder, out)


def test_files_match_the_plan_in_float32(run_folder, exported):
    out, res = exported
    traj = read_trajectories(run_folder / "trajectories.csv")
    assert res["format"] == "crazyswarm2" and res["pieces_max"] == PIECES_MAX == 31
    assert len(res["drones"]) == traj["positions"].shape[1]
    t = traj["t"][::7]
    for d in res["drones"]:
        path = out / d["file"]
        assert path.read_text().splitlines()[0] == HEADER
        rows = load_like_crazyswarm2(path)
        assert 2 <= len(rows) == d["pieces"] <= 31
        assert np.all(rows[:, 0] > 0)
        assert np.isclose(rows[:, 0].sum(), traj["t"][-1], atol=1e-9) and np.isclose(d["duration_s"], traj["t"][-1])
        planned = traj["positions"][::7, d["agent"]].copy()
        planned[:, 2] = 1.0  # a 2D mission flies at the default altitude
        err = np.linalg.norm(horner32(rows, t)[:, :3] - planned, axis=1)
        assert err.max() <= d["max_position_error_m"] + 1e-6  # the reported error is the true one
        assert d["max_position_error_m"] <= 0.03
        assert np.allclose(d["start"], planned[0], atol=1e-6)
        assert np.all(rows[:, 25:] == 0)  # yaw constant 0 by default
    assert res["max_position_error_m"] == max(d["max_position_error_m"] for d in res["drones"])
    assert json.loads((out / "export.json").read_text()) == res
    yaml = (out / "crazyflies.yaml").read_text()
    assert yaml.count("initial_position:") == len(res["drones"]) and "robots:" in yaml


def test_pieces_are_continuous_to_jerk(exported):
    out, res = exported
    rows = load_like_crazyswarm2(out / res["drones"][0]["file"])
    coeffs = rows[:, 1:].reshape(-1, 4, 8)
    for k in range(len(rows) - 1):
        h = rows[k, 0]
        for r in range(4):
            c = coeffs[k]
            d = coeffs[k + 1]
            for _ in range(r):
                c = c[:, 1:] * np.arange(1, c.shape[1])
                d = d[:, 1:] * np.arange(1, d.shape[1])
            end = np.polynomial.polynomial.polyval(h, c.T)
            assert np.allclose(end, d[:, 0], atol=1e-7 * max(1.0, np.abs(end).max())), (k, r)


def test_two_piece_file_and_tolerance_refusal(run_folder, tmp_path):
    res = export_crazyswarm2(run_folder, tmp_path / "two", pieces=2, tolerance=10.0)
    assert all(len(load_like_crazyswarm2(tmp_path / "two" / d["file"])) == 2 for d in res["drones"])
    assert all(len(d["chunks"]) == 1 and d["chunks"][0]["trajectory_id"] == 1 for d in res["drones"])
    # below float32's resolution no number of pieces will do: refused before fitting, nothing written
    with pytest.raises(MissionError, match=r"float32 arithmetic steps by .* allowed; keep every coordinate"):
        export_crazyswarm2(run_folder, tmp_path / "tight", pieces=2, tolerance=1e-9)
    assert not list((tmp_path / "tight").glob("drone_*.csv"))  # nothing half-written
    # within float32 but beyond what the chunked fits reach in their tries: named, nothing written
    with pytest.raises(ExportError, match=r"drone \d+ cannot be fitted within --tolerance 3e-06 m"):
        export_crazyswarm2(run_folder, tmp_path / "tight", pieces=2, tolerance=3e-6)
    assert not list((tmp_path / "tight").glob("drone_*.csv"))
    proc = subprocess.run(
        [sys.executable, "-m", "rhf_opt.cli", "export", str(run_folder), "--out", str(tmp_path / "cli"),
         "--pieces", "2", "--tolerance", "3e-6"],
        capture_output=True,
        text=True,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "drone" in proc.stderr and "stream setpoints" in proc.stderr and "Traceback" not in proc.stderr


def test_a_flight_longer_than_one_load_is_chunked_and_continuous(run_folder, tmp_path):
    res = export_crazyswarm2(run_folder, tmp_path / "chunks", pieces=2, tolerance=0.001)
    data = read_trajectories(run_folder / "trajectories.csv")
    t = data["t"] - data["t"][0]
    for d in res["drones"]:
        chunks = d["chunks"]
        assert len(chunks) >= 2 and d["file"] == chunks[0]["file"]
        assert [c["trajectory_id"] for c in chunks] == [1 + k % 2 for k in range(len(chunks))]
        assert [c["piece_offset"] for c in chunks] == [15 * (k % 2) for k in range(len(chunks))]
        rows = [load_like_crazyswarm2(tmp_path / "chunks" / c["file"]) for c in chunks]
        assert all(len(r) == c["pieces"] <= 15 for r, c in zip(rows, chunks))
        for a, b in zip(chunks, chunks[1:]):
            assert b["start_s"] == pytest.approx(a["start_s"] + a["duration_s"], abs=1e-9)
        assert chunks[-1]["start_s"] + chunks[-1]["duration_s"] == pytest.approx(t[-1], abs=1e-6)
        # each chunk on its own clock, until the next starts, read back as Crazyswarm2 does
        i, err = d["agent"], []
        for k, (c, r) in enumerate(zip(chunks, rows)):
            last = k == len(chunks) - 1
            sel = (t >= c["start_s"] - 1e-9) & ((t < c["start_s"] + c["duration_s"] - 1e-9) | last)
            got = horner32(r, t[sel] - c["start_s"])[:, :2].astype(float)
            err.append(np.linalg.norm(got - data["positions"][sel, i, :2], axis=1).max())
        assert max(err) <= 0.001 and d["max_position_error_m"] <= 0.001
        # position to jerk continuous where one chunk hands over to the next (its tail is the next's start)
        for k, (c, r) in enumerate(zip(chunks[:-1], rows[:-1])):
            for derivative in range(4):
                end = horner32(r, [c["duration_s"]], derivative)[0]
                start = horner32(rows[k + 1], [0.0], derivative)[0]
                assert np.allclose(end, start, atol=1e-3 * max(1.0, np.abs(end).max())), (k, derivative)
    proc = subprocess.run(
        [sys.executable, str(tmp_path / "chunks" / "fly_crazyswarm2.py"), "--dry-run"], capture_output=True, text=True
    )
    assert proc.returncode == 0 and proc.stdout.count("id 2 offset 15") >= len(res["drones"])
    # a shorter export into the same folder (forced) replaces the chunks, leaving none stale
    export_crazyswarm2(run_folder, tmp_path / "chunks", force=True, tolerance=10.0)
    assert not list((tmp_path / "chunks").glob("drone_*_*.csv"))


def test_bad_arguments_and_overwrite(run_folder, exported, tmp_path):
    out, _ = exported
    with pytest.raises(MissionError, match="already holds"):
        export_crazyswarm2(run_folder, out)
    for kwargs, match in [
        ({"pieces": 1}, "pieces = 1"),
        ({"pieces": 32}, "pieces = 32"),
        ({"tolerance": 0.0}, "tolerance"),
        ({"altitude": -1.0}, "altitude"),
        ({"yaw": "north"}, "yaw"),
    ]:
        with pytest.raises(MissionError, match=match):
            export_crazyswarm2(run_folder, tmp_path / "x", **kwargs)
    with pytest.raises(MissionError, match="missing plan.json"):
        (tmp_path / "empty").mkdir()
        export_crazyswarm2(tmp_path / "empty", tmp_path / "y")


def test_heading_yaw_follows_the_direction_of_flight():
    t = np.linspace(0, 10, 501)
    # a quarter circle of radius 5 at constant speed: yaw goes from pi/2 to pi
    ang = np.pi / 20 * t
    pos = np.stack([5 * np.cos(ang), 5 * np.sin(ang), np.ones_like(t)], -1)
    vel = np.stack([-5 * np.pi / 20 * np.sin(ang), 5 * np.pi / 20 * np.cos(ang), 0 * t], -1)
    acc = np.stack([-5 * (np.pi / 20) ** 2 * np.cos(ang), -5 * (np.pi / 20) ** 2 * np.sin(ang), 0 * t], -1)
    yaw = heading_yaw(vel)
    assert np.allclose(yaw, np.pi / 2 + ang, atol=1e-9)
    poly = fit_trajectory(t, pos, vel, acc, yaw, pieces=4)
    val = poly.evaluate(t)
    assert np.abs(val[:, 3] - yaw).max() < 1e-3
    assert np.linalg.norm(val[:, :3] - pos, axis=1).max() < 1e-3
