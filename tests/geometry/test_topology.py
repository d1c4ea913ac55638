import itertools
import time

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from strategies import affine_maps, configurations

from rhf_opt import (
    FormationError,
    best_leader_set,
    in_affine_image,
    named_shape,
    power_centric_edges,
    reexpress,
    regular_polygon,
    viable_role_permutations,
)
from rhf_opt.geometry import viable_leader_sets
from rhf_opt.geometry._affine import affine_rank


def test_power_centric_edges():
    assert power_centric_edges(4, [2, 0, 1]) == [(0, 3), (1, 3), (2, 3)]
    assert len(power_centric_edges(6, [0, 1, 2])) == 9
    with pytest.raises(FormationError, match="out of range"):
        power_centric_edges(3, [0, 3])


@pytest.mark.parametrize(
    "shape, count",
    [
        (regular_polygon(5, 1.2), 10),
        (regular_polygon(6, 1.0), 12),
        (np.array([[0, 0], [1, 0], [1.4, 1], [0.4, 1]]), 8),  # parallelogram
        (np.array([[0, 0], [1, 0], [0.2, 1]]), 6),  # d+1 points in general position: (d+1)!
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.1, 0.3, 1]]), 24),
        (np.array([[0, 0], [1, 0], [0.3, 1.7], [2.1, 0.4], [-1.2, 0.9]]), 1),  # generic
    ],
)
def test_symmetry_group_sizes(shape, count):
    perms = viable_role_permutations(shape)
    assert len(perms) == count
    assert perms[0] == tuple(range(len(shape)))
    assert perms[1:] == sorted(perms[1:])
    for p in perms:
        assert in_affine_image(shape, shape[list(p)])


def test_twelve_agents_fast():
    r = np.random.default_rng(0).normal(size=(12, 3))
    t = time.perf_counter()
    assert viable_role_permutations(r) == [tuple(range(12))]
    # generous bound (the benchmark measures it properly); guards against n! enumeration
    assert time.perf_counter() - t < 5.0
    assert len(viable_role_permutations(regular_polygon(12, 1.0))) == 24


@given(configurations(max_n=7))
def test_viable_leader_sets_match_definition(r):
    n, d = r.shape
    sets = viable_leader_sets(r, d + 1)
    assert sets == sorted(sets)
    expected = [c for c in itertools.combinations(range(n), d + 1) if affine_rank(r[list(c)]) == d + 1]
    assert sets == expected


def test_viable_leader_sets_excludes_collinear():
    r = np.array([[0, 0], [1, 0], [2, 0], [0, 1]], float)
    assert (0, 1, 2) not in viable_leader_sets(r, 3)
    assert len(viable_leader_sets(r, 3)) == 3
    with pytest.raises(FormationError, match="n_leaders = 2"):
        viable_leader_sets(r, 2)


def test_best_leader_set_prefers_front_and_spans():
    r = np.array([[3, 0], [3, 1], [3, 2], [0, 0], [-1, 1]], float)  # first three collinear at front
    lead = best_leader_set(r, 3, r[:, 0])
    assert affine_rank(r[list(lead)]) == 3
    assert lead == (0, 1, 3)
    assert best_leader_set(r, 4, r[:, 0]) == (0, 1, 2, 3)


@given(st.data())
def test_reexpress_keeps_positions(data):
    r = data.draw(st.sampled_from([regular_polygon(5, 1.2), regular_polygon(4, 2.0), named_shape("pyramid")]))
    perms = viable_role_permutations(r)
    p_old = data.draw(st.sampled_from(perms))
    p_new = data.draw(st.sampled_from(perms))
    a, b = data.draw(affine_maps(r.shape[1]))
    a2, b2 = reexpress(a, b, r, p_old, p_new)
    np.testing.assert_allclose(r[list(p_new)] @ a2.T + b2, r[list(p_old)] @ a.T + b, atol=1e-9)


def test_reexpress_refuses_non_symmetry():
    r = regular_polygon(5, 1.2)
    with pytest.raises(FormationError, match="not an affine relabelling"):
        reexpress(np.eye(2), np.zeros(2), r, (0, 1, 2, 3, 4), (1, 0, 2, 3, 4))
    with pytest.raises(FormationError, match="perm_new"):
        reexpress(np.eye(2), np.zeros(2), r, (0, 1, 2, 3, 4), (0, 1, 2, 3))
    with pytest.raises(FormationError, match="A: expected"):
        reexpress(np.eye(3), np.zeros(2), r, (0, 1, 2, 3, 4), (0, 1, 2, 3, 4))


@given(
    st.sampled_from(["triangle", "square", "pentagon", "hexagon", "pyramid", "bipyramid"]), st.integers(0, 2**31 - 1)
)
def test_symmetries_are_affine_invariant_and_match_the_definition(name, seed):
    from rhf_opt import in_affine_image, named_shape

    r = named_shape(name)
    rng = np.random.default_rng(seed)
    d = r.shape[1]
    a = rng.normal(size=(d, d)) + 2 * np.eye(d)
    assume(abs(np.linalg.det(a)) > 0.3 and np.linalg.cond(a) < 20)
    moved = r @ a.T + rng.normal(size=d)
    perms = viable_role_permutations(r)
    assert viable_role_permutations(moved) == perms  # the group of A r + b is the group of r
    brute = [p for p in itertools.permutations(range(len(r))) if in_affine_image(r, r[list(p)])]
    assert sorted(perms) == sorted(brute)


def test_symmetries_of_large_formations_are_fast():
    lattice = np.array([[x, y, z] for x in range(5) for y in range(5) for z in range(2)], float)
    t = time.perf_counter()
    assert len(viable_role_permutations(lattice)) == 16  # the square's 8, times the flip in z
    assert len(viable_role_permutations(regular_polygon(100, 1.0))) == 200
    assert viable_role_permutations(np.random.default_rng(2).normal(size=(100, 3))) == [tuple(range(100))]
    assert time.perf_counter() - t < 5.0  # generous (measured ~0.2 s); guards against enumeration


def test_front_leaders_of_a_thin_front_still_localize_the_followers_with_a_bounded_gain():
    # rings of 60 slots, 10 m across, in layers 1 m apart: the four front-most slots that add a
    # new direction span R^3 only barely; the greedy set moves back until the gain is bounded
    from rhf_opt.geometry import Formation
    from rhf_opt.geometry._affine import MAX_FOLLOWER_GAIN
    from rhf_opt.geometry._topology import greedy_leaders

    a = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    r = np.concatenate(
        [
            np.stack([10 * np.cos(a + k * np.pi / 60), 10 * np.sin(a + k * np.pi / 60), np.full(60, 1.0 * k)], -1)
            for k in range(5)
        ]
    )
    lead = greedy_leaders(r, 4, r[:, 0])
    f = Formation.create(r, list(lead))  # raises above MAX_FOLLOWER_GAIN
    assert np.linalg.norm(f.follower_map, 2) <= MAX_FOLLOWER_GAIN
