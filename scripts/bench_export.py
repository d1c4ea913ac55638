"""Export benchmark: a long patrol flown out as Crazyswarm2 chunks, PX4 setpoints and an MCAP log.

    python scripts/bench_export.py [--seed S] [--turns 12] [--leg 21.5] [--keep DIR]

Builds a seeded patrol (5 drones in a pyramid, ``--turns`` turns of 50-120 degrees, legs of
``--leg`` m, about 4 minutes at 1.3 m/s), writes the run folder of its initial plan, and exports
it in all three formats (Crazyswarm2 at a 2 cm tolerance). Prints one JSON object: the route's
length and duration, and per format its wall time and its largest position error read back
(Crazyswarm2 in float32 on each chunk's clock; PX4 from its setpoints).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from rhf_opt import runtime

runtime.configure()

from rhf_opt.interop import write_run
from rhf_opt.interop.export import export_crazyswarm2, export_mcap, export_px4
from rhf_opt.mission import load_mission, to_toml
from rhf_opt.mission._mission import cruise_durations
from rhf_opt.plan import initial_plan
from rhf_opt.score import metrics
from rhf_opt.simulation import rollout


def patrol(seed: int, turns: int, leg: float) -> dict:
    rng = np.random.default_rng(seed)
    pts, heading = [[0.0, 0.0, 1.5]], 0.0
    for _ in range(turns + 1):
        heading += rng.choice([-1, 1]) * np.radians(rng.uniform(50, 120))
        x, y, _ = pts[-1]
        pts.append(
            [round(x + leg * np.cos(heading), 2), round(y + leg * np.sin(heading), 2), round(rng.uniform(1, 2), 2)]
        )
    # the loader's own timing (starting and stopping at rest), with 15% to spare
    horizon = float(np.sum(cruise_durations(np.array(pts), 1.3))) * 1.15
    return {
        "name": "patrol",
        "formation": {"shape": "pyramid", "size": 1.0, "leaders": 4},
        "vehicle": {"max_speed": 1.9, "max_accel": 3.0, "radius": 0.05},
        "time": {"dt": 0.05, "horizon": round(horizon, 1)},
        "route": {"waypoints": pts, "speed": 1.3},
        "maneuver": {"transition": 3.0, "optimize_shape": False},
        "reorganization": {"max": 4},
        "bounds": {"floor": 0.3, "ceiling": 5.0},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--turns", type=int, default=12)
    ap.add_argument("--leg", type=float, default=21.5)
    ap.add_argument("--keep", default=None, help="write the run folder and exports here (default: a temporary folder)")
    args = ap.parse_args()
    root = Path(args.keep or tempfile.mkdtemp(prefix="rhf-opt-export-"))
    root.mkdir(parents=True, exist_ok=True)
    doc = patrol(args.seed, args.turns, args.leg)
    (root / "patrol.toml").write_text(to_toml(doc), encoding="utf-8")
    mission = load_mission(root / "patrol.toml")
    plan = initial_plan(mission)
    traj = rollout(mission, plan)
    run = root / "run"
    run.mkdir(exist_ok=True)
    write_run(run, mission, plan, traj, metrics(mission, plan, traj))
    out = {
        "route_m": float(np.sum(np.linalg.norm(np.diff(mission.waypoints, axis=0), axis=1))),
        "turns": args.turns,
        "flight_s": float(np.asarray(plan.waypoint_times)[-1]),
    }
    total = 0.0
    for name, fn, kw in (
        ("crazyswarm2", export_crazyswarm2, {"tolerance": 0.02}),
        ("px4", export_px4, {}),
        ("mcap", export_mcap, {}),
    ):
        t0 = time.perf_counter()
        res = fn(run, root / name, force=True, **kw)
        wall = time.perf_counter() - t0
        total += wall
        row = {"wall_s": round(wall, 2)}
        if "max_position_error_m" in res:  # the MCAP log's poses are the plan's own samples
            row["max_position_error_m"] = res["max_position_error_m"]
        if name == "crazyswarm2":
            row["pieces"] = [d["pieces"] for d in res["drones"]]
            row["chunks"] = [len(d["chunks"]) for d in res["drones"]]
            row["max_chunk_pieces"] = max(c["pieces"] for d in res["drones"] for c in d["chunks"])
        out[name] = row
    out["all_formats_s"] = round(total, 2)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
