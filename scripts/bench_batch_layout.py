"""The batched scorer's loop layout: the batch-last streamed loop of ``evaluate_batch`` against
``jax.vmap`` of the same scorer on one item (batch-first inside the loop), on the same scenarios
in the same run: why the batch is not a vmap of the one-plan scorer.

    python scripts/bench_batch_layout.py [MISSION.toml] [--sizes 64 256] [--repeats 5]

One plan under B initial errors, float32, one device; each timing the best of ``--repeats``
after a compiling call. Prints JSON: per batch size ``batch_last_s``, ``vmap_s``, their ratio
``vmap_over_batch_last`` and ``max_abs_diff`` of the objectives (0: the same numbers).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from rhf_opt import runtime

runtime.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from rhf_opt.mission import load_mission  # noqa: E402
from rhf_opt.plan import as_arrays, initial_plan  # noqa: E402
from rhf_opt.score._batch import batch_scores  # noqa: E402
from rhf_opt.score._context import context  # noqa: E402
from rhf_opt.score._objective import objective  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("mission", nargs="?", default=str(ROOT / "problems" / "paper_sim3d.toml"))
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 256])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    m = load_mission(args.mission)
    ctx, weights = context(m, jnp.float32), objective(m, jnp.float32)
    plan = as_arrays(initial_plan(m), jnp.float32)

    def batch_last(p, e):
        return batch_scores(ctx, weights, p, plan_axis=None, initial_error=e)["objective"]

    def one(p, e):
        return batch_scores(ctx, weights, p, plan_axis=None, initial_error=e[None])["objective"][0]

    variants = {"batch_last": jax.jit(batch_last), "vmap": jax.jit(jax.vmap(one, in_axes=(None, 0)))}
    rows = {}
    for size in args.sizes:
        errors = jnp.asarray(np.random.default_rng(0).normal(size=(size, m.n, m.d)) * 0.02, jnp.float32)
        row, values = {}, {}
        for name, f in variants.items():
            values[name] = jax.block_until_ready(f(plan, errors))
            best = np.inf
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(f(plan, errors))
                best = min(best, time.perf_counter() - t0)
            row[f"{name}_s"] = best
        row["vmap_over_batch_last"] = row["vmap_s"] / row["batch_last_s"]
        row["max_abs_diff"] = float(jnp.max(jnp.abs(values["vmap"] - values["batch_last"])))
        rows[str(size)] = row
    print(json.dumps({"mission": m.name, "drones": m.n, "steps": m.steps, "sizes": rows}))


if __name__ == "__main__":
    main()
