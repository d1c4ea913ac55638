"""Downwash: one separation metric (the vertical scaled by 1 / downwash) in the loader, the
objective, the hard check, the metrics, the batched scores, the closed loop and the MPC."""

import dataclasses

import numpy as np
import pytest
from conftest import STACKED

from rhf_opt.errors import MissionError
from rhf_opt.flight import FlightSettings, simulate
from rhf_opt.flight.control import LinearMPC
from rhf_opt.mission import mission_from_dict
from rhf_opt.plan import initial_plan
from rhf_opt.score import evaluate_batch, metrics, violations
from rhf_opt.simulation import rollout


def _with_downwash(mission, ratio):
    # the loader refuses a nominal formation that breaks its own separation; the metric itself is
    # checked on the same mission with the ratio changed
    return dataclasses.replace(mission, vehicle=dataclasses.replace(mission.vehicle, downwash=ratio))


@pytest.fixture(scope="module")
def flown():
    mission = mission_from_dict(STACKED)
    plan = initial_plan(mission)
    return mission, plan, rollout(mission, plan)


def test_the_loader_refuses_a_formation_stacked_too_closely_for_its_downwash():
    assert mission_from_dict(STACKED).vehicle.downwash == 1.0
    with pytest.raises(MissionError, match=r"vehicle.*downwash.*= 2.5.*stacks drones too closely"):
        mission_from_dict({**STACKED, "vehicle": {**STACKED["vehicle"], "downwash": 2.5}})
    with pytest.raises(MissionError, match="downwash.*not a physical value"):
        mission_from_dict({**STACKED, "vehicle": {**STACKED["vehicle"], "downwash": 0.5}})
    flat = {
        "name": "flat",
        "formation": {"shape": "square", "size": 1.2, "leaders": 3},
        "vehicle": {"downwash": 2.0},
        "route": {"waypoints": [[0.0, 0.0], [8.0, 0.0]]},
    }
    with pytest.raises(MissionError, match="2D mission has no vertical axis"):
        mission_from_dict(flat)


def test_a_stacked_pair_breaks_separation_only_under_downwash(flown):
    mission, plan, traj = flown
    heavy = _with_downwash(mission, 2.5)
    assert mission.separation_metric.tolist() == [1.0, 1.0, 1.0]
    assert heavy.separation_metric.tolist() == [1.0, 1.0, 0.4]
    assert not [v for v in violations(mission, plan, traj) if v["constraint"] == "separation"]
    found = [v for v in violations(heavy, plan, traj) if v["constraint"] == "separation"]
    assert found and {tuple(v["agents"]) for v in found} == {(0, 4)}
    # 0.45 m apart vertically: 0.45 / 2.5 - 2 radii = 0.08 m in the scaled metric
    assert metrics(mission, plan, traj)["min_separation_m"] > 0.3
    assert metrics(heavy, plan, traj)["min_separation_m"] == pytest.approx(0.08, abs=0.02)
    assert not metrics(heavy, plan, traj)["feasible"] and metrics(mission, plan, traj)["feasible"]
    batch = [evaluate_batch(m, plan, initial_errors=np.zeros((2, m.n, m.d))) for m in (mission, heavy)]
    assert batch[0]["min_separation_m"][0] > 0.3 and batch[1]["min_separation_m"][0] == pytest.approx(0.08, abs=0.02)


def test_the_closed_loop_reports_separation_in_the_same_metric(flown):
    mission, plan, _ = flown
    light_run = simulate(mission, plan, "pd", settings=FlightSettings(steps=60))
    heavy_run = simulate(_with_downwash(mission, 2.5), plan, "pd", settings=FlightSettings(steps=60))
    assert light_run.metrics["min_separation_m"] > 0.3 and heavy_run.metrics["min_separation_m"] < 0.1


def test_the_mpc_pushes_a_stacked_pair_apart_only_under_downwash():
    p = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.45]])
    ref = np.repeat(p[None], 11, axis=0)
    gaps = []
    for metric in (None, [1.0, 1.0, 0.4]):
        mpc = LinearMPC(2, 3, 0.05, 10, 1.9, 3.0, separation=0.2, metric=metric)
        _, ok = mpc(p, np.zeros_like(p), ref, np.zeros_like(ref), np.zeros_like(ref))
        assert ok
        x = mpc.prev[: (mpc.N + 1) * mpc.nx].reshape(mpc.N + 1, 2, 6)
        gaps.append(x[mpc.n_sep, 1, 2] - x[mpc.n_sep, 0, 2])
    assert gaps[0] == pytest.approx(0.45, abs=1e-3)  # nothing to do: 0.45 m >= 0.2 m
    assert gaps[1] > 0.46  # 0.45 * 0.4 = 0.18 < 0.2 in the scaled metric: pushed apart vertically
