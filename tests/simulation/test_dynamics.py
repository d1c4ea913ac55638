"""The one agent model: the rollout and the closed loop fly a plan on the same plant."""

import functools

import jax
import numpy as np
from conftest import SMALL_MISSION
from hypothesis import given
from hypothesis import strategies as st

from rhf_opt import initial_plan, rollout, simulate
from rhf_opt.flight import Draws
from rhf_opt.mission import mission_from_dict
from rhf_opt.simulation import dynamics


@given(st.floats(0.1, 10.0), st.floats(0.1, 10.0), st.integers(0, 2**31 - 1))
def test_the_plant_keeps_both_vehicle_limits(max_speed, max_accel, seed):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(6, 3)) * max_speed
    v = dynamics.saturate(v, max_speed, axis=1)
    a = rng.normal(size=(6, 3)) * 10 * max_accel
    p1, v1 = dynamics.plant_step(np.zeros((6, 3)), v, a, 0.02, max_speed, max_accel)
    assert np.all(np.linalg.norm(v1, axis=1) <= max_speed * (1 + 1e-9))
    assert np.all(np.linalg.norm(v1 - v, axis=1) <= max_accel * 0.02 * (1 + 1e-9))
    np.testing.assert_allclose(p1, 0.5 * (v + v1) * 0.02)
    _, v_flown = dynamics.plant_step(np.zeros((6, 3)), v, a, 0.02, max_speed, max_accel, flown=True)
    assert np.all(np.linalg.norm(v_flown, axis=1) <= max_speed * (1 + 1e-9))  # the flown vehicle: a hard clip


def test_numpy_and_jax_plants_agree():
    import jax.numpy as jnp

    rng = np.random.default_rng(0)
    v, a = rng.normal(size=(5, 2)), rng.normal(size=(5, 2)) * 8
    p_np, v_np = dynamics.plant_step(np.zeros((5, 2)), v, a, 0.05, 1.5, 3.0)
    p_j, v_j = dynamics.plant_step(jnp.zeros((5, 2)), jnp.asarray(v), jnp.asarray(a), 0.05, 1.5, 3.0)
    np.testing.assert_allclose(p_np, np.asarray(p_j), atol=1e-12)
    np.testing.assert_allclose(v_np, np.asarray(v_j), atol=1e-12)


@given(st.floats(0.01, 100.0), st.integers(0, 2**31 - 1))
def test_the_smooth_limits_closed_form_derivative_is_the_chain_rules(scale, seed):
    # saturate's JAX path carries its derivative in closed form (fewer kernels in the loop's
    # backward pass): it must equal autodiff of the plain formula, in the vectors and the limit,
    # forward and reverse, from far below the limit to far above it
    import jax.numpy as jnp

    def plain(x, limit):
        q = (x * x).sum(1, keepdims=True) / (limit * limit)
        return x / jnp.sqrt(jnp.sqrt(jnp.sqrt(1.0 + q**4)))

    rng = np.random.default_rng(seed)
    x, limit = jnp.asarray(rng.normal(size=(4, 3, 2)) * scale), jnp.asarray(rng.uniform(0.5, 5.0))
    tx, tl = jnp.asarray(rng.normal(size=x.shape)), jnp.asarray(rng.normal())
    cot = jnp.asarray(rng.normal(size=x.shape))
    ours = lambda x, limit: dynamics.saturate(x, limit, axis=1)  # noqa: E731
    np.testing.assert_allclose(ours(x, limit), plain(x, limit), rtol=1e-14, atol=1e-300)
    for f, g in [
        (jax.jvp(ours, (x, limit), (tx, tl))[1], jax.jvp(plain, (x, limit), (tx, tl))[1]),
        (jax.vjp(ours, x, limit)[1](cot), jax.vjp(plain, x, limit)[1](cot)),
    ]:
        for a, b in zip(jax.tree_util.tree_leaves(f), jax.tree_util.tree_leaves(g)):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * max(1.0, float(jnp.abs(b).max())))


#: How closely the closed loop with the PD controller follows the rollout (m). Both step the same
#: plant and leader law; the rollout's limits are smooth (differentiable; they discount speed a
#: little everywhere), the flown vehicle's hard, which moves leaders by a few millimetres over
#: this mission. Followers also differ in the acceleration they are handed: the rollout's
#: follower law adds its leaders' commanded accelerations, the closed loop's PD the leaders'
#: planned ones (through the same weights), so they part while a leader corrects an error.
PD_LEADER_AGREEMENT_M = 5e-3
PD_FOLLOWER_AGREEMENT_M = 1e-2


def test_the_rollout_and_the_closed_loop_with_pd_fly_the_same_plan():
    m = mission_from_dict(SMALL_MISSION)  # two reorganizations
    g = m.gains
    assert (g.kp_leader, g.kv_leader) == (g.kp_follower, g.kv_follower)  # one PD for both roles
    plan = initial_plan(m)
    calm = np.zeros((m.steps, m.n, m.d))
    for offset in (np.zeros((m.n, m.d)), np.array([[0.3, -0.2]] + [[0.0, 0.0]] * (m.n - 1))):
        planned = rollout(m, plan, initial_error=offset)
        flight = simulate(m, plan, "pd", draws=Draws(offset, calm))
        flown = flight.trajectory
        gap = np.linalg.norm(np.asarray(planned.positions) - flown.positions, axis=-1)
        leaders = np.asarray(planned.leader_mask) > 0.5
        assert gap[leaders].max() < PD_LEADER_AGREEMENT_M, gap[leaders].max()  # one plant, one leader law
        if not offset.any():
            assert gap.max() < PD_FOLLOWER_AGREEMENT_M, gap.max()
        assert not flight.metrics["diverged"]
    # not trivially small because nothing moved
    assert np.linalg.norm(np.asarray(planned.positions[-1] - planned.positions[0]), axis=-1).min() > 3.0


def _model_step(dt, p, v, drive, wn, select_t, mask, dist, g):
    """One closed-loop step composed from rhf_opt.simulation.dynamics (the model's definition)."""
    import jax.numpy as jnp

    a_lead = dynamics.driven_command(p, v, drive, g.kp_leader, g.kv_leader, g.max_accel)
    target = dynamics.leader_mix(wn, select_t, jnp.concatenate([p, v, a_lead], axis=1))
    a_follow = dynamics.follower_command(p, v, target, g.kp_follower, g.kv_follower, g.max_accel)
    a = mask * a_lead + (1.0 - mask) * a_follow + (0.0 if dist is None else dist)
    p1, v1 = dynamics.plant_step(p, v, a, dt, g.max_speed, g.max_accel)
    return p1, v1, (v1 - v) / dt, dynamics.safe_norm(p - target[:, : p.shape[1]], axis=1)[:, 0]


@functools.partial(jax.jit, static_argnums=0)
def _value_and_vjp(step, args, cot):
    """A step's value at ``args`` and its reverse-mode derivative applied to ``cot``, compiled
    once per input shape (the examples differ in values)."""
    out, vjp = jax.vjp(lambda *a: step(0.05, *a), *args)
    return out, vjp(cot)


@given(
    st.integers(0, 2**31 - 1),
    st.sampled_from([2, 3]),
    st.sampled_from([None, "states", "all"]),
    st.booleans(),
    st.floats(0.05, 20.0),
)
def test_the_loop_steps_hand_written_derivative_is_the_models(seed, d, batch, disturbed, scale):
    # the rollout's step carries a hand-written reverse-mode rule (rhf_opt.simulation._step): its value
    # and its derivative in every input (states, the slab row, the disturbance, gains and limits)
    # must be the model's, one rollout or a batch-last one, inputs broadcast or not, below and
    # far above the limits
    import jax.numpy as jnp

    from rhf_opt.mission._scene import AgentParams
    from rhf_opt.simulation import _step as loop_step

    rng = np.random.default_rng(seed)
    n, n_l = 5, 3
    tail = () if batch is None else (4,)
    row_tail = (4,) if batch == "all" else (1,) if batch == "states" else ()
    normal = lambda *shape: jnp.asarray(rng.normal(size=shape))  # noqa: E731
    wn = jnp.asarray(rng.dirichlet(np.ones(n_l), size=(n,) + row_tail))
    wn = jnp.moveaxis(wn, -1, 1) if row_tail else wn
    args = (
        normal(n, d, *tail) * scale,
        normal(n, d, *tail) * scale,
        normal(n, d, *row_tail) * scale * 4,
        wn,
        jnp.asarray(rng.uniform(size=(n, n_l) + row_tail)),
        jnp.asarray(rng.uniform(size=(n, 1) + row_tail)),
        normal(n, d, *tail) if disturbed else None,
        AgentParams(*(jnp.asarray(x) for x in rng.uniform([0.5, 0.5, 0.5, 0.5, 0.5, 1.0], [4, 4, 4, 4, 3, 6]))),
    )
    cot = tuple(normal(*x.shape) for x in jax.eval_shape(functools.partial(_model_step, 0.05), *args))
    (out, grads), (ref, ref_grads) = (_value_and_vjp(step, args, cot) for step in (loop_step.step, _model_step))
    for a, b in zip(out, ref):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * scale)
    for a, b in zip(jax.tree_util.tree_leaves(grads), jax.tree_util.tree_leaves(ref_grads)):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-10 * max(1.0, float(jnp.abs(b).max())))
