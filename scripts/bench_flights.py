"""Closed-loop stress flights: every mission's optimized plan, every controller, a 1 m initial
error and 2 m/s^2 wind gusts; prints one JSON line per flight, then one JSON object last.

A flight *failed* when, judged here from its trajectory alone (not by the closed loop's own
monitor), a drone ended more than ``FAILED_M`` from its planned position, went below the floor,
or a state became non-finite. An *undetected divergence* is a failed flight whose
``metrics["diverged"]`` is false: the number that must be 0. A *recovered* flight left its plan
on the way (``"diverged"``, as the closed loop reports it) but ended on it.

    python scripts/bench_flights.py [--missions A.toml B.toml ...] [--controllers pd osqp ...]
        [--plans DIR] [--steps N] [--iterations I] [--seed S]

``--plans DIR`` reads ``DIR/<mission name>/plan.json`` where present (e.g. the folders of
``rhf-opt optimize``) and optimizes the others; ``--steps`` flies only the first N steps.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from rhf_opt import runtime

runtime.configure()

from rhf_opt.flight import FlightSettings, simulate
from rhf_opt.interop import read_plan
from rhf_opt.mission import Disturbance, load_mission
from rhf_opt.planning import FitSettings, Options, optimize

ROOT = Path(__file__).resolve().parents[1]
CONTROLLERS = ("pd", "osqp", "casadi_rti", "casadi")
CONDITIONS = {"initial_error_1m": Disturbance(initial_error=1.0), "wind_2": Disturbance(wind=2.0)}
#: A drone this far (m) from its plan at the end has been lost.
FAILED_M = 1.0


def judged(mission, traj) -> dict:
    """This script's own verdict on a flight, from its trajectory alone."""
    pos, ref = np.asarray(traj.positions), np.asarray(traj.references)
    finite = bool(np.all(np.isfinite(pos)))
    final = float(np.linalg.norm(pos[-1] - ref[-1], axis=-1).max()) if finite else float("inf")
    below = (
        mission.d == 3
        and finite
        and bool(np.any(pos[..., -1] < mission.environment.bounds[0] - mission.vehicle.radius))
    )
    return {"final_error_m": final, "below_floor": below, "failed": (not finite) or below or final > FAILED_M}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--missions", nargs="+", default=sorted(str(p) for p in (ROOT / "problems").glob("*.toml")))
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    parser.add_argument("--plans", default=None)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--iterations", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    flights = []
    for path in args.missions:
        mission = load_mission(path)
        saved = Path(args.plans or "", mission.name, "plan.json")
        if args.plans and saved.exists():
            plan = read_plan(saved, mission)
        else:
            options = Options() if args.iterations is None else Options(fit=FitSettings(iterations=args.iterations))
            plan = optimize(mission, "optimized", options=options).plan
        for condition, dist in CONDITIONS.items():
            for controller in args.controllers:
                t0 = time.perf_counter()
                flight = simulate(
                    mission, plan, controller, dist, seed=args.seed, settings=FlightSettings(steps=args.steps)
                )
                traj, met = flight.trajectory, flight.record()
                verdict = judged(mission, traj)
                row = {
                    "mission": mission.name,
                    "n": mission.n,
                    "controller": controller,
                    "condition": condition,
                    "diverged": met["diverged"],
                    **verdict,
                    "undetected": verdict["failed"] and not met["diverged"],
                    "divergences": met["divergences"],
                    "fallbacks": [f"{f['from']}->{f['to']}" for f in met["fallbacks"]],
                    "final_controller": met["final_controller"],
                    "solver_failures": met["solver_failures"],
                    "collisions": met["collisions"],
                    "tracking_err_max_m": met["tracking_err_max_m"],
                    "solver_ms_per_drone_median": met["solver_ms_per_drone_median"],
                    "solver_ms_per_drone_p95": met["solver_ms_per_drone_p95"],
                    "wall_s": round(time.perf_counter() - t0, 1),
                }
                flights.append(row)
                print(json.dumps(row), flush=True)
    rti = [
        f["solver_ms_per_drone_p95"] / f["solver_ms_per_drone_median"]
        for f in flights
        if f["controller"] == "casadi_rti" and f["final_controller"] == "casadi_rti"
    ]
    print(
        json.dumps(
            {
                "flights": len(flights),
                "failed": sum(f["failed"] for f in flights),
                "diverged": sum(f["diverged"] for f in flights),
                "undetected_divergences": sum(f["undetected"] for f in flights),
                # left the plan on the way (reported as diverged) but ended on it: a fallback brought it back
                "recovered": sum(f["diverged"] and not f["failed"] for f in flights),
                "with_collisions": sum(f["collisions"] > 0 for f in flights),
                "rti_p95_over_median_max": max(rti) if rti else None,
            }
        )
    )


if __name__ == "__main__":
    main()
