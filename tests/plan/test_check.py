"""Plans and keyframes stay within the model: what a mission file refuses, a plan is refused too."""

import dataclasses

import numpy as np
import pytest
from conftest import SMALL_MISSION

from rhf_opt.errors import MissionError
from rhf_opt.mission import mission_from_dict
from rhf_opt.mission._shape_checks import blend_issue, keyframe_issue
from rhf_opt.plan import check_plan, initial_plan

I2 = np.eye(2)
LINE = np.array([[2.0, 0.0], [0.5, 0.0]])  # the paper's Exp. 4: the pentagon on a line


def test_keyframes_a_formation_can_fly():
    assert keyframe_issue(I2) is None and keyframe_issue(LINE) is None  # singular, but a line
    assert "point" in keyframe_issue(np.zeros((2, 2)))
    assert "reflection" in keyframe_issue(np.diag([-1.0, 1.0]))
    assert blend_issue(I2, 0.8 * I2) is None and blend_issue(0.8 * I2, LINE) is None and blend_issue(LINE, I2) is None
    assert "reflects" in blend_issue(I2, np.diag([-1.0, 1.0]))
    assert "collapses" in blend_issue(I2, -I2)  # a half turn blended linearly passes through a point
    assert blend_issue(LINE, 2 * LINE) is None  # a line held and stretched


@pytest.mark.parametrize(
    "keys, message",
    [
        ([[[-1.0, 0.0], [0.0, 1.0]]], "is a reflection"),
        ([[[0.0, 0.0], [0.0, 0.0]]], "collapses the formation to a point"),
        ([[[1.0, 0.0], [0.0, 1.0]], [[-1.0, 0.0], [0.0, -1.0]]], "collapses the shape"),
    ],
)
def test_a_plan_keyframe_the_mission_would_refuse_is_refused(small_mission, keys, message):
    plan = initial_plan(small_mission)
    keys = np.array(keys)
    times = np.linspace(0.0, 4.0, len(keys))
    bad = dataclasses.replace(plan, shape_keys=keys, shape_times=times)
    with pytest.raises(MissionError, match=message):
        check_plan(small_mission, bad)
    doc = {
        **SMALL_MISSION,
        "maneuver": {"transition": 0.8, "keyframes": [{"t": t, "A": a.tolist()} for t, a in zip(times, keys)]},
    }
    with pytest.raises(MissionError, match=message):
        mission_from_dict(doc)


def test_keyframes_beyond_the_horizon_are_refused(small_mission):
    plan = initial_plan(small_mission)
    late = dataclasses.replace(plan, shape_times=plan.shape_times + 100.0)
    with pytest.raises(MissionError, match="must lie within"):
        check_plan(small_mission, late)
    doc = {**SMALL_MISSION, "maneuver": {"keyframes": [{"t": 0.0, "A": I2.tolist()}, {"t": 500.0, "A": I2.tolist()}]}}
    with pytest.raises(MissionError, match=r"maneuver.keyframes\[1\].t: = 500.0 s is beyond time.horizon"):
        mission_from_dict(doc)


def test_more_switches_than_the_mission_allows_are_refused(small_mission):
    plan = initial_plan(small_mission)  # two switches, the mission's max
    extra = dataclasses.replace(
        plan,
        switch_times=np.array([3.0, 6.0, 9.0]),
        transitions=np.full(3, 0.8),
        leaders=np.concatenate([plan.leaders, plan.leaders[-1:]]),
        perms=np.concatenate([plan.perms, plan.perms[-1:]]),
    )
    with pytest.raises(MissionError, match=r"3 switches \(4 segments\), more than reorganization.max = 2"):
        check_plan(small_mission, extra)
    check_plan(small_mission, extra, limits=False)  # a plan derived inside (a failure's switch) may


def test_a_switch_during_the_previous_blend_is_refused(small_mission):
    plan = initial_plan(small_mission)
    close = dataclasses.replace(plan, switch_times=np.array([3.0, 3.5]))
    with pytest.raises(MissionError, match="a switch must wait for the blend before it"):
        check_plan(small_mission, close)


def test_a_plan_is_a_plan():
    with pytest.raises(TypeError, match="plan: expected a Plan"):
        check_plan(mission_from_dict(SMALL_MISSION), {"segments": []})


def test_a_plan_arriving_late_is_a_horizon_violation_not_a_refusal():
    # its last keyframe sits at its arrival, past the horizon: checked, scored, reported infeasible
    from rhf_opt.planning import evaluate

    m = mission_from_dict(SMALL_MISSION)
    p = initial_plan(m)
    stretch = (m.horizon + 0.5) / float(np.asarray(p.waypoint_times)[-1])
    late = dataclasses.replace(
        p, waypoint_times=np.asarray(p.waypoint_times) * stretch, shape_times=np.asarray(p.shape_times) * stretch
    )
    check_plan(m, late)
    _, _, met = evaluate(m, late)
    assert not met["feasible"] and "horizon" in {v["constraint"] for v in met["violations"]}
    with pytest.raises(MissionError, match="keyframes' times .* must lie within"):
        check_plan(m, dataclasses.replace(late, shape_times=np.asarray(late.shape_times) + 1.0))


def test_a_reflection_between_segments_is_refused():
    from rhf_opt.geometry import viable_role_permutations
    from rhf_opt.mission import mission_from_dict
    from rhf_opt.plan import check_plan, initial_plan

    m = mission_from_dict(
        {
            "name": "sq",
            "formation": {"shape": "square", "size": 1.2, "leaders": 3},
            "time": {"dt": 0.05, "horizon": 20.0},
            "route": {"waypoints": [[0.0, 0.0], [6.0, 0.0]], "speed": 1.0},
        }
    )
    perms = viable_role_permutations(m.nominal)
    reflection = next(
        p
        for p in perms
        if np.linalg.det(np.linalg.lstsq(np.c_[m.nominal, np.ones(4)], m.nominal[list(p)], rcond=None)[0][:2]) < 0
    )
    plan = initial_plan(m, switch_times=[5.0], perms=[list(range(4)), list(reflection)])
    with pytest.raises(MissionError, match="plan segment 1: the relabelling .* is a reflection"):
        check_plan(m, plan)
