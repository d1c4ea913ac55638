"""Benchmark of map obstacles; prints one JSON object as its last line.

A 3D forest mission (a bipyramid of 5 drones crossing 30 m of trees between a floor and a
ceiling) is written twice: with its trees as cylinders, and with them as a lidar-style scan of
their trunks (``rhf_opt.mission.scan_points``, 2 cm noise) of about ``--points`` points in a PLY
file read through ``[[obstacles]] type = "map"`` at 0.1 m resolution.

* ``points``, ``grid_shape``, ``grid_mb``: the cloud's size and its distance grid's.
* ``build_s``: loading the map mission (reading the PLY, the KD-tree, the grid) less loading the
  cylinder mission: what the map costs.
* ``rollout_fwd_ratio_vs_analytic``: the batched hard-switch scoring (``PlanScorer``: rollout and
  objective, float32, 64 plans a call) of the map mission over that of the cylinder mission,
  medians of repeats.
* ``hard_check_s``: the exact safety check (``rhf_opt.score.violations``: distances to the cloud's
  points by KD-tree at every sample) of one plan's trajectory.

    python scripts/bench_maps.py [--points N]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

from rhf_opt import runtime

runtime.configure()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from rhf_opt.mission import mission_from_dict, to_toml
from rhf_opt.mission._scan import scan_points, write_cloud
from rhf_opt.plan import initial_plan  # noqa: E402
from rhf_opt.planning import evaluate  # noqa: E402
from rhf_opt.score import PlanScorer, violations  # noqa: E402

MISSION = {
    "name": "forest3d",
    "formation": {"shape": "bipyramid", "size": 1.0, "leaders": 4},
    "vehicle": {"max_speed": 1.9, "max_accel": 3.0},
    "time": {"dt": 0.02, "horizon": 40.0},
    "route": {"waypoints": [[0.0, 0.0, 1.5], [15.0, 1.5, 2.0], [30.0, 0.0, 1.5]], "speed": 1.5},
    "bounds": {"floor": 0.0, "ceiling": 4.0},
    "forest": {"seed": 3, "count": 40, "region": [[2.0, -6.0], [28.0, 6.0]], "radius": [0.15, 0.3], "corridor": 0.8},
}


def median_s(fn, *args, repeats=7) -> float:
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, default=1_050_000, help="about this many points in the cloud")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cyl_file = Path(tmp) / "forest3d.toml"
        cyl_file.write_text(to_toml(MISSION))
        t0 = time.perf_counter()
        cylinders = mission_from_dict(MISSION, str(cyl_file))
        load_cyl = time.perf_counter() - t0
        # the spacing that gives about --points on the trunks' surfaces
        few = scan_points(cylinders, spacing=0.1)
        spacing = 0.1 * math.sqrt(len(few) / args.points)
        cloud = scan_points(cylinders, spacing=spacing, noise=0.02, seed=0)
        write_cloud(Path(tmp) / "scan.ply", cloud)
        doc = {k: v for k, v in MISSION.items() if k != "forest"} | {"name": "forest3d_scan"}
        extent = [[-3.0, -8.0, 0.0], [33.0, 8.0, 4.0]]
        doc["obstacles"] = [{"type": "map", "file": "scan.ply", "resolution": 0.1, "extent": extent}]
        map_file = Path(tmp) / "forest3d_scan.toml"
        map_file.write_text(to_toml(doc))
        t0 = time.perf_counter()
        scanned = mission_from_dict(doc, str(map_file))
        load_map = time.perf_counter() - t0

        plan = initial_plan(cylinders)
        plans = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x)[None], 64, axis=0), plan)
        fwd = {m.name: median_s(PlanScorer(m, 64, np.float32), plans) for m in (cylinders, scanned)}
        traj, _, _ = evaluate(scanned, plan)
        violations(scanned, plan, traj)  # compiled once
        t0 = time.perf_counter()
        violations(scanned, plan, traj)
        check = time.perf_counter() - t0
    grid = scanned.environment.grid
    print(
        json.dumps(
            {
                "points": len(scanned.maps[0].points),
                "grid_shape": list(grid.shape),
                "grid_mb": round(grid.nbytes / 2**20, 2),
                "build_s": round(load_map - load_cyl, 3),
                "load_cylinders_s": round(load_cyl, 3),
                "load_map_s": round(load_map, 3),
                "scorer_64_plans_s": {"cylinders": fwd[cylinders.name], "map": fwd[scanned.name]},
                "rollout_fwd_ratio_vs_analytic": fwd[scanned.name] / fwd[cylinders.name],
                "hard_check_s": round(check, 3),
                "samples_checked": int(np.asarray(traj.positions).shape[0] * scanned.n),
            }
        )
    )


if __name__ == "__main__":
    main()
