import dataclasses

import numpy as np

from rhf_opt.mission import mission_from_dict
from rhf_opt.planning import (
    fixed_plan,
)
from rhf_opt.score import metrics, violations
from rhf_opt.simulation import rollout

GATED = {
    "name": "gated",
    "formation": {"shape": "square", "size": 1.2, "leaders": 3},
    "time": {"dt": 0.05, "horizon": 16.0},
    "route": {"waypoints": [[0.0, 0.0], [12.0, 0.0]], "speed": 1.2},
    "obstacles": [{"type": "gate", "center": [6.0, 0.0], "width": 1.4, "wall": 2.0}],
}


def test_violations_name_agents_obstacles_and_times():
    m = mission_from_dict(GATED)
    plan = fixed_plan(m)  # the 1.7 m wide square at full size cannot pass a 1.4 m opening
    traj = rollout(m, plan)
    found = violations(m, plan, traj)
    assert found and found[0]["constraint"] == "clearance" and found[0]["obstacle"] == "obstacles[0] (gate)"
    assert {"constraint", "time_s", "agents", "value", "limit"} <= set(found[0])
    assert 3.0 < found[0]["time_s"] < 12.0 and found[0]["value"] < 0.1
    met = metrics(m, plan, traj)
    assert met["feasible"] is False and met["n_violations"] == len(found)
    wide = mission_from_dict(dict(GATED, obstacles=[{"type": "gate", "center": [6.0, 0.0], "width": 3.0}]))
    assert metrics(wide, fixed_plan(wide), rollout(wide, fixed_plan(wide)))["violations"] == []


def test_separation_violation_is_found():
    m = mission_from_dict(GATED)
    plan = fixed_plan(m)
    traj = rollout(m, plan)
    pos = np.asarray(traj.positions).copy()
    pos[100, 1] = pos[100, 0] + [0.2, 0.0]  # agents 0 and 1 overlap at t = 5 s
    bad = dataclasses.replace(traj, positions=pos)
    sep = [v for v in violations(m, plan, bad) if v["constraint"] == "separation"]
    assert sep and sep[0]["agents"] == [0, 1] and abs(sep[0]["time_s"] - 5.0) < 1e-9
    assert abs(sep[0]["value"] - (0.2 - 2 * m.vehicle.radius)) < 1e-9
