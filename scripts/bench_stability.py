"""Stability benchmark: the optimized plan of each mission under several seeds and a tiny move.

    python scripts/bench_stability.py [MISSION.toml ...] [--seeds 0 1 2] [--shift 1e-7] [--iterations I]

For every mission (default: every file in ``problems/``) this runs ``solve`` (fixed, heuristic
and optimized) once per seed, then once more with seed 0 and every waypoint moved by ``--shift``
metres along each axis. One JSON line per mission goes to stderr; the last line on stdout is
the summary:

    {"missions": [{"mission", "n", "d", "fixed", "heuristic", "optimized": {"<seed>" | "shifted":
      {"objective", "spread_m", "feasible", "optimize_s"}}, "max_over_min", "relative_range", "not_worse"}],
     "worst_max_over_min"}

``max_over_min`` is the largest optimized objective over the smallest among the seeds and the
shifted run (null unless all are positive), ``relative_range`` their range over the largest
magnitude; ``not_worse`` holds when every optimized run is no worse than both baselines.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

from rhf_opt import runtime

runtime.configure()

import jax

from rhf_opt.mission import mission_from_dict
from rhf_opt.planning import FitSettings, Options, solve


def _shifted(doc: dict, shift: float) -> dict:
    route = dict(doc["route"])
    route["waypoints"] = [[c + shift for c in w] for w in route["waypoints"]]
    return {**doc, "route": route}


def _row(metrics: dict) -> dict:
    return {
        "objective": metrics["objective"],
        "spread_m": metrics["path_length_spread_m"],
        "feasible": metrics["feasible"],
        "optimize_s": round(metrics["wall_time_s"], 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("missions", nargs="*", help="mission files (default: problems/*.toml)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--shift", type=float, default=1e-7, help="metres added to every waypoint coordinate")
    ap.add_argument("--iterations", type=int, default=None, help="Adam iterations per fit (default: the API's)")
    args = ap.parse_args()
    paths = args.missions or sorted(str(p) for p in Path(__file__).parents[1].glob("problems/*.toml"))
    rows = []
    for path in paths:
        doc = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        runs = [(str(s), doc, s) for s in args.seeds] + [("shifted", _shifted(doc, args.shift), args.seeds[0])]
        row = {"mission": Path(path).stem, "optimized": {}}
        for label, d, seed in runs:
            mission = mission_from_dict(d, path)
            res = solve(mission, seed=seed, options=Options(fit=FitSettings(iterations=args.iterations)))
            row.update(n=mission.n, d=mission.d, **{k: _row(res[k].record()) for k in ("fixed", "heuristic")})
            row["optimized"][label] = _row(res["optimized"].record())
        js = [r["objective"] for r in row["optimized"].values()]
        row["max_over_min"] = max(js) / min(js) if min(js) > 0 else None
        row["relative_range"] = (max(js) - min(js)) / max(abs(max(js)), abs(min(js)), 1e-12)
        best_baseline = min(row["fixed"]["objective"], row["heuristic"]["objective"])
        row["not_worse"] = all(j <= best_baseline + 1e-12 for j in js)
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
        jax.clear_caches()  # every mission is a new shape
    ratios = [r["max_over_min"] for r in rows if r["max_over_min"] is not None]
    print(json.dumps({"missions": rows, "worst_max_over_min": max(ratios) if ratios else None}))


if __name__ == "__main__":
    main()
