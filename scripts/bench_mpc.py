"""Closed-loop MPC benchmark on paper_sim3d's optimized plan; prints one JSON object last.

Flies the plan with each controller (OSQP linear MPC, CasADi converged and real-time-iteration
NMPC) and reports solver time per drone per control step and tracking errors. The plan is
optimized first unless ``--plan`` gives a plan.json. ``--quick`` flies the first 300 steps
(15 s) with the CasADi controllers and the whole mission with OSQP; ``--steps N`` flies the first
N steps with every controller.

    python scripts/bench_mpc.py [--quick] [--plan DIR/plan.json] [--steps N]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rhf_opt import runtime

runtime.configure()

from rhf_opt.flight import FlightSettings, simulate
from rhf_opt.interop import read_plan
from rhf_opt.mission import load_mission
from rhf_opt.planning import FitSettings, Options, optimize

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--plan", default=None)
    parser.add_argument("--horizon", type=int, default=20)
    parser.add_argument("--steps", type=int, default=None, help="fly only the first N steps with every controller")
    args = parser.parse_args()
    mission = load_mission(ROOT / "problems" / "paper_sim3d.toml")
    plan = (
        read_plan(args.plan, mission)
        if args.plan
        else optimize(mission, "optimized", options=Options(fit=FitSettings(iterations=30 if args.quick else 100))).plan
    )
    casadi_steps = args.steps or (300 if args.quick else None)
    runs = {}
    for name in ("osqp", "casadi", "casadi_rti"):
        steps = args.steps if name == "osqp" else casadi_steps
        met = simulate(mission, plan, name, settings=FlightSettings(horizon=args.horizon, steps=steps)).record()
        runs[name] = met
    o = runs["osqp"]
    out = {
        "horizon": args.horizon,
        "drones": mission.n,
        "dt_s": mission.dt,
        "osqp_ms_per_drone_median": o["solver_ms_per_drone_median"],
        "osqp_ms_per_drone_p95": o["solver_ms_per_drone_p95"],
        "casadi_ms_per_drone_median": runs["casadi"]["solver_ms_per_drone_median"],
        "casadi_ms_per_drone_p95": runs["casadi"]["solver_ms_per_drone_p95"],
        "casadi_rti_ms_per_drone_median": runs["casadi_rti"]["solver_ms_per_drone_median"],
        "casadi_rti_ms_per_drone_p95": runs["casadi_rti"]["solver_ms_per_drone_p95"],
        "casadi_rti_p95_over_median": runs["casadi_rti"]["solver_ms_per_drone_p95"]
        / runs["casadi_rti"]["solver_ms_per_drone_median"],
        "tracking_err_mean_m": o["tracking_err_mean_m"],
        "tracking_err_max_m": o["tracking_err_max_m"],
        "formation_err_mean_m": o["formation_err_mean_m"],
        "solver_failures": sum(r["solver_failures"] for r in runs.values()),
        "casadi_tracking_err_mean_m": runs["casadi"]["tracking_err_mean_m"],
        "casadi_rti_tracking_err_mean_m": runs["casadi_rti"]["tracking_err_mean_m"],
        "casadi_steps": casadi_steps or mission.steps,
        "max_speed_mps": o["max_speed_mps"],
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
