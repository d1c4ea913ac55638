"""The maneuver: the heading's corners, heading-following relabelling, plan blend times."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rhf_opt import viable_role_permutations
from rhf_opt.errors import MissionError
from rhf_opt.mission import mission_from_dict
from rhf_opt.plan import Plan, as_arrays, check_plan, initial_plan
from rhf_opt.plan import _maneuver as maneuver
from rhf_opt.score import context
from rhf_opt.score._objective import terms_of
from rhf_opt.simulation import rollout, run_rollout

LEFT_TURN = {
    "name": "left_turn",
    "formation": {"shape": "square", "size": 1.2, "leaders": 3},
    "time": {"dt": 0.05, "horizon": 30.0},
    "route": {"waypoints": [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]], "speed": 1.2},
    "maneuver": {"transition": 15.0, "optimize_shape": False},
}


@given(turn=st.floats(-170, 170).filter(lambda a: abs(a) > 5), leg=st.floats(3.0, 30.0), speed=st.floats(0.5, 3.0))
def test_heading_turns_monotonically_between_the_legs(turn, leg, speed):
    a = np.radians(turn)
    pts = jnp.array([[0.0, 0.0], [leg, 0.0], [leg + 8.0 * np.cos(a), 8.0 * np.sin(a)]])
    knots = jnp.array([0.0, leg / speed, leg / speed + 8.0 / speed])
    t = jnp.linspace(0.2, float(knots[-1]) - 0.2, 800)
    _, db = maneuver.route(t, knots, pts, maneuver.HEADING_CORNER, apex=False)
    psi = np.unwrap(np.arctan2(np.asarray(db[:, 1]), np.asarray(db[:, 0])))
    steps = np.diff(psi) * np.sign(a)
    assert steps.min() > -1e-9  # no dip against the turn, no overshoot coming back
    assert np.abs(psi).max() <= abs(a) + 1e-9
    np.testing.assert_allclose([psi[0], psi[-1]], [0.0, a], atol=1e-9)


def _rotation_perm(m, degrees):
    """The role permutation whose relabelling map is a rotation by ``degrees``."""
    for perm in viable_role_permutations(m.nominal):
        tk, _ = maneuver.relabel_maps(jnp.asarray(m.nominal), jnp.asarray([list(range(m.n)), list(perm)]))
        if np.allclose(
            np.asarray(tk[0]),
            np.array(
                [
                    [np.cos(np.radians(degrees)), -np.sin(np.radians(degrees))],
                    [np.sin(np.radians(degrees)), np.cos(np.radians(degrees))],
                ]
            ),
            atol=1e-9,
        ):
            return list(perm)
    raise AssertionError(f"no {degrees} degree symmetry")


def _world_yaw(traj):
    ref = np.asarray(traj.references)
    v = ref[:, 2] - ref[:, 0]
    return np.degrees(np.unwrap(np.arctan2(v[:, 1], v[:, 0])))


def test_relabelling_matched_to_a_turn_holds_the_shape_still():
    m = mission_from_dict(LEFT_TURN)
    ident = list(range(m.n))
    matched = initial_plan(m, switch_times=[5.0], perms=[ident, _rotation_perm(m, 90.0)])
    unmatched = initial_plan(m, switch_times=[5.0], perms=[ident, ident])
    yaw = _world_yaw(rollout(m, matched))
    assert np.abs(np.diff(yaw)).sum() < 0.5  # still in the world through the 90 degree turn
    assert abs(_world_yaw(rollout(m, unmatched))[-1] - yaw[0] - 90.0) < 0.5  # it turns with the heading
    # a rigid translation: every slot's reference path has the same length
    ref = np.asarray(rollout(m, matched).references)
    lengths = np.linalg.norm(np.diff(ref, axis=0), axis=-1).sum(0)
    assert lengths.max() - lengths.min() < 1e-3 * lengths.mean()


def test_blend_times_are_differentiable_and_change_the_blend():
    m = mission_from_dict(LEFT_TURN)
    ctx = context(m)
    # a relabelling that does not match the turn (180 degrees): its blend is timed
    base = as_arrays(initial_plan(m, switch_times=[5.0], perms=[list(range(m.n)), _rotation_perm(m, 180.0)]))

    @jax.jit
    def spread(blend):
        traj = run_rollout(ctx.cfg, ctx.scene, dataclasses.replace(base, transitions=blend))
        ref = traj.references
        lengths = jnp.sum(jnp.sqrt(jnp.sum(jnp.diff(ref, axis=0) ** 2, -1) + 1e-12), 0)
        return jnp.std(lengths)

    blend = jnp.array([6.0])
    g = jax.jit(jax.grad(spread))(blend)
    h = 1e-5
    fd = (spread(blend + h) - spread(blend - h)) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-4)
    assert abs(float(g[0])) > 1e-4


def test_waypoint_term_is_continuous_in_the_arrival_times():
    m = mission_from_dict(LEFT_TURN)
    ctx = context(m)
    base = as_arrays(initial_plan(m))
    traj = rollout(m, initial_plan(m))

    def term(t1):
        plan = dataclasses.replace(base, waypoint_times=base.waypoint_times.at[1].set(t1))
        return terms_of(ctx, ("waypoints",), plan, traj)["waypoints"]

    # across the midpoint between two grid samples, where a rounded sample index jumps
    mid = (np.floor(float(base.waypoint_times[1]) / m.dt) + 0.5) * m.dt
    assert abs(float(term(mid + 1e-7)) - float(term(mid - 1e-7))) < 1e-6
    # and its derivative is the centre's velocity term, seen by a difference over several samples
    h = 2 * m.dt
    fd = (term(mid + h) - term(mid - h)) / (2 * h)
    np.testing.assert_allclose(jax.grad(term)(jnp.asarray(mid)), fd, rtol=0.05)


def test_plan_blend_times_round_trip_and_validate():
    m = mission_from_dict(LEFT_TURN)
    plan = dataclasses.replace(
        initial_plan(m, switch_times=[5.0, 12.0], perms=[list(range(m.n))] * 3), transitions=np.array([2.5, 4.0])
    )
    data = plan.to_dict()
    assert [s.get("transition") for s in data["segments"]] == [None, 2.5, 4.0]
    np.testing.assert_array_equal(Plan.from_dict(data).transitions, [2.5, 4.0])
    for s in data["segments"]:
        s.pop("transition", None)
    # plans written before blend times were per switch take the mission's transition
    np.testing.assert_array_equal(Plan.from_dict(data, m.transition).transitions, [15.0, 15.0])
    with pytest.raises(MissionError, match="transition"):
        Plan.from_dict(data)
    with pytest.raises(MissionError, match=r"plan.transitions\[1\] = -1.0"):
        check_plan(m, dataclasses.replace(plan, transitions=np.array([2.5, -1.0])))
    with pytest.raises(MissionError, match="plan.transitions: expected shape"):
        check_plan(m, dataclasses.replace(plan, transitions=np.array([2.5])))


@given(st.integers(0, 2**31 - 1), st.integers(2, 60), st.integers(1, 4))
def test_the_segmented_running_maximum_and_its_derivative(seed, length, segments):
    # the heading-following blend's monotone envelope: each segment's own running maximum, and
    # its derivative that of x at the running argmax (exact values: no offset round trip)
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 1, length)
    seg = np.sort(rng.integers(0, segments, length))
    expected, argmax = np.empty(length), np.empty(length, int)
    for t in range(length):
        inside = np.flatnonzero((seg == seg[t]) & (np.arange(length) <= t))
        argmax[t] = inside[np.argmax(x[inside])]
        expected[t] = x[argmax[t]]
    # jitted: one compilation per example's length, not one per operation
    got = jax.jit(maneuver._segmented_running_max)(jnp.asarray(x), jnp.asarray(seg))
    np.testing.assert_array_equal(np.asarray(got), expected)
    jac = jax.jit(jax.jacobian(maneuver._segmented_running_max))(jnp.asarray(x), jnp.asarray(seg))
    np.testing.assert_array_equal(np.asarray(jac), np.eye(length)[argmax])
