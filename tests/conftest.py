import os
from pathlib import Path

# One persistent XLA compilation cache for every process of a test run (the xdist workers and the
# CLI subprocesses they start inherit it): the same mission shapes are compiled once, not once per
# process. It lives in .pytest_cache (never committed: a clean checkout starts cold). Keyed by the
# program, the flags and the JAX version, so a stale entry is never used.
# Level 3 silences XLA:CPU's notice on each load that tuning pseudo-features differ (same machine).
#: The repository root (problems/, scripts/).
ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(ROOT / ".pytest_cache" / "xla"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

from rhf_opt import runtime  # noqa: E402

runtime.configure()  # the same process set-up as the CLI: float64, XLA CPU flags

settings.register_profile("default", max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile(
    "ci", max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("ci" if os.environ.get("CI") else "default")

ZHAO_R = np.array([[2, 0], [1, 1], [1, -1], [0, 1], [0, -1], [-1, 1], [-1, -1]], dtype=float)
ZHAO_EDGES_1B = [(1, 2), (1, 3), (1, 4), (1, 5), (2, 4), (2, 7), (3, 5), (3, 6), (4, 5), (4, 6), (5, 7), (6, 7)]
ZHAO_EDGES = [(i - 1, j - 1) for i, j in ZHAO_EDGES_1B]


@pytest.fixture
def zhao():
    return ZHAO_R.copy(), list(ZHAO_EDGES)


#: a 2D square on a route with two turns, balance terms only: the planning tests' mission
TURNING = {
    "name": "turning",
    "formation": {"shape": "square", "size": 1.2, "leaders": 3},
    "time": {"dt": 0.05, "horizon": 30.0},
    "route": {"waypoints": [[0.0, 0.0], [8.0, 0.0], [8.0, 8.0], [0.0, 8.0]], "speed": 1.2},
    "maneuver": {"transition": 1.5, "optimize_shape": False},
    "reorganization": {"max": 2},
    "objective": {"path_length_spread": 1.0, "path_length_std": 1.0},
}

#: a tetrahedron's base and, 0.45 m above slot 0, a fifth drone: a vertically stacked pair
STACKED = {
    "name": "stacked",
    "formation": {
        "nominal": [[0.0, 0.0, 0.0], [1.5, 0.0, 0.0], [0.0, 1.5, 0.0], [0.75, 0.75, 1.2], [0.0, 0.0, 0.45]],
        "leaders": 4,
    },
    "vehicle": {"radius": 0.05, "safety_margin": 0.1},
    "time": {"dt": 0.05, "horizon": 20.0},
    "route": {"waypoints": [[0.0, 0.0, 2.0], [10.0, 0.0, 2.0]], "speed": 1.0},
    "maneuver": {"optimize_shape": False},
}


SMALL_MISSION = {
    "name": "small",
    "description": "a short 2D pentagon mission for fast tests",
    "formation": {"shape": "pentagon", "size": 1.2, "rotate_deg": 90.0, "leaders": 3},
    "time": {"dt": 0.02, "horizon": 12.0},
    "route": {"waypoints": [[0.0, 0.0], [4.0, 0.0], [6.0, 3.0]], "speed": 1.0},
    "maneuver": {"transition": 0.8},
    "reorganization": {"max": 2, "switch_times": [3.0, 6.0]},
}


@pytest.fixture
def small_mission():
    from rhf_opt.mission import mission_from_dict

    return mission_from_dict(SMALL_MISSION)


RUN_MISSION_TOML = """
name = "run_small"
description = "a 2D pentagon with two switches, for tests that read a run folder"

[formation]
shape = "pentagon"
size = 1.2
rotate_deg = 90.0
leaders = 3

[time]
dt = 0.02
horizon = 12.0

[route]
waypoints = [[0.0, 0.0], [4.0, 0.0], [6.0, 3.0]]
speed = 1.0

[maneuver]
transition = 0.8

[reorganization]
max = 2
switch_times = [3.0, 6.0]
"""


@pytest.fixture(scope="session")
def run_folder(tmp_path_factory):
    """A run folder (plan.json, metrics.json, trajectories.csv, mission.toml) of the initial plan
    of a small 2D mission, as ``rhf-opt optimize`` writes it."""
    from rhf_opt.interop import write_run
    from rhf_opt.mission import load_mission
    from rhf_opt.plan import initial_plan
    from rhf_opt.score import metrics
    from rhf_opt.simulation import rollout

    root = tmp_path_factory.mktemp("run")
    (root / "src.toml").write_text(RUN_MISSION_TOML)
    mission = load_mission(root / "src.toml")
    plan = initial_plan(mission)
    traj = rollout(mission, plan)
    out = root / "run"
    out.mkdir()
    write_run(out, mission, plan, traj, metrics(mission, plan, traj))
    return out
