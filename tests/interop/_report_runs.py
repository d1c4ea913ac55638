"""Run folders for the report tests: a 2D pentagon with three leader sets and a post it flies into
(violations), and a 3D pyramid with three leader sets."""

from __future__ import annotations

import numpy as np
from conftest import RUN_MISSION_TOML

from rhf_opt.geometry import viable_leader_sets
from rhf_opt.interop import read_run, write_run
from rhf_opt.mission import load_mission
from rhf_opt.plan import initial_plan
from rhf_opt.score import metrics
from rhf_opt.simulation import rollout

#: a post beside the route: agent 4 flies into it
POST = '\n[[obstacles]]\ntype = "cylinder"\ncenter = [2.0, 0.55]\nradius = 0.2\n'

PYRAMID_TOML = """
name = "pyramid_small"
description = "a 3D pyramid with two switches past a pillar, a ball and a hoop"

[formation]
shape = "pyramid"
size = 1.2

[time]
dt = 0.05
horizon = 18.0

[route]
waypoints = [[0.0, 0.0, 1.5], [5.0, 0.0, 1.5], [8.0, 4.0, 2.0]]
speed = 1.0

[maneuver]
transition = 0.8

[reorganization]
max = 2
switch_times = [3.0, 7.0]

[[obstacles]]
type = "cylinder"
center = [3.0, 3.0]
radius = 0.4

[[obstacles]]
type = "sphere"
center = [6.0, -3.0, 1.0]
radius = 0.5

[[obstacles]]
type = "box"
center = [1.0, -3.0, 1.0]
size = [1.0, 0.6, 2.0]
yaw_deg = 30.0

[[obstacles]]
type = "hoop"
center = [3.0, -6.0, 2.0]
radius = 1.0
thickness = 0.1
yaw_deg = 20.0
"""


def make_run(root, text: str):
    """A run folder of ``text``'s initial plan, led by three different viable leader sets."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "src.toml").write_text(text)
    mission = load_mission(root / "src.toml")
    sets = viable_leader_sets(mission.nominal, mission.n_leaders)
    plan = initial_plan(mission, leaders=[sets[0], sets[len(sets) // 2], sets[-1]])
    assert len({tuple(s) for s in np.asarray(plan.leaders).tolist()}) == 3
    traj = rollout(mission, plan)
    out = root / "run"
    out.mkdir()
    write_run(out, mission, plan, traj, {"method": "fixed", **metrics(mission, plan, traj)})
    return read_run(out)


def planar_run(root):
    return make_run(root, RUN_MISSION_TOML + POST)


def pyramid_run(root):
    return make_run(root, PYRAMID_TOML)
