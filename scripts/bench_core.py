"""Benchmark of the formation core; prints one JSON object.

A *full reorganization* is ``Formation.reorganize(score=...)``: pick the viable leader set with the
highest front score (each agent's nominal position projected on the direction of travel, chosen
by the matroid greedy of ``best_leader_set``), reset to the power-centric topology, compute the
directed stress and the follower map. Median over repeats, in milliseconds.

    python scripts/bench_core.py [--repeats 200]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from rhf_opt import Formation, named_shape, regular_polygon, viable_role_permutations


def median_ms(fn, repeats: int) -> float:
    fn()  # warm caches
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    out: dict = {"reorganization_ms": {}, "role_permutations_ms": {}}
    for n in (5, 20, 100):
        r = named_shape("pentagon") if n == 5 else rng.uniform(-10, 10, size=(n, 3))
        d = r.shape[1]
        f = Formation.create(r, list(range(d + 1)))
        heading = rng.normal(size=d)
        score = f.agent_nominal @ heading
        out["reorganization_ms"][str(n)] = median_ms(lambda f=f, score=score: f.reorganize(score=score), args.repeats)
    shapes = {"6": regular_polygon(6, 1.0), "12": regular_polygon(12, 1.0), "12_3d_generic": rng.normal(size=(12, 3))}
    for key, r in shapes.items():
        reps = max(5, args.repeats // 20)
        out["role_permutations_ms"][key] = median_ms(lambda r=r: viable_role_permutations(r), reps)
    out["targets_ms"] = {"reorganization_5": 0.2, "reorganization_100": 10.0, "paper_slowest": 47.0}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
