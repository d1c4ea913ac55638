"""Sweeps: spec validation, the same sweep.json on a local pool and a Dask cluster, a killed
worker loses no scenario, resume, and montecarlo as one cell of a sweep."""

import json
import multiprocessing
import os
import signal
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from rhf_opt.errors import MissionError
from rhf_opt.flight import FlightSettings, montecarlo
from rhf_opt.mission import Disturbance
from rhf_opt.sweeps import load_sweep, sweep

MISSION = """
name = "sweep_small"
description = "a short 3D bipyramid for sweep tests"
[formation]
shape = "bipyramid"
size = 2.0
leaders = 4
[time]
dt = 0.05
horizon = 24.0
[route]
waypoints = [[0.0, 0.0, 2.0], [12.0, 0.0, 2.0], [12.0, 8.0, 2.5]]
speed = 1.5
[maneuver]
optimize_shape = false
[bounds]
floor = 0.3
"""

# chunk = 4 = the survivor candidates scored per reorganization: one compiled batch shape
SPEC = """
[sweep]
missions = ["m.toml"]
plan = {plan}
iterations = 2
controllers = ["rollout"{extra}]
failures = ["none", "leader"]
seeds = {seeds}
seed = 7
chunk = 4
[perturb]
initial_error = 0.05
wind = 0.2
"""


def write_spec(folder: Path, seeds=4, extra="", text=None, plan='["plan.json"]') -> Path:
    """A spec with one small mission; its plan is the mission's initial plan (no optimization)
    unless ``plan`` names a method."""
    from rhf_opt.mission import load_mission
    from rhf_opt.plan import initial_plan

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "m.toml").write_text(MISSION)
    m = load_mission(folder / "m.toml")
    (folder / "plan.json").write_text(json.dumps({"mission": m.name, **initial_plan(m).to_dict()}))
    spec = folder / "spec.toml"
    spec.write_text(text if text is not None else SPEC.format(seeds=seeds, extra=extra, plan=plan))
    return spec


def stable(result) -> dict:
    """A sweep's numbers, apart from how it ran."""
    return {**result.metrics, "spec": result.stats["spec"]}


@pytest.mark.parametrize(
    "change, match",
    [
        ('controllers = ["rollout", "mpc"]', "controllers: 'mpc' is not one of"),
        ("seeds = 0", "seeds: = 0 must be positive"),
        ("chunks = 3", "unknown key; did you mean 'chunk'"),
        ('failures = ["meteor"]', "failures: 'meteor' is not one of"),
        ('missions = ["nope.toml"]', "missions: entry 0 = 'nope.toml': no such file"),
    ],
)
def test_spec_errors_name_the_key(tmp_path, change, match):
    key = change.split(" =")[0]
    base = SPEC.format(seeds=4, extra="", plan='"fixed"')
    lines = [ln for ln in base.splitlines() if not ln.startswith(key + " =")]
    text = "\n".join(lines).replace("[sweep]", "[sweep]\n" + change)
    with pytest.raises(MissionError, match=match):
        load_sweep(write_spec(tmp_path, text=text))


def test_noise_needs_a_closed_loop_and_magnitudes_are_physical(tmp_path):
    base = SPEC.format(seeds=4, extra="", plan='"fixed"')
    with pytest.raises(MissionError, match="perturb.noise"):
        load_sweep(write_spec(tmp_path, text=base + "noise = 0.01\n"))
    with pytest.raises(MissionError, match="perturb.wind: = 1e\\+308 is beyond a physical magnitude"):
        load_sweep(write_spec(tmp_path, text=base.replace("wind = 0.2", "wind = 1e308")))


@pytest.fixture(scope="module")
def pooled(tmp_path_factory):
    root = tmp_path_factory.mktemp("pool")
    spec = write_spec(root, extra=', "pd"')
    return spec, sweep(spec, out=root / "out", workers=2)


def test_local_pool_and_dask_cluster_agree(pooled, tmp_path):
    distributed = pytest.importorskip("distributed")
    spec, local = pooled
    out = Path(spec).parent / "out"
    assert local.stats["engine"] == "process-pool" and local.stats["workers"] == 2
    assert local.metrics["runs"] == 2 * 2 * 4 and len(local.metrics["cells"]) == 4
    assert all(c["errors"] == 0 for c in local.metrics["cells"])
    files = {f: (out / f).exists() for f in ("sweep.json", "runs.csv", "sweep.md", "sweep.png")}
    assert all(files.values()), files
    rows = (out / "runs.csv").read_text().splitlines()
    assert len(rows) == 1 + local.metrics["runs"]
    with (
        distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl,
        distributed.Client(cl) as client,
    ):
        remote = sweep(spec, client.get_executor(pure=False), workers=2)
    assert remote.stats["engine"] == "dask"
    assert stable(remote) == stable(local)
    assert json.loads((out / "sweep.json").read_text()) == json.loads(json.dumps(local.record()))


def test_a_killed_worker_loses_no_scenario(pooled, tmp_path):
    spec, local = pooled
    killed = []

    def kill_one(done, total):
        if not killed:
            child = multiprocessing.active_children()[0]
            os.kill(child.pid, signal.SIGKILL)
            killed.append(child.pid)

    res = sweep(spec, out=tmp_path / "killed", workers=2, on_chunk=kill_one)
    assert killed
    assert stable(res) == stable(local)  # every scenario flown once, same numbers


@pytest.mark.slow  # 30 s: it plans the mission with the optimizer (compilation included)
def test_planning_once_and_resuming_only_the_missing_chunks(tmp_path):
    spec = write_spec(tmp_path, seeds=8, plan='"fixed"')
    out = tmp_path / "out"
    with ThreadPoolExecutor(2) as pool:  # in this process: the tasks are the same functions
        first = sweep(spec, pool, out=out, workers=2)
        chunk_files = sorted((out / "chunks").glob("*.json"))
        assert len(chunk_files) == 4  # 2 failures x 8 seeds / 4
        assert [p.name for p in (out / "plans").iterdir()] == ["sweep_small.json"]
        chunk_files[1].unlink()
        (out / "sweep.json").unlink()
        calls = []
        again = sweep(spec, pool, out=out, workers=2, resume=True, on_chunk=lambda d, t: calls.append(d))
        assert calls == [4]  # one chunk flown again; the plan was not recomputed
        assert stable(again) == stable(first)
        with pytest.raises(MissionError, match="already holds"):
            sweep(spec, pool, out=out)
        other = write_spec(tmp_path / "other", seeds=12)
        with pytest.raises(MissionError, match="another spec"):
            sweep(other, pool, out=out, resume=True)


def test_montecarlo_is_one_cell_of_a_sweep(pooled):
    spec, local = pooled
    s = load_sweep(spec)
    from rhf_opt.interop import read_plan
    from rhf_opt.mission import load_mission

    m = load_mission(s.missions[0])
    plan = read_plan(Path(spec).parent / "plan.json", m)
    disturbance = Disturbance(wind=s.wind, initial_error=s.initial_error)
    mc = montecarlo(
        m, plan, s.seeds, "leader", seed=s.seed, disturbance=disturbance, settings=FlightSettings(batch=s.chunk)
    )
    cell = next(c for c in local.metrics["cells"] if c["controller"] == "rollout" and c["failure"] == "leader")
    assert mc.metrics["reorganize"]["success_rate"] == cell["success_rate"]
    assert mc.metrics["reorganize"]["ci95"] == cell["ci95"]
    assert mc.metrics["reorganize"]["collisions"] == cell["collisions"]
    assert np.isclose(mc.metrics["reorganize"]["median_recovery_time_s"], cell["median_recovery_s"])
