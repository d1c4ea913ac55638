import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import ROOT

from rhf_opt import viable_role_permutations
from rhf_opt.errors import MissionError
from rhf_opt.mission import load_mission
from rhf_opt.plan import as_arrays, initial_plan, plan_references
from rhf_opt.score import context, evaluate_batch, metrics
from rhf_opt.score._objective import objective_terms, total
from rhf_opt.simulation import rollout, run_rollout


def _bench():
    """The rollout benchmark's module (its mission, plan and NumPy loop)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_rollout", ROOT / "scripts" / "bench_rollout.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def _switching_plan(m):
    perms = viable_role_permutations(m.nominal)
    return initial_plan(m, leaders=[[0, 1, 4], [1, 2, 3], [0, 2, 3]], perms=[perms[0], perms[0], perms[3]])


def _loss(m, smoothing):
    ctx, w = context(m), dict(m.weights)

    def loss(keys, switch):
        base = as_arrays(_switching_plan(m))
        plan = dataclasses.replace(base, shape_keys=keys, switch_times=switch)
        traj = run_rollout(ctx.cfg, ctx.scene, plan, smoothing)
        return total(w, objective_terms(ctx, w, plan, traj))

    return loss


def test_exp4_followers_track_and_line_works():
    m = load_mission(ROOT / "problems" / "exp4_pentagon.toml")
    plan = initial_plan(m)
    assert plan.leaders.tolist() == [[0, 1, 4], [1, 2, 3], [0, 2, 3], [0, 1, 4]]
    traj = rollout(m, plan)
    met = metrics(m, plan, traj)
    # documented in the README: followers stay within 0.3 m of their stress-localized targets
    assert met["max_formation_error_m"] < 0.3
    assert met["collisions"] == 0 and met["reached_all_waypoints"]
    assert met["det_omega_ff_min"] > 0.99
    # the singular keyframe [[2,0],[0.5,0]] at t = 4 s: the references collapse onto a line
    ref = np.asarray(traj.references)[int(round(4.0 / m.dt))]
    centred = ref - ref.mean(0)
    assert np.linalg.svd(centred, compute_uv=False)[1] < 1e-9
    # no reference jumps at the switch times (re-expression): one step moves < max_speed * dt * 1.5
    steps = np.linalg.norm(np.diff(np.asarray(traj.references), axis=0), axis=-1)
    assert steps.max() < 1.5 * m.vehicle.max_speed * m.dt


def test_the_rollout_matches_a_per_step_numpy_loop():
    # the benchmark's NumPy baseline on its own mission: the same agent model stepped in NumPy,
    # with follower maps from the NumPy stress code; three reorganizations, one relabelling by
    # a symmetry, 4000 steps
    bench = _bench()
    m = bench.bench_mission(4000)
    plan = bench.bench_plan(m)
    prep = plan_references(m, plan)
    pos, _ = bench.numpy_rollout(m, plan, prep)
    np.testing.assert_allclose(np.asarray(rollout(m, plan).positions), pos, atol=1e-9)


def test_gradients_match_central_differences(small_mission):
    m = dataclasses.replace(small_mission, weights={**small_mission.weights, "front": 1.0, "path_length_std": 1.0})
    base = as_arrays(_switching_plan(m))
    loss = jax.jit(_loss(m, 0.1))
    keys = base.shape_keys + 0.05 * jnp.asarray(np.random.default_rng(1).normal(size=base.shape_keys.shape))
    switch = base.switch_times
    gk, gs = jax.grad(loss, argnums=(0, 1))(keys, switch)
    h = 1e-5
    for idx in [(1, 0, 0), (1, 1, 0), (2, 0, 1)]:
        e = jnp.zeros_like(keys).at[idx].set(h)
        fd = (loss(keys + e, switch) - loss(keys - e, switch)) / (2 * h)
        np.testing.assert_allclose(gk[idx], fd, rtol=1e-5, atol=1e-8)
    # The references are C1 but not C2 in a switch time (the smoothstep blend starts where a grid
    # point crosses it), so the central difference converges only linearly in h: use a small h.
    h = 1e-6
    for i in range(2):
        e = jnp.zeros_like(switch).at[i].set(h)
        fd = (loss(keys, switch + e) - loss(keys, switch - e)) / (2 * h)
        np.testing.assert_allclose(gs[i], fd, rtol=2e-3, atol=1e-7)
        assert abs(float(gs[i])) > 1e-6  # the smoothed switch really reaches the switch times


def test_smoothed_switches_converge_to_the_hard_ones():
    # the smoothed rollout blends the neighbouring segments' roles (for gradients in the switch
    # times): as the blend's width shrinks it must become the hard-switch rollout, about linearly.
    # An agent that leads only in a later segment has a tiny positive blended mask long before
    # its switch; it must fly as the follower it is then, not as a leader (on the benchmark's
    # mission that made the gap 0.43 m at every width down to 0.03 s).
    bench = _bench()
    m = bench.bench_mission(4000)
    ctx, plan = context(m), as_arrays(bench.bench_plan(m))
    hard = jax.jit(lambda p: run_rollout(ctx.cfg, ctx.scene, p, None).positions)(plan)
    smoothed = jax.jit(
        lambda p, tau: run_rollout(ctx.cfg, ctx.scene, p, tau).positions
    )  # one compilation for every width
    gaps = [float(jnp.abs(smoothed(plan, tau) - hard).max()) for tau in (0.1, 0.03, 0.01)]
    assert gaps[1] < 0.5 * gaps[0] and gaps[2] < 0.5 * gaps[1], gaps
    assert gaps[2] < 2.0 * 0.01, gaps  # under 2 m per second of blend width


def test_the_compiled_rollout_gradient_calls_no_lapack(small_mission):
    # jaxlib 0.10's batched LAPACK kernels can deadlock XLA:CPU's thread pool when two fits run_rollout
    # them at once (rhf_opt.geometry.spd_solve): the rollout, its objective and their gradient use none
    m = small_mission
    text = (
        jax.jit(jax.value_and_grad(_loss(m, 0.1), argnums=(0, 1)))
        .lower(as_arrays(_switching_plan(m)).shape_keys, as_arrays(_switching_plan(m)).switch_times)
        .compile()
        .as_text()
    )
    calls = [line for line in text.splitlines() if "custom-call(" in line]  # LAPACK is reached by custom calls
    assert not calls, calls[:3]


def test_rollout_input_errors(small_mission):
    m = small_mission
    plan = initial_plan(m)
    with pytest.raises(MissionError, match="switch_smoothing"):
        rollout(m, plan, switch_smoothing=-1.0)
    with pytest.raises(MissionError, match="initial_error: expected shape"):
        rollout(m, plan, initial_error=np.zeros((2, 2)))
    bad = dataclasses.replace(plan, perms=np.array([[0, 1, 2, 3, 4], [1, 0, 2, 3, 4], [0, 1, 2, 3, 4]]))
    with pytest.raises(MissionError, match="segment 1: permutation \\[1, 0, 2, 3, 4\\] is not an affine symmetry"):
        rollout(m, bad)
    bad = dataclasses.replace(plan, leaders=np.array([[0, 1, 2], [0, 1, 2], [0, 1, 1]]))
    with pytest.raises(MissionError, match="segment 2"):
        rollout(m, bad)
    bad = dataclasses.replace(plan, switch_times=np.array([6.0, 3.0]))
    with pytest.raises(MissionError, match="increase strictly"):
        rollout(m, bad)
    with pytest.raises(MissionError, match="nothing is batched"):
        evaluate_batch(m, plan)
