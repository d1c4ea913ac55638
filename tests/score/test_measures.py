"""The trajectory measures, written once: NumPy and JAX agree, and each means what it says."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rhf_opt import best_leader_set
from rhf_opt.geometry import barycentric_weights
from rhf_opt.geometry._topology import front_leader_sets
from rhf_opt.plan._plan import segment_at
from rhf_opt.score import _measures as measures

seeds = st.integers(0, 2**31 - 1)


@given(seeds, st.integers(2, 9), st.sampled_from([2, 3]))
def test_pair_distances_are_every_pair_once_on_numpy_and_jax(seed, n, d):
    p = np.random.default_rng(seed).normal(size=(4, n, d))
    got = measures.pair_distances(p)
    brute = [[np.linalg.norm(p[t, i] - p[t, j]) for i, j in itertools.combinations(range(n), 2)] for t in range(4)]
    np.testing.assert_allclose(got, brute, rtol=1e-12)
    assert isinstance(got, np.ndarray)
    np.testing.assert_allclose(jax.jit(measures.pair_distances)(jnp.asarray(p)), got, rtol=1e-12)


def test_smooth_distances_have_a_finite_gradient_where_points_meet():
    p = jnp.zeros((3, 2))
    g = jax.grad(lambda x: measures.pair_distances(x, smooth=True).sum())(p)
    assert np.all(np.isfinite(g))
    assert float(measures.pair_distances(p, smooth=True).max()) == pytest.approx(1e-6)
    assert float(measures.pair_distances(np.zeros((3, 2))).max()) == 0.0  # the exact ones are exact


@given(seeds)
def test_segment_at_counts_the_switches_at_or_before_t(seed):
    rng = np.random.default_rng(seed)
    switch = np.sort(rng.uniform(0, 10, rng.integers(0, 5)))
    t = np.concatenate([rng.uniform(-1, 11, 20), switch])  # exactly at a switch: the new segment
    want = np.searchsorted(switch, t, side="right")
    np.testing.assert_array_equal(segment_at(switch, t), want)
    np.testing.assert_array_equal(segment_at(jnp.asarray(switch), jnp.asarray(t)), want)
    assert segment_at(switch, float(t[0])) == want[0] and isinstance(segment_at(switch, 1.0), int)


def test_waypoints_count_only_in_route_order():
    wps = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    # passes waypoint 1 first, then 0, never 2: waypoint 1 is not reached after waypoint 0
    path = np.array([[10.0, 0.0], [5.0, 0.0], [0.0, 0.0], [5.0, 0.0]])
    assert measures.waypoints_reached(path, wps, 0.5) == [True, False, False]
    path = np.vstack([path, [[10.0, 0.2], [20.3, 0.0]]])
    assert measures.waypoints_reached(path, wps, 0.5) == [True, True, True]


def test_leaders_ahead_is_the_gap_along_the_heading():
    p = np.array([[2.0, 0.0], [2.0, 1.0], [0.0, 0.0], [-1.0, 5.0]])
    lead = np.array([1.0, 1.0, 0.0, 0.0])
    assert measures.leaders_ahead(p, np.array([1.0, 0.0]), lead) == pytest.approx(2.5)
    assert measures.leaders_ahead(p, np.array([-1.0, 0.0]), lead) == pytest.approx(-2.5)


@given(seeds, st.integers(5, 12), st.sampled_from([2, 3]))
def test_front_leader_sets_are_distinct_viable_and_skip_the_excluded(seed, n, d):
    rng = np.random.default_rng(seed)
    r = rng.normal(size=(n, d))
    score = rng.normal(size=n)
    k = d + 1
    sets = front_leader_sets(r, k, score, 4, exclude=(0,))
    assert 1 <= len(sets) <= 4 and len(set(sets)) == len(sets)
    for s in sets:
        assert 0 not in s and len(s) == k
        assert np.linalg.matrix_rank(np.hstack([r[list(s)], np.ones((k, 1))])) == d + 1
    assert front_leader_sets(r, k, score, 1)[0] == best_leader_set(r, k, score)
    if len(sets) > 1:  # the runner-up swaps out the first set's weakest leader
        weakest = min(sets[0], key=lambda i: score[i])
        assert weakest not in sets[1]


def test_near_ties_go_to_the_lower_index():
    # slots 0, 1, 2 are collinear and tied at the front: two of them lead, with slot 3
    r = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 2.0], [0.0, 0.0], [-1.0, 0.0]])
    noisy = r[:, 0] + np.array([0.0, 1e-13, 2e-13, 0.0, 0.0])
    assert best_leader_set(r, 3, noisy) == (0, 1, 3)  # noise does not pick (1, 2, 3)
    assert best_leader_set(r, 3, noisy + np.array([0.0, 0.0, 1e-6, 0.0, 0.0])) == (0, 2, 3)  # a real lead does


@given(seeds, st.integers(3, 8), st.sampled_from([2, 3]), st.floats(1e-3, 1e3))
def test_barycentric_weights_reproduce_the_points_and_are_affine_invariant(seed, extra, d, scale):
    rng = np.random.default_rng(seed)
    anchors = rng.normal(size=(d + 1 + extra % 3, d))
    points = rng.normal(size=(extra, d))
    w = barycentric_weights(anchors, points)
    np.testing.assert_allclose(w @ anchors, points, atol=1e-9 * (1 + np.abs(points).max()))
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-12)
    a = rng.normal(size=(d, d)) + 3 * np.eye(d)
    b = rng.normal(size=d)
    moved = barycentric_weights(scale * anchors @ a.T + b, scale * points @ a.T + b)
    np.testing.assert_allclose(
        moved @ (scale * anchors @ a.T + b), scale * points @ a.T + b, atol=1e-8 * scale * (1 + np.abs(points).max())
    )
    np.testing.assert_allclose(jax.jit(barycentric_weights)(jnp.asarray(anchors), jnp.asarray(points)), w, atol=1e-10)


def test_det_omega_ff_is_one_for_the_power_centric_stress():
    from rhf_opt import Formation, regular_polygon

    f = Formation.create(regular_polygon(6, 1.0), [0, 1, 2])
    assert measures.det_omega_ff(f) == pytest.approx(1.0)
    assert measures.det_omega_ff(Formation.create(regular_polygon(3, 1.0), [0, 1, 2])) == 1.0
