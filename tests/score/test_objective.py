import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import ROOT

from rhf_opt.mission import load_mission
from rhf_opt.plan import as_arrays, initial_plan
from rhf_opt.score import context, stack
from rhf_opt.score._objective import objective_terms, total


@pytest.mark.parametrize("name", ["paper_sim3d", "hoop"])
def test_streamed_batch_terms_equal_the_materialized_ones(name):
    # every term weighted, smoothed switches, two plans, initial errors and gusts: the terms
    # accumulated inside the loop equal those of the stacked trajectories (float64)
    from rhf_opt.score import Objective
    from rhf_opt.score._batch import batch_scores
    from rhf_opt.simulation._rollout import run_rollout_batch

    m = load_mission(ROOT / "problems" / f"{name}.toml")
    w = {k: 1.0 for k in m.weights}
    ctx = context(m)
    base = initial_plan(m)
    other = dataclasses.replace(base, shape_keys=base.shape_keys * 1.1, waypoint_times=base.waypoint_times * 1.05)
    plans = jax.tree_util.tree_map(jnp.asarray, stack([as_arrays(p) for p in (base, other)]))
    rng = np.random.default_rng(0)
    errors = jnp.asarray(rng.normal(scale=0.1, size=(2, m.n, m.d)))
    gusts = jnp.asarray(rng.normal(scale=0.3, size=(2, m.steps, m.n, m.d)))

    def materialized(keys):
        p = dataclasses.replace(plans, shape_keys=keys)
        trajs = run_rollout_batch(
            ctx.cfg, ctx.scene, p, plan_axis=0, smoothing=0.2, initial_error=errors, disturbance=gusts
        )
        return jax.vmap(lambda pl, tr: objective_terms(ctx, w, pl, tr))(p, trajs)

    def streamed(keys):
        weights = Objective(tuple(w), tuple(jnp.asarray(x) for x in w.values()))
        out = batch_scores(
            ctx,
            weights,
            dataclasses.replace(plans, shape_keys=keys),
            plan_axis=0,
            smoothing=0.2,
            initial_error=errors,
            disturbance=gusts,
        )
        return {k[5:]: v for k, v in out.items() if k.startswith("term_")}

    ref, got = jax.jit(materialized)(plans.shape_keys), jax.jit(streamed)(plans.shape_keys)
    assert set(ref) == set(got) == set(w)
    for k in ref:
        np.testing.assert_allclose(got[k], ref[k], rtol=1e-12, atol=1e-12, err_msg=k)
    # and their gradients (the sums accumulate outside the checkpointed step)
    g_ref = jax.jit(jax.grad(lambda k: total(w, {n: jnp.sum(v) for n, v in materialized(k).items()})))(plans.shape_keys)
    g_got = jax.jit(jax.grad(lambda k: total(w, {n: jnp.sum(v) for n, v in streamed(k).items()})))(plans.shape_keys)
    np.testing.assert_allclose(g_got, g_ref, rtol=1e-9, atol=1e-9)
