"""Generalization benchmark: fixed, heuristic and optimized on seeded random missions.

    python scripts/bench_generalization.py [--missions N] [--seed S] [--iterations I]
                                           [--save DIR] [--load DIR]

Missions come from :func:`rhf_opt.random_mission` (seeds S, S+1, ...; 2D and 3D,
4-20 drones, named and custom shapes, 2-6 turns of 20-150 degrees, gates and forests), or from
the TOML files in ``--load DIR`` (e.g. a folder written by ``--save``, to replay). One JSON line
per mission goes to stderr; the last line on stdout is the summary:

    {"missions", "optimized_not_worse", "optimized_infeasible", "baseline_feasible",
     "optimized_infeasible_where_fixed_feasible", "median_objective_ratio_vs_fixed",
     "median_spread_ratio_vs_fixed", "median_optimize_s", "max_optimize_s", "per_mission"}

"not worse" means the optimized objective is no higher than both baselines'; the optimize time
is that of ``optimize(mission, "optimized")``, which fits both baselines too.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

import numpy as np

from rhf_opt import runtime

runtime.configure()

import jax

from rhf_opt.mission import load_mission, mission_from_dict, random_mission, to_toml
from rhf_opt.planning import FitSettings, Options, solve


def _missions(args):
    if args.load:
        for path in sorted(Path(args.load).glob("*.toml")):
            yield load_mission(path)
        return
    for k in range(args.missions):
        doc = random_mission(args.seed + k)
        text = to_toml(doc)
        if args.save:
            Path(args.save).mkdir(parents=True, exist_ok=True)
            (Path(args.save) / f"{doc['name']}.toml").write_text(text, encoding="utf-8")
        yield mission_from_dict(tomllib.loads(text), f"{doc['name']}.toml")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=None, help="Adam iterations per fit (default: the API's)")
    ap.add_argument("--save", default=None, help="write each generated mission as TOML into this folder")
    ap.add_argument("--load", default=None, help="run the TOML missions of this folder instead of generating")
    args = ap.parse_args()
    rows = []
    for mission in _missions(args):
        res = solve(
            mission,
            options=Options() if args.iterations is None else Options(fit=FitSettings(iterations=args.iterations)),
        )
        fixed, heur, opt = (res[k].record() for k in ("fixed", "heuristic", "optimized"))
        row = {
            "mission": mission.name,
            "n": mission.n,
            "d": mission.d,
            "turns": len(mission.waypoints) - 2,
            "obstacles": len(mission.obstacle_names),
            "objective": {k: res[k].metrics["objective"] for k in res},
            "feasible": {k: res[k].metrics["feasible"] for k in res},
            "spread": {k: res[k].metrics["path_length_spread_m"] for k in res},
            "not_worse": opt["objective"] <= min(fixed["objective"], heur["objective"]) + 1e-12,
            "optimize_s": round(opt["wall_time_s"], 2),
            "start": opt["start"],
            "violations": opt["violations"][:3],
        }
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
        # every mission is a new shape: without this, 30 missions' compiled code fills the memory
        jax.clear_caches()
    ratio = [r["objective"]["optimized"] / r["objective"]["fixed"] for r in rows if r["objective"]["fixed"] > 0]
    spread = [r["spread"]["optimized"] / r["spread"]["fixed"] for r in rows if r["spread"]["fixed"] > 0]
    times = [r["optimize_s"] for r in rows]
    summary = {
        "missions": len(rows),
        "optimized_not_worse": sum(r["not_worse"] for r in rows),
        "optimized_infeasible": sum(not r["feasible"]["optimized"] for r in rows),
        "baseline_feasible": sum(r["feasible"]["fixed"] for r in rows),
        "optimized_infeasible_where_fixed_feasible": sum(
            r["feasible"]["fixed"] and not r["feasible"]["optimized"] for r in rows
        ),
        "median_objective_ratio_vs_fixed": float(np.median(ratio)) if ratio else None,
        "median_spread_ratio_vs_fixed": float(np.median(spread)) if spread else None,
        "median_optimize_s": float(np.median(times)) if times else None,
        "max_optimize_s": float(max(times)) if times else None,
        "per_mission": [{k: r[k] for k in ("mission", "n", "d", "not_worse", "optimize_s")} for r in rows],
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
