"""Search benchmark: how fast the population search scores plans against the batched evaluator it
is built on, and what ``rhf-opt optimize`` costs and finds.

    python scripts/bench_search.py [MISSION.toml ...] [--seeds 0 1 2] [--generations G] [--quick]

Per mission (default problems/paper_sim3d.toml):

* the search's rate: ``population_search`` from the beam's schedules (on the fixed plan's
  timing) for ``--generations`` generations after one generation of warm-up (compilation):
  ``plans_per_s`` and ``agent_steps_per_s`` (plans x drones x steps per second);
* the evaluator's rate on the same plans in the same run: ``evaluate_batch`` on one
  generation's batch of the search's start plans, float32, after a warm-up call:
  ``evaluator_agent_steps_per_s``, and ``ratio`` = search / evaluator; and on one plan under as
  many initial errors (its references built once): ``evaluator_one_plan_agent_steps_per_s`` and
  ``ratio_vs_one_plan``;
* ``rhf-opt optimize`` in a fresh process per seed with the compilation cache warm
  (``optimize_warm_s``, the objective per seed and its max/min), and once with an empty cache
  (``optimize_cold_s``; not with ``--quick``), plus the phases of the search's wall time
  (metrics.json ``"search"`` ``"phases"``) of the first seed.

Prints one JSON object: ``missions`` (a list of the above) and ``wall_time_s``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rhf_opt import runtime

runtime.configure()

from rhf_opt.mission import load_mission  # noqa: E402
from rhf_opt.planning import Options, beam_search, fixed_plan, population_search
from rhf_opt.planning._schedules import (
    per_turn,
    retimed,  # noqa: E402
)
from rhf_opt.planning._search import SCORE_DTYPE  # noqa: E402
from rhf_opt.score import PlanScorer, evaluate_batch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def rates(mission, generations: int) -> dict:
    """The search's and the evaluator's agent-steps per second on the same plans."""
    options = Options()
    fixed = per_turn(mission, fixed_plan(mission))
    size = (options.beam.schedules + 2) * options.search.population
    scorer = PlanScorer(mission, size, SCORE_DTYPE)
    beams, _ = beam_search(mission, [fixed], beam=options.beam.width, keep=options.beam.schedules, scorer=scorer)
    starts = {f"beam {i + 1}": retimed(b, fixed) for i, b in enumerate(beams)}
    population_search(
        mission,
        starts,
        dataclasses.replace(options, search=dataclasses.replace(options.search, generations=1)),
        scorer=scorer,
    )
    t0 = time.perf_counter()
    _, log = population_search(
        mission,
        starts,
        dataclasses.replace(options, search=dataclasses.replace(options.search, generations=generations)),
        scorer=scorer,
    )
    search_s = time.perf_counter() - t0
    work = mission.n * (mission.steps + 1)
    batch = [list(starts.values())[k % len(starts)] for k in range(len(starts) * options.search.population)]
    evaluate_batch(mission, batch, dtype=SCORE_DTYPE)
    t0 = time.perf_counter()
    evaluate_batch(mission, batch, dtype=SCORE_DTYPE)
    evaluator_s = time.perf_counter() - t0
    # and on one plan under as many initial errors: its references built once for the whole batch
    errors = np.zeros((len(batch), mission.n, mission.d))
    evaluate_batch(mission, batch[0], initial_errors=errors, dtype=SCORE_DTYPE)
    t0 = time.perf_counter()
    evaluate_batch(mission, batch[0], initial_errors=errors, dtype=SCORE_DTYPE)
    one_plan_s = time.perf_counter() - t0
    search_rate = log["evaluations"] / search_s * work
    evaluator_rate = len(batch) / evaluator_s * work
    return {
        "drones": mission.n,
        "steps": mission.steps,
        "generations": log["generations"],
        "plans_scored": log["evaluations"],
        "search_s": round(search_s, 3),
        "plans_per_s": round(log["evaluations"] / search_s, 1),
        "agent_steps_per_s": round(search_rate),
        "evaluator_plans": len(batch),
        "evaluator_s": round(evaluator_s, 4),
        "evaluator_agent_steps_per_s": round(evaluator_rate),
        "ratio": round(search_rate / evaluator_rate, 4),
        "evaluator_one_plan_agent_steps_per_s": round(len(batch) / one_plan_s * work),
        "ratio_vs_one_plan": round(search_rate * one_plan_s / (len(batch) * work), 4),
    }


def optimize_run(path: Path, seed: int, cache: str | None = None) -> tuple[float, dict]:
    """``rhf-opt optimize`` in a fresh process; its wall time and metrics.json."""
    env = dict(os.environ) | ({"RHF_OPT_COMPILATION_CACHE": cache} if cache else {})
    with tempfile.TemporaryDirectory() as out:
        argv = [sys.executable, "-m", "rhf_opt.cli", "optimize", str(path), "--out", out, "--seed", str(seed),
                "--quiet", "--no-figures"]  # fmt: skip
        t0 = time.perf_counter()
        proc = subprocess.run(argv, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
        if proc.returncode not in (0, 3):
            sys.exit(f"bench_search: optimize {path} failed: {proc.stderr[-2000:]}")
        return wall, json.loads((Path(out) / "metrics.json").read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("missions", nargs="*", type=Path, default=[ROOT / "problems" / "paper_sim3d.toml"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--generations", type=int, default=10)
    ap.add_argument("--quick", action="store_true", help="no run with an empty compilation cache")
    args = ap.parse_args()
    t0 = time.perf_counter()
    out = []
    for path in args.missions:
        mission = load_mission(path)
        row = {"mission": mission.name, **rates(mission, args.generations)}
        walls, objectives, phases = [], [], None
        for seed in args.seeds:
            wall, met = optimize_run(path, seed)
            walls.append(round(wall, 2))
            objectives.append(met["objective"])
            phases = phases or met.get("search", {}).get("phases")
        row |= {"optimize_warm_s": walls, "objectives": objectives, "phases_s": phases}
        low, high = min(objectives), max(objectives)
        row["objective_max_over_min"] = round(high / low, 4) if low > 0 else None
        if not args.quick:
            with tempfile.TemporaryDirectory() as empty:
                row["optimize_cold_s"] = round(optimize_run(path, args.seeds[0], empty)[0], 2)
        out.append(row)
    print(json.dumps({"missions": out, "wall_time_s": round(time.perf_counter() - t0, 1)}))


if __name__ == "__main__":
    main()
