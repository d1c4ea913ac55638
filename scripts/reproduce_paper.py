"""Reproduce the paper's reported figures with rhf-opt and write a Markdown report beside them.

Runs fixed / heuristic / optimized on ``paper_sim3d`` (the paper's Tables I and II), the paper's
Exp. 4 transform sequence, a leader-failure Monte Carlo, and times a reorganization, then writes
``OUT/reproduction.md`` (plus the run folders). docs/design.md section 6 lists the paper's figures.

    python scripts/reproduce_paper.py --out reproduction [--runs 1000] [--force]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from rhf_opt import runtime

runtime.configure()

import numpy as np

from rhf_opt import Formation
from rhf_opt.flight import montecarlo
from rhf_opt.interop import write_run
from rhf_opt.interop._output import prepare_output, write_json
from rhf_opt.interop._run_folder import clean_metrics
from rhf_opt.mission import load_mission
from rhf_opt.plan import initial_plan
from rhf_opt.planning import METHODS, evaluate, fixed_plan, optimize
from rhf_opt.score._report import compare_table

ROOT = Path(__file__).resolve().parents[1]
PAPER = {
    "with": [121.33, 121.76, 120.38, 121.92, 121.76],
    "without": [122.28, 120.88, 126.92, 122.60, 120.43],
    "speed_with": [1.75, 1.76, 1.73, 1.75, 1.76],
    "speed_without": [1.56, 1.54, 1.60, 1.56, 1.53],
}


def _table(title, rows):
    """A per-drone table with a spread column, as Markdown lines."""
    head = [
        "",
        f"## {title}",
        "",
        "| | " + " | ".join(f"Drone {i}" for i in range(len(rows[0][1]))) + " | spread |",
        "|---" * (len(rows[0][1]) + 2) + "|",
    ]
    body = [
        f"| {name} | " + " | ".join(f"{v:.2f}" for v in vals) + f" | {max(vals) - min(vals):.2f} |"
        for name, vals in rows
    ]
    return head + body + [""]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="reproduction")
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    out = prepare_output(args.out, force=args.force, files=("reproduction.md",))

    sim = load_mission(ROOT / "problems" / "paper_sim3d.toml")
    results = {}
    for method in METHODS:
        res = optimize(sim, method)
        write_run(prepare_output(out / f"sim3d_{method}", force=True), sim, res.plan, res.trajectory, res.record())
        results[method] = clean_metrics(res.record())
    write_json(out / "compare.json", {"mission": sim.name, "methods": results})

    exp4 = load_mission(ROOT / "problems" / "exp4_pentagon.toml")
    plan4 = initial_plan(exp4)
    traj4, _, met4 = evaluate(exp4, plan4)

    fail = load_mission(ROOT / "problems" / "leader_failure.toml")
    mc = montecarlo(fail, fixed_plan(fail), args.runs, "leader").record()

    f = Formation.create(sim.nominal, [0, 1, 2, 4])
    times = []
    for _ in range(200):
        t = time.perf_counter()
        f.reorganize(score=sim.nominal[:, 0])
        times.append(time.perf_counter() - t)

    o, x = results["optimized"], results["fixed"]
    lines = [
        "# rhf-opt beside the paper",
        "",
        "Li & Dong, *A Flexible and Resilient Formation Approach based on Hierarchical Reorganization*.",
        "The paper's numbers come from ROS + Gazebo + PX4 (and indoor flights); ours from rhf-opt's",
        "double-integrator rollouts of the bundled missions, so compare the patterns, not the digits.",
        "",
        *_table(
            "Path length per drone (paper Table I)",
            [
                ("paper, with reorganization", PAPER["with"]),
                ("paper, without (Zhao 2018)", PAPER["without"]),
                ("rhf-opt optimized", o["path_length_m"]),
                ("rhf-opt heuristic", results["heuristic"]["path_length_m"]),
                ("rhf-opt fixed (Zhao 2018)", x["path_length_m"]),
            ],
        ),
        *_table(
            "Mean speed per drone (paper Table II)",
            [
                ("paper, with reorganization", PAPER["speed_with"]),
                ("paper, without (Zhao 2018)", PAPER["speed_without"]),
                ("rhf-opt optimized", o["mean_speed_mps"]),
                ("rhf-opt fixed (Zhao 2018)", x["mean_speed_mps"]),
            ],
        ),
        f"Mission time: paper 38.93 s with / 37.31 s without; rhf-opt {o['mission_time_s']:.1f} s optimized / "
        f"{x['mission_time_s']:.1f} s fixed (its route is ~115 m at a 1.75 m/s cruise).",
        "",
        "## All three methods on paper_sim3d",
        "",
        compare_table(results),
        "## Exp. 4 (pentagon, transform sequence, switches at 3.1, 6.3, 13.3 s)",
        "",
        f"- peak speed: paper 1.92 m/s; rhf-opt {met4['max_speed_mps']:.2f} m/s",
        f"- max follower formation error {met4['max_formation_error_m']:.3f} m, collisions {met4['collisions']}, "
        f"det(Omega_FF) min {met4['det_omega_ff_min']:.3f}",
        "",
        "## Reorganization time and leader failure",
        "",
        f"- full reorganization (5 drones, choose leaders, power-centric reset, stress, follower map): "
        f"{1e3 * np.median(times):.3f} ms median; the paper's slowest took 47 ms",
        f"- single leader failure, {mc['runs']} seeded runs: reorganize {100 * mc['reorganize']['success_rate']:.1f}% "
        f"success (95% CI {100 * mc['reorganize']['ci95'][0]:.1f}-{100 * mc['reorganize']['ci95'][1]:.1f}%), "
        f"fixed leaders {100 * mc['fixed']['success_rate']:.1f}%; "
        "the authors report 85.7% for seven drones (RA-L 2025)",
        "",
    ]
    (out / "reproduction.md").write_text("\n".join(lines))
    print(
        json.dumps(
            {
                "report": str(out / "reproduction.md"),
                "optimized_spread_m": o["path_length_spread_m"],
                "fixed_spread_m": x["path_length_spread_m"],
            }
        )
    )


if __name__ == "__main__":
    main()
