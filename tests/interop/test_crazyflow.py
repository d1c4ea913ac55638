"""Validation in crazyflow: flown.csv against validate.json, batched worlds, clear errors."""

import csv
import importlib.util
import json
import os

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rhf_opt.errors import MissionError
from rhf_opt.interop import SimulatorError, ValidationSettings, read_trajectories, validate
from rhf_opt.interop._crazyflow import _affine_residual

needs_crazyflow = pytest.mark.skipif(
    importlib.util.find_spec("crazyflow") is None, reason="crazyflow is not installed (pip install -e '.[sim]')"
)


@given(st.integers(0, 2**31 - 1))
def test_affine_residual_is_zero_on_affine_images_only(seed):
    rng = np.random.default_rng(seed)
    planned = rng.normal(size=(6, 7, 3))
    a, b = rng.normal(size=(3, 3)), rng.normal(size=3)
    image = planned @ a.T + b
    assert _affine_residual(planned, image[None]).max() < 1e-8
    bumped = image.copy()
    bumped[:, 0] += 0.1 * rng.normal(size=(6, 3))
    assert _affine_residual(planned, bumped[None]).max() > 1e-4


def read_flown(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["t", "agent", "x", "y", "z", "vx", "vy", "vz"]
    n = max(int(r["agent"]) for r in rows) + 1
    return np.array([[float(r[k]) for k in ("x", "y", "z")] for r in rows]).reshape(-1, n, 3)


@needs_crazyflow
def test_flown_csv_agrees_with_validate_json(run_folder, tmp_path):
    res = validate(run_folder, tmp_path / "v1")
    assert json.loads((tmp_path / "v1" / "validate.json").read_text()) == res
    assert (tmp_path / "v1" / "validate.png").stat().st_size > 0
    assert res["simulator"] == "crazyflow" and res["simulator_version"].startswith("0.4")
    flown = read_flown(tmp_path / "v1" / "flown.csv")
    planned = read_trajectories(run_folder / "trajectories.csv")["positions"]
    planned[..., 2] = 1.0
    err = np.linalg.norm(flown - planned, axis=-1)
    assert np.isclose(err.mean(), res["tracking_error_mean_m"], atol=1e-4)
    assert np.isclose(err.max(), res["tracking_error_max_m"], atol=1e-4)
    assert np.isclose((flown[..., 2] - 1.0).mean(), res["vertical_bias_m"], atol=1e-4)
    # a real flight: close to the plan, never exactly on it, nobody on the ground
    assert 1e-4 < res["tracking_error_mean_m"] < 0.10
    assert res["formation_error_max_m"] < 0.05 and res["min_separation_m"] > 0 and not res["crashed"]
    assert res["min_clearance_m"] is None and res["collisions"] == 0  # nothing to clear, nobody touched


@needs_crazyflow
def test_validate_reports_the_flights_clearance_to_a_map_measured_to_its_points(tmp_path):
    from conftest import ROOT

    from rhf_opt.interop import write_run
    from rhf_opt.mission import load_mission
    from rhf_opt.mission._clearance import exact_distances
    from rhf_opt.plan import initial_plan
    from rhf_opt.planning import evaluate

    mission = load_mission(ROOT / "problems" / "forest_scan.toml")
    plan = initial_plan(mission)
    traj, _, met = evaluate(mission, plan)
    (tmp_path / "run").mkdir()
    write_run(tmp_path / "run", mission, plan, traj, met)
    res = validate(tmp_path / "run", tmp_path / "v")
    flown = read_flown(tmp_path / "v" / "flown.csv")[..., :2]
    expected = exact_distances(mission, flown).min() - mission.vehicle.radius
    assert res["min_clearance_m"] == pytest.approx(expected, abs=1e-5)  # flown.csv rounds to 1e-6 m
    # the flight follows the plan within its tracking error; the unoptimized plan cuts a trunk
    assert abs(res["min_clearance_m"] - met["min_clearance_m"]) <= res["tracking_error_max_m"] + 1e-6
    assert res["min_clearance_m"] < 0 and res["collisions"] >= 1 and not res["crashed"]


@needs_crazyflow
def test_worlds_are_batched_with_their_own_noise(run_folder, tmp_path):
    many = validate(run_folder, tmp_path / "many", settings=ValidationSettings(worlds=3, wind=1.0, seed=3))
    assert many["worlds"] == 3
    world0 = read_flown(tmp_path / "many" / "flown.csv")  # flown.csv holds world 0
    planned = read_trajectories(run_folder / "trajectories.csv")["positions"]
    planned[..., 2] = 1.0
    err0 = np.linalg.norm(world0 - planned, axis=-1)
    assert many["tracking_error_max_m"] >= err0.max() - 1e-4
    assert not np.isclose(many["tracking_error_mean_m"], err0.mean(), atol=1e-5)  # other worlds differ
    assert not many["crashed"]


def test_bad_input_and_missing_simulator(run_folder, tmp_path):
    for kwargs, match in [
        ({"worlds": 0}, "worlds"),
        ({"wind": -1.0}, "wind"),
        ({"drone": "x"}, "drone"),
        ({"sim": "gazebo"}, "sim"),
        ({"initial_error": float("nan")}, "initial_error"),
        ({"seed": -1}, "seed"),
    ]:
        with pytest.raises(MissionError, match=match):
            validate(run_folder, tmp_path / "bad", settings=ValidationSettings(**kwargs))
    fake = tmp_path / "python-without-crazyflow"
    fake.write_text("#!/bin/sh\necho \"ModuleNotFoundError: No module named 'crazyflow'\" >&2\nexit 1\n")
    os.chmod(fake, 0o755)
    with pytest.raises(SimulatorError, match=r"crazyflow is not installed.*pip install -e '\.\[sim\]'"):
        validate(run_folder, tmp_path / "nosim", settings=ValidationSettings(python=str(fake)))


@needs_crazyflow
def test_validate_measures_separation_in_the_downwash_metric(tmp_path):
    # the downwash test's stacked pair (0.45 m apart vertically): flown in crazyflow at downwash
    # 1.0 it keeps the margin; the same mission at 2.5 is refused as the planner refuses it
    from conftest import STACKED

    from rhf_opt.interop import write_run
    from rhf_opt.mission import load_mission, to_toml
    from rhf_opt.plan import initial_plan
    from rhf_opt.planning import evaluate

    (tmp_path / "stacked.toml").write_text(to_toml(STACKED))
    mission = load_mission(tmp_path / "stacked.toml")
    plan = initial_plan(mission)
    traj, _, met = evaluate(mission, plan)
    (tmp_path / "run").mkdir()
    write_run(tmp_path / "run", mission, plan, traj, met)
    res = validate(tmp_path / "run", tmp_path / "v", settings=ValidationSettings(initial_error=0.0))
    flown = read_flown(tmp_path / "v" / "flown.csv")
    stacked = np.linalg.norm(flown[:, 0] - flown[:, 4], axis=-1).min() - 2 * mission.vehicle.radius
    assert res["min_separation_m"] <= stacked + 1e-5 and res["min_separation_m"] > mission.vehicle.safety_margin
    heavy = {**STACKED, "vehicle": {**STACKED["vehicle"], "downwash": 2.5}}
    (tmp_path / "run" / "mission.toml").write_text(to_toml(heavy))
    with pytest.raises(MissionError, match="downwash.*stacks drones too closely"):
        validate(tmp_path / "run", tmp_path / "v2")
