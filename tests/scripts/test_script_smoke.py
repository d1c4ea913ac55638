"""Every script in scripts/ runs on its smallest setting and prints the JSON keys its docs promise,
so that no benchmark rots unseen. Scripts that compile whole ``compare`` runs even at their
smallest (bench_scaling, reproduce_paper), and bench_rollout's several shapes, are marked slow."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import _browser
import pytest
from conftest import ROOT

SCRIPTS = ROOT / "scripts"


def _last_json(args, tmp_path, timeout=600):
    proc = subprocess.run(
        [sys.executable, str(SCRIPTS / args[0]), *args[1:]],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=timeout,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


CASES = {
    "bench_batch_layout": (["bench_batch_layout.py", "--sizes", "4", "--repeats", "1"], ["mission", "sizes"]),
    "bench_core": (["bench_core.py", "--repeats", "2"], ["reorganization_ms", "role_permutations_ms"]),
    "bench_export": (
        ["bench_export.py", "--turns", "1", "--leg", "5"],
        ["route_m", "flight_s", "crazyswarm2", "px4", "mcap"],
    ),
    "bench_rollout": (
        ["bench_rollout.py", "--quick", "--batch", "8", "--large", "16", "--sizes", "5"],
        ["jax_fwd_s", "jax_value_and_grad_s", "numpy_vs_jax_max_position_gap_m", "vmap_fwd_s"],
    ),
    "bench_maps": (["bench_maps.py", "--points", "5000"], ["points", "grid_shape", "build_s", "hard_check_s"]),
    "fuzz_cli": (
        ["fuzz_cli.py", "--cases", "6", "--jobs", "2", "--kinds", "mission", "map", "export", "dry_run", "api"],
        ["cases", "clean_errors", "tracebacks", "by_kind"],
    ),
}


def run_case(cases, name, tmp_path) -> dict:
    """Run ``cases[name]`` and check its JSON keys; returns the JSON."""
    args, keys = cases[name]
    out = _last_json(args, tmp_path)
    missing = [k for k in keys if k not in out]
    assert not missing, f"{name} lacks {missing} in {sorted(out)}"
    return out


#: The cases that take a minute even at their smallest (compiling several rollout shapes): marked
#: slow, so that `.ci/run` stays within its 15 minutes; ``python -m pytest -q -m slow`` runs them.
SLOW_CASES = {"bench_rollout"}


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_CASES else n for n in sorted(CASES)]
)
def test_a_script_runs_on_its_smallest_setting(name, tmp_path):
    out = run_case(CASES, name, tmp_path)
    if name == "fuzz_cli":
        assert out["tracebacks"] == 0 and out["crashes"] == 0 and out["hangs"] == 0, out["examples"]


def test_the_mpc_benchmark_flies_a_given_plan(tmp_path):
    plan = tmp_path / "sim3d"
    cli = [sys.executable, "-m", "rhf_opt.cli", "optimize", str(ROOT / "problems" / "paper_sim3d.toml")]
    subprocess.run([*cli, "--method", "fixed", "--out", str(plan), "--quiet", "--no-figures"], check=True)
    out = _last_json(["bench_mpc.py", "--plan", str(plan / "plan.json"), "--steps", "10"], tmp_path)
    for key in ("osqp_ms_per_drone_median", "casadi_rti_ms_per_drone_median", "solver_failures", "casadi_steps"):
        assert key in out, key
    assert out["casadi_steps"] == 10


def test_the_search_benchmark_sets_the_search_against_the_evaluator(tmp_path):
    mission = tmp_path / "m.toml"
    mission.write_text(
        'name = "bench"\n[formation]\nshape = "square"\n[time]\ndt = 0.05\nhorizon = 20.0\n'
        "[route]\nwaypoints = [[0.0, 0.0], [6.0, 0.0], [6.0, 6.0]]\nspeed = 1.0\n"
    )
    out = _last_json(["bench_search.py", str(mission), "--seeds", "0", "--generations", "1", "--quick"], tmp_path)
    (row,) = out["missions"]
    for key in ("plans_per_s", "agent_steps_per_s", "evaluator_agent_steps_per_s", "ratio", "optimize_warm_s"):
        assert row[key], key
    assert row["generations"] == 1 and len(row["objectives"]) == 1
    assert set(row["phases_s"]) == {"beam and baseline fits", "search and schedule fits", "refinement", "evaluation"}


@pytest.mark.skipif(_browser.available() is not None, reason=str(_browser.available()))
def test_the_report_benchmark_opens_a_page(run_folder, tmp_path):
    shutil.copytree(run_folder, tmp_path / "run")
    out = _last_json(["bench_report.py", str(tmp_path / "run"), "--repeats", "1", "--screenshot", "shot.png"], tmp_path)
    (page,) = out["pages"]
    assert page["console_errors"] == [] and page["requests"] == [] and page["load_s"] > 0 and page["drones"] == 5
    assert (tmp_path / "shot.png").stat().st_size > 10_000


@pytest.mark.slow
def test_the_scaling_benchmark_runs_on_its_smallest_size(tmp_path):
    out = _last_json(["bench_scaling.py", "--sizes", "10", "--steps", "5", "--budget", "2"], tmp_path)
    for key in ("optimize_s", "compare_s", "peak_rss_gb", "feasible", "objective_ratio_vs_fixed", "osqp_ms_per_drone"):
        assert len(out[key]) == 1, key


@pytest.mark.slow
def test_the_paper_reproduction_writes_its_report(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(SCRIPTS / "reproduce_paper.py"), "--out", str(tmp_path / "r"), "--runs", "4"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Table I" in (tmp_path / "r" / "reproduction.md").read_text()
