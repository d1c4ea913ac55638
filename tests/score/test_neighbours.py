"""The separation's watched pairs: every pair in small missions, and in swarms a pruned list
whose bound holds on the plans' references."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rhf_opt.geometry import viable_role_permutations
from rhf_opt.mission import mission_from_dict
from rhf_opt.plan import initial_plan, plan_references
from rhf_opt.plan._check import blend_keeps_shape
from rhf_opt.score import context
from rhf_opt.score._neighbours import ALL_PAIRS_AGENTS, contraction, separation_pairs


def _lattice(k: int, layers: int, keyframe_scale: float, downwash: float = 1.0) -> dict:
    slots = [[1.2 * i, 1.2 * j, 1.0 * z] for z in range(layers) for i in range(k) for j in range(k)]
    return {
        "name": "lattice",
        "formation": {"nominal": slots, "leaders": 4},
        "vehicle": {"downwash": downwash},
        "time": {"dt": 0.1, "horizon": 60.0},
        "route": {"waypoints": [[0.0, 0.0, 4.0], [20.0, 0.0, 4.0], [30.0, 15.0, 5.0]], "speed": 1.2},
        "maneuver": {
            "optimize_shape": False,
            "transition": 2.0,
            "keyframes": [
                {"t": 0.0, "A": np.eye(3).tolist()},
                {"t": 12.0, "A": np.diag([keyframe_scale, 1.0, 1.0]).tolist()},
            ],
        },
        "reorganization": {"max": 3},
        "bounds": {"floor": 0.0, "ceiling": 12.0},
    }


def test_small_missions_watch_every_pair():
    m = mission_from_dict(_lattice(4, 2, 0.8))
    assert m.n <= ALL_PAIRS_AGENTS
    i, j = separation_pairs(m, 0.12)
    assert len(i) == m.n * (m.n - 1) // 2


@settings(max_examples=6, deadline=None)
@given(st.sampled_from([0.6, 0.8]), st.sampled_from([1.0, 2.0]), st.integers(0, 2**31 - 1))
def test_pruned_pairs_keep_the_bound_on_the_references(scale, downwash, seed):
    m = mission_from_dict(_lattice(6, 2, scale, downwash))  # 72 drones: pruned
    kappa = contraction(m)
    assert kappa == pytest.approx(scale / downwash)
    rng = np.random.default_rng(seed)
    perms = [p for p in viable_role_permutations(m.nominal) if blend_keeps_shape(m.nominal, p)]
    chosen = [list(range(m.n))] + [list(perms[k]) for k in rng.choice(len(perms), 2)]
    plan = initial_plan(m, perms=chosen, switch_times=[8.0, 20.0])
    ref = plan_references(m, plan).p_ref * m.separation_metric
    watched = set(zip(*separation_pairs(m, 0.12)))
    i, j = np.triu_indices(m.n, 1)
    skipped = np.array([(a, b) not in watched for a, b in zip(i, j)])
    assert skipped.any()
    closest = np.linalg.norm(ref[:, i[skipped]] - ref[:, j[skipped]], axis=-1).min(axis=0)
    nominal = np.linalg.norm(m.nominal[i[skipped]] - m.nominal[j[skipped]], axis=-1)
    assert np.all(closest >= kappa * nominal - 1e-6)
    # so a skipped pair's references stay the margin plus twice the error allowance apart
    assert closest.min() >= 2 * m.vehicle.radius + 0.12 + 2 * 0.5 - 1e-6


def test_the_context_carries_the_watched_pairs():
    m = mission_from_dict(_lattice(6, 2, 0.8))
    ctx = context(m)
    assert len(ctx.pairs[0]) == len(separation_pairs(m, float(ctx.margin))[0]) < m.n * (m.n - 1) // 2
