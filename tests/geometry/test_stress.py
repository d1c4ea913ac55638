import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import affine_maps, configurations, leader_sets

from rhf_opt import FormationError, follower_map, power_centric_edges, stability_margin, stress_matrix

ZHAO_W = np.array([4, 4, -2, -2, 8, -2, 8, -2, 1, 4, 4, 2]) / np.sqrt(213)
ZHAO_MAP = np.array([[-1, 1.5, 0.5], [-1, 0.5, 1.5], [-2, 2, 1], [-2, 1, 2]])


def pbar(r):
    return np.hstack([r, np.ones((len(r), 1))])


def test_zhao_published_stress(zhao):
    r, edges = zhao
    omega = stress_matrix(r, edges, kind="undirected")
    w = np.array([-omega[i, j] for i, j in edges])
    np.testing.assert_allclose(w, ZHAO_W, atol=1e-10)
    np.testing.assert_allclose(omega, omega.T)
    np.testing.assert_allclose(omega @ pbar(r), 0, atol=1e-12)
    ev = np.linalg.eigvalsh(omega)
    assert np.all(ev > -1e-12) and np.sum(ev > 1e-9) == 7 - 2 - 1
    on_edge = np.zeros((7, 7), bool)
    for i, j in edges:
        on_edge[i, j] = on_edge[j, i] = True
    np.fill_diagonal(on_edge, True)
    assert np.all(omega[~on_edge] == 0)
    np.testing.assert_allclose(follower_map(omega, [0, 1, 2]), ZHAO_MAP, atol=1e-10)


@given(configurations(max_n=8))
def test_undirected_complete_graph_psd(r):
    n, d = r.shape
    omega = stress_matrix(r, list(itertools.combinations(range(n), 2)), kind="undirected")
    np.testing.assert_allclose(omega @ pbar(r), 0, atol=1e-9)
    ev = np.linalg.eigvalsh(omega)
    assert ev[0] > -1e-9
    assert np.sum(ev > 1e-7) == n - d - 1
    assert np.isclose(np.linalg.norm(omega[np.triu_indices(n, 1)]), 1.0)


def test_undirected_multidimensional_null_space_beats_two_basis_vectors():
    # 8 points, complete graph: the equilibrium stresses form a 28 - 16 + ... dimensional space.
    r = np.random.default_rng(3).normal(size=(8, 2))
    omega = stress_matrix(r, list(itertools.combinations(range(8), 2)), kind="undirected")
    ev = np.linalg.eigvalsh(omega)
    assert np.sum(ev > 1e-7) == 5


@pytest.mark.parametrize(
    "edges",
    [
        [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, 6)],  # a path (tree)
        [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 0)],  # a cycle
    ],
)
def test_undirected_refuses_non_rigid(zhao, edges):
    r, _ = zhao
    with pytest.raises(FormationError, match="stress"):
        stress_matrix(r, edges, kind="undirected")


@given(configurations(), st.data())
def test_directed_power_centric(r, data):
    lead = data.draw(leader_sets(r))
    n = len(r)
    omega = stress_matrix(r, power_centric_edges(n, lead), kind="directed")
    np.testing.assert_allclose(omega @ pbar(r), 0, atol=1e-9)  # equilibrium
    fol = [i for i in range(n) if i not in lead]
    np.testing.assert_allclose(omega[np.ix_(fol, fol)], np.eye(len(fol)), atol=1e-12)
    assert np.all(omega[list(lead)] == 0)
    np.testing.assert_allclose(omega[fol].sum(axis=1), 0, atol=1e-12)


@given(configurations(), st.data())
def test_localization_commutes_with_affine_maps(r, data):
    lead = data.draw(leader_sets(r))
    a, b = data.draw(affine_maps(r.shape[1]))
    omega = stress_matrix(r, power_centric_edges(len(r), lead))
    w = follower_map(omega, lead)
    p = r @ a.T + b
    fol = [i for i in range(len(r)) if i not in lead]
    np.testing.assert_allclose(w @ p[list(lead)], p[fol], atol=1e-8)


@given(configurations(), st.data())
def test_stress_of_r_is_stress_of_its_images(r, data):
    lead = data.draw(leader_sets(r))
    a, b = data.draw(affine_maps(r.shape[1]))
    omega = stress_matrix(r, power_centric_edges(len(r), lead))
    np.testing.assert_allclose(omega @ pbar(r @ a.T + b), 0, atol=1e-8)


@given(configurations(), st.data())
def test_exact_leaders_give_barycentric_coordinates(r, data):
    n, d = r.shape
    lead = data.draw(leader_sets(r, exact=True))
    fol = [i for i in range(n) if i not in lead]
    bary = np.linalg.solve(pbar(r[list(lead)]).T, pbar(r[fol]).T).T
    complete = list(itertools.combinations(range(n), 2))
    for omega in (stress_matrix(r, power_centric_edges(n, lead)), stress_matrix(r, complete, kind="undirected")):
        np.testing.assert_allclose(follower_map(omega, lead), bary, atol=1e-7)


def test_directed_follower_without_spanning_neighbours():
    r = np.array([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1]], float)
    with pytest.raises(FormationError, match="agent 3: its in-neighbours \\[0, 1, 2\\] do not affinely span"):
        stress_matrix(r, [(0, 3), (1, 3), (2, 3), (0, 4), (1, 4), (3, 4)])


def test_follower_map_refuses_singular_and_negative_det():
    # followers 2, 3 listen only to each other: Omega_FF singular
    omega = np.zeros((4, 4))
    omega[2, 2], omega[2, 3] = 1, -1
    omega[3, 3], omega[3, 2] = 1, -1
    with pytest.raises(FormationError, match="singular"):
        follower_map(omega, [0, 1])
    neg = np.eye(4)
    neg[3, 3] = -1
    with pytest.raises(FormationError, match="det\\(Omega_FF\\) = -1 <= 0"):
        follower_map(neg, [0])
    with pytest.raises(FormationError, match="follower 3 has no in-neighbours"):
        follower_map(np.diag([0, 1, 1, 0.0]), [0])


def test_general_directed_topology_reports_margin():
    # followers also listen to followers: still a valid stress, margin reported by stability_margin
    r = np.array([[0, 0], [2, 0], [0, 2], [1, 1], [0.5, 0.5]], float)
    edges = [(0, 3), (1, 3), (2, 3), (0, 4), (1, 4), (3, 4)]
    omega = stress_matrix(r, edges)
    w = follower_map(omega, [0, 1, 2])
    np.testing.assert_allclose(w @ r[:3], r[3:], atol=1e-12)
    assert stability_margin(omega[3:, 3:]) > 0


@pytest.mark.parametrize(
    "edges, match",
    [
        ([(0, 0)], "self-loop"),
        ([(0, 9)], "out of range"),
        ([(0, 1), (0, 1)], "listed twice"),
        ([(0, 1, 2)], "not a pair"),
        ([], "empty"),
    ],
)
def test_bad_edges(zhao, edges, match):
    r, _ = zhao
    with pytest.raises(FormationError, match=match):
        stress_matrix(r, edges)


def test_bad_kind_and_leaders(zhao):
    r, edges = zhao
    with pytest.raises(FormationError, match="kind"):
        stress_matrix(r, edges, kind="weird")
    omega = stress_matrix(r, edges, kind="undirected")
    with pytest.raises(FormationError, match="leaders\\[1\\] = 7 is out of range"):
        follower_map(omega, [0, 7])
    with pytest.raises(FormationError, match="appears more than once"):
        follower_map(omega, [0, 0, 1])
    with pytest.raises(FormationError, match="square"):
        follower_map(np.zeros((3, 4)), [0])


@given(st.integers(0, 2**31 - 1), st.integers(1, 4), st.integers(1, 9))
def test_the_unrolled_spd_solve_and_least_squares_match_lapack(seed, c, extra):
    import jax
    import jax.numpy as jnp

    from rhf_opt.geometry._linalg import least_squares, spd_solve

    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, c + extra, c))  # a batch of tall, full-column-rank matrices
    b = rng.normal(size=(3, c + extra, 2))
    g = np.swapaxes(a, 1, 2) @ a
    # jitted: one compilation per example's shapes, not one per operation of the unrolled solve
    np.testing.assert_allclose(
        jax.jit(spd_solve)(jnp.asarray(g), jnp.asarray(b[:, :c])), np.linalg.solve(g, b[:, :c]), rtol=1e-8, atol=1e-10
    )
    np.testing.assert_allclose(
        jax.jit(least_squares)(jnp.asarray(a), jnp.asarray(b)), np.linalg.pinv(a) @ b, rtol=1e-8, atol=1e-10
    )
