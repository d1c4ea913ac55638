"""Benchmark of how planning and control scale with the swarm; prints one JSON line.

For each size n a 3D lattice mission is generated (the first n slots of a k x k x 2 grid, 1.2 m
apart; a 4-leg climbing route with 50-70 degree turns, floor and ceiling), written to a
temporary folder and planned by ``rhf-opt compare`` in a fresh process. Per size, in the
lists of the output:

* ``optimize_s``: the optimized method's ``wall_time_s``, compilation included;
* ``compare_s``, ``peak_rss_gb``: the whole ``compare`` process, and its peak resident memory;
* ``feasible``, ``objective_ratio_vs_fixed``, ``fixed_spread_m``: the optimized plan's
  feasibility, its objective over the fixed plan's, and the fixed plan's path-length spread;
* ``rollout_fwd_ms``, ``rollout_ns_per_agent_step``: one jit-compiled hard-switch rollout of the
  optimized plan (median of repeats, this process), and that per agent and step;
* ``osqp_ms_per_drone``: the OSQP MPC flying the optimized plan (``simulate``, ``--steps``
  steps), median solve time per drone and step.

    python scripts/bench_scaling.py [--sizes 10 25 50 100 200 500] [--budget S] [--steps N]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rhf_opt import runtime

runtime.configure()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from rhf_opt.flight import FlightSettings, simulate  # noqa: E402
from rhf_opt.interop import read_plan  # noqa: E402
from rhf_opt.mission import config, load_mission, scene, to_toml  # noqa: E402  # noqa: E402
from rhf_opt.plan import as_arrays  # noqa: E402
from rhf_opt.simulation import run_rollout  # noqa: E402

ROUTE = [[0.0, 0.0, 4.0], [20.0, 0.0, 4.0], [27.0, 19.0, 6.0], [44.0, 33.0, 6.0], [46.0, 52.0, 5.0]]


def lattice_mission(n: int) -> dict:
    """The size-n lattice mission (see the module doc)."""
    k = max(2, math.ceil(math.sqrt(n / 2)))
    slots = [[1.2 * i, 1.2 * j, 1.2 * z] for z in range(2) for i in range(k) for j in range(k)][:n]
    return {
        "name": f"lattice{n}",
        "formation": {"nominal": slots, "leaders": 4},
        "vehicle": {"max_speed": 2.0, "max_accel": 3.0, "radius": 0.12},
        "time": {"dt": 0.1, "horizon": 70.0},
        "route": {"waypoints": ROUTE, "speed": 1.5},
        "maneuver": {"kind": "heading", "transition": 2.0},
        "reorganization": {"max": 4},
        "bounds": {"floor": 0.0, "ceiling": 14.0},
    }


def compare(path: Path, out: Path, budget: float | None) -> tuple[float, float]:
    """Run ``rhf-opt compare`` in a fresh process: its wall time (s) and peak RSS (GB)."""
    cmd = [sys.executable, "-m", "rhf_opt.cli", "compare", str(path), "--out", str(out), "--quiet", "--no-figures"]
    cmd += [] if budget is None else ["--budget", str(budget)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) not in (0, 3):
        raise SystemExit(f"{path}: rhf-opt compare failed: {proc.stderr.read().decode()[-2000:]}")
    return wall, usage.ru_maxrss / 2**20  # KB -> GB


def rollout_ms(mission, plan) -> float:
    cfg, sc = config(mission), scene(mission)
    fn = jax.jit(lambda p: run_rollout(cfg, sc, p).positions)
    arrays = as_arrays(plan)
    jax.block_until_ready(fn(arrays))
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(arrays))
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 25, 50, 100, 200, 500])
    parser.add_argument("--budget", type=float, default=None, help="--budget of each compare (default: its own)")
    parser.add_argument("--steps", type=int, default=100, help="closed-loop steps flown with OSQP")
    args = parser.parse_args()
    keys = ("optimize_s", "compare_s", "peak_rss_gb", "feasible", "objective_ratio_vs_fixed", "fixed_spread_m",
            "rollout_fwd_ms", "rollout_ns_per_agent_step", "osqp_ms_per_drone")  # fmt: skip
    out = {"sizes": args.sizes, **{k: [] for k in keys}}
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            path = Path(tmp) / f"lattice{n}.toml"
            path.write_text(to_toml(lattice_mission(n)))
            wall, rss = compare(path, Path(tmp) / f"out{n}", args.budget)
            result = json.loads((Path(tmp) / f"out{n}" / "compare.json").read_text())["methods"]
            opt, fixed = result["optimized"], result["fixed"]
            mission = load_mission(path)
            plan = read_plan(Path(tmp) / f"out{n}" / "optimized" / "plan.json", mission)
            fwd = rollout_ms(mission, plan)
            flown = simulate(mission, plan, "osqp", settings=FlightSettings(steps=args.steps)).record()
            row = {
                "optimize_s": opt["wall_time_s"],
                "compare_s": wall,
                "peak_rss_gb": rss,
                "feasible": opt["feasible"],
                "objective_ratio_vs_fixed": opt["objective"] / fixed["objective"],
                "fixed_spread_m": fixed["path_length_spread_m"],
                "rollout_fwd_ms": fwd,
                "rollout_ns_per_agent_step": 1e6 * fwd / (n * mission.steps),
                "osqp_ms_per_drone": flown["solver_ms_per_drone_median"],
            }
            for k in keys:
                out[k].append(row[k])
            print(json.dumps({"size": n, **row}), file=sys.stderr)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
