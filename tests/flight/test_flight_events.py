"""A mission's [[events]] in the closed loop: a loss flown as the failure it names, an obstacle
unknown to the plan and met by the controllers from the time it is found, a moved waypoint
judged where it moved to; what the flight is judged against is everything revealed."""

import numpy as np
import pytest

from rhf_opt.errors import MissionError
from rhf_opt.flight import FlightSettings, simulate
from rhf_opt.mission import Failure, mission_from_dict
from rhf_opt.plan import initial_plan

#: A diamond of four drones flying along the x axis: its front and back drones on the centre line.
LINE = {
    "formation": {"shape": "square", "size": 1.2},
    "time": {"dt": 0.05, "horizon": 30.0},
    "route": {"waypoints": [[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]], "speed": 1.5},
}
BLOCK = {"kind": "obstacle", "time": 2.0, "obstacle": {"type": "cylinder", "center": [8.0, 0.0], "radius": 0.2}}


def _with(*events):
    return mission_from_dict({**LINE, "events": list(events)}, "line.toml")


def test_a_found_obstacle_is_unknown_to_the_plan_and_judged_in_flight():
    plain, m = mission_from_dict(LINE), _with(BLOCK)
    assert m.environment.cylinders.shape[0] == 0 and m.truth.environment.cylinders.shape[0] == 1
    assert m.known_at(1.99).environment.cylinders.shape[0] == 0 and m.known_at(2.0).environment.cylinders.shape[0] == 1
    plan = initial_plan(m)
    assert np.array_equal(plan.waypoint_times, initial_plan(plain).waypoint_times)
    blind = simulate(m, plan, "pd")  # the PD tracker has no obstacle rows: it flies into it
    assert blind.metrics["min_clearance_m"] < 0 and not blind.feasible
    assert any(v.get("obstacle") == "events[0] (cylinder)" for v in blind.metrics["violations"])
    assert blind.stats["events"] == [
        {"event": 0, "kind": "obstacle", "obstacle": "events[0] (cylinder)", "time_s": 2.0, "detected_s": 2.0}
    ]
    mpc = simulate(m, plan, "osqp")  # the MPC's rows hold it from t = 2 s: no contact with it
    assert mpc.metrics["min_clearance_m"] > 0 > blind.metrics["min_clearance_m"]


def test_an_obstacle_found_on_a_drone_is_refused_in_one_line():
    on_start = {**BLOCK, "time": 0.5, "obstacle": {**BLOCK["obstacle"], "center": [0.85, 0.0]}}
    m = _with(on_start)
    with pytest.raises(MissionError, match=r"line.toml: events\[0\].obstacle: .* on drone \d's planned position"):
        simulate(m, initial_plan(m), "pd", settings=FlightSettings(steps=5))


def test_a_moved_waypoint_is_missed_without_re_planning():
    moved = _with({"kind": "waypoint", "time": 2.0, "index": 2, "position": [20.0, 3.0]})
    plan = initial_plan(moved)
    assert simulate(mission_from_dict(LINE), plan, "pd").metrics["reached_all_waypoints"]
    flight = simulate(moved, plan, "pd")
    assert not flight.metrics["reached_all_waypoints"] and not flight.feasible
    assert any(v["constraint"] == "waypoint" for v in flight.metrics["violations"])


def test_a_loss_event_is_the_failure_it_names():
    m = _with({"kind": "loss", "agent": 0, "time": 10.0})
    plan = initial_plan(m)
    scripted = simulate(m, plan, "pd")
    kind = "leader" if 0 in plan.leaders[0] else "follower"
    given = simulate(mission_from_dict(LINE), plan, "pd", failure=Failure(kind, 0, 10.0))
    assert np.array_equal(scripted.trajectory.positions, given.trajectory.positions)
    assert scripted.stats["events"][0]["detected_s"] == pytest.approx(10.0 + m.heartbeat_timeout)
    with pytest.raises(MissionError, match=r"already hold a (leader|follower) of agent 0"):
        simulate(m, plan, "pd", failure=Failure(kind, 1, 5.0))


def test_the_flight_shows_its_progress_only_when_asked(capsys):
    m = _with(BLOCK)
    plan = initial_plan(m)
    simulate(m, plan, "pd", settings=FlightSettings(steps=60), progress=True)
    err = capsys.readouterr().err
    assert "line [pd]" in err and "/60" in err  # the mission, the controller, the steps
    simulate(m, plan, "pd", settings=FlightSettings(steps=60))
    assert capsys.readouterr().err == ""
