import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rhf_opt import Formation, FormationError, named_shape, viable_role_permutations


def test_create_and_localize():
    r = named_shape("pentagon")
    f = Formation.create(r, [0, 1, 4])
    assert f.followers == (2, 3)
    a, b = np.array([[2, 0], [0.5, 0]]), np.array([1.0, -2.0])  # singular: the line of Exp. 4
    p = r @ a.T + b
    np.testing.assert_allclose(f.localize(p[list(f.leaders)]), p, atol=1e-12)


def test_formation_is_a_pytree_under_jit():
    f = Formation.create(named_shape("hexagon"), [0, 1, 2])
    leaves, treedef = jax.tree_util.tree_flatten(f)
    assert len(leaves) == 3
    pl = jnp.asarray(f.agent_nominal[list(f.leaders)])
    out = jax.jit(lambda form, x: form.localize(x))(f, pl)
    np.testing.assert_allclose(out, f.agent_nominal, atol=1e-12)


def test_reorganize_switch_and_permutation():
    r = named_shape("pentagon")
    f = Formation.create(r, [0, 1, 2])
    perm = viable_role_permutations(r)[3]
    g = f.reorganize(leaders=[2, 3, 4], permutation=perm)
    assert g.leaders == (2, 3, 4) and g.permutation == perm
    assert g.edges == tuple((j, i) for i in (0, 1) for j in (2, 3, 4))
    with pytest.raises(FormationError, match="not a symmetry"):
        f.reorganize(permutation=(1, 0, 2, 3, 4))


def test_reorganize_by_score_picks_front():
    r = named_shape("pentagon")
    f = Formation.create(r, [2, 3, 4])
    g = f.reorganize(score=r[:, 0])  # +x is forward
    assert 0 in g.leaders and set(g.leaders) == {0, 1, 4}


def test_reorganize_after_leader_loss():
    r = named_shape("pentagon")
    f = Formation.create(r, [0, 1, 2])
    g = f.reorganize(lost=1)
    assert g.n == 4 and g.agent_ids == (0, 2, 3, 4)
    assert len(g.leaders) == 3 and {0, 1} <= set(g.leaders)  # survivors 0 and 2 (now 0, 1) keep leading
    pl = g.agent_nominal[list(g.leaders)]
    np.testing.assert_allclose(g.localize(pl), g.agent_nominal, atol=1e-12)
    h = g.reorganize(lost=0)
    assert h.agent_ids == (2, 3, 4) and h.leaders == (0, 1, 2) and h.follower_map.shape == (0, 3)
    with pytest.raises(FormationError, match="after losing agent 2 the 2 survivors"):
        h.reorganize(lost=0)
    with pytest.raises(FormationError, match="must land"):
        Formation.create(named_shape("triangle"), [0, 1, 2]).reorganize(lost=0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(nominal=[[0, 0], [1, 1], [2, 2]], leaders=[0, 1, 2]), "do not affinely span"),
        (dict(nominal=named_shape("pentagon"), leaders=[0, 1]), "at least 3 leaders"),
        (dict(nominal=named_shape("pentagon"), leaders=[0, 1, 9]), "out of range"),
        (dict(nominal=named_shape("pentagon"), leaders=[0, 1, 1]), "more than once"),
        (dict(nominal=named_shape("pentagon"), leaders=[0, 1, 2], permutation=[0, 1, 2]), "3 entries"),
        (dict(nominal=[[0, 0], [1, 0], [2, 0], [0, 1]], leaders=[0, 1, 2]), "collinear"),
        (dict(nominal=[[0, 0], [1, np.nan], [2, 0], [0, 1]], leaders=[0, 1, 2]), "agent 1"),
    ],
)
def test_create_errors(kwargs, match):
    with pytest.raises(FormationError, match=match):
        Formation.create(**kwargs)
