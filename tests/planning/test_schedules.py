import numpy as np
import pytest

from rhf_opt.mission import mission_from_dict
from rhf_opt.plan import as_arrays, initial_plan
from rhf_opt.plan._plan import with_noop_switches
from rhf_opt.planning import Options, evaluate, fixed_plan, heuristic_plan
from rhf_opt.planning._problem import fit_problem, hard_score
from rhf_opt.planning._schedules import blend_fits, collapse
from rhf_opt.score import metrics
from rhf_opt.simulation import rollout


def _grid(rows, cols, spacing):
    return [[spacing * i, spacing * j] for i in range(rows) for j in range(cols)]


GATED = {
    "name": "gated",
    "formation": {"shape": "square", "size": 1.2, "leaders": 3},
    "time": {"dt": 0.05, "horizon": 16.0},
    "route": {"waypoints": [[0.0, 0.0], [12.0, 0.0]], "speed": 1.2},
    "obstacles": [{"type": "gate", "center": [6.0, 0.0], "width": 1.4, "wall": 2.0}],
}


def test_no_op_switches_are_not_reorganizations():
    m = mission_from_dict(GATED)
    one = fixed_plan(m)
    padded = initial_plan(m, switch_times=[5.0], leaders=np.repeat(one.leaders, 2, 0), perms=np.repeat(one.perms, 2, 0))
    met = metrics(m, padded, rollout(m, padded))
    assert met["n_reorganizations"] == 0 and met["switch_times_s"] == []
    assert collapse(padded).n_segments == 1
    np.testing.assert_allclose(
        np.asarray(rollout(m, collapse(padded)).positions), np.asarray(rollout(m, padded).positions), atol=1e-12
    )


def test_inert_padding_rolls_out_exactly_the_shorter_plan():
    # a heuristic schedule (real switches) padded with segments after the horizon: same rollout
    # and objective as the plan itself, which is how a collapsed plan is scored without compiling
    m = mission_from_dict(GATED)
    plan = heuristic_plan(m)
    padded = with_noop_switches(plan, m.steps * m.dt + 1.0 + np.arange(2), 1.0)
    assert padded.n_segments == plan.n_segments + 2
    traj, j, _ = evaluate(m, plan)
    traj_p, j_p, _ = hard_score(fit_problem(m, padded, Options()), as_arrays(padded))
    np.testing.assert_allclose(np.asarray(traj_p.positions), np.asarray(traj.positions), atol=1e-12)
    assert j_p == pytest.approx(j, abs=1e-12)


def test_a_relabelling_too_fast_for_the_vehicles_is_not_a_candidate():
    doc = {
        "name": "wide",
        "formation": {"nominal": _grid(4, 5, 1.5), "leaders": 3},
        "vehicle": {"max_speed": 2.0},
        "time": {"dt": 0.05, "horizon": 60.0},
        "route": {"waypoints": [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0]], "speed": 1.4},
        "maneuver": {"transition": 4.0},
    }
    m = mission_from_dict(doc)
    n = m.n
    half_turn = tuple(n - 1 - i for i in range(n))  # the grid turned by 180 degrees
    assert not blend_fits(m, tuple(range(n)), half_turn, np.pi / 2)  # 90 deg turn: a 90 deg residual swing
    slow = mission_from_dict(dict(doc, vehicle={"max_speed": 5.0}))
    assert blend_fits(slow, tuple(range(n)), half_turn, np.pi / 2)
