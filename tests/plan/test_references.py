import jax.numpy as jnp
import numpy as np

from rhf_opt import Formation, viable_role_permutations
from rhf_opt.plan import initial_plan
from rhf_opt.plan._references import role_maps
from rhf_opt.simulation import rollout


def test_role_maps_match_numpy_formation(small_mission):
    m = small_mission
    perms = viable_role_permutations(m.nominal)
    leaders = np.array([[0, 1, 2], [1, 3, 4]])
    perm = np.array([perms[0], perms[3]])
    wn, mask = role_maps(jnp.asarray(m.nominal), jnp.asarray(leaders), jnp.asarray(perm))
    for k in range(2):
        f = Formation.create(m.nominal, leaders[k].tolist(), perm[k].tolist())
        np.testing.assert_allclose(np.asarray(wn[k])[list(f.followers)], f.follower_map, atol=1e-12)
        np.testing.assert_allclose(np.asarray(wn[k])[list(f.leaders)], np.eye(3), atol=1e-12)


def test_relabelling_keeps_references_continuous(small_mission):
    m = small_mission
    perms = viable_role_permutations(m.nominal)
    plan = initial_plan(m, perms=[perms[0], perms[3], perms[7]], leaders=[[0, 1, 2], [1, 2, 3], [0, 3, 4]])
    traj = rollout(m, plan)
    # a relabelling without re-expression would move references by a slot spacing (1.2 m) in one
    # step; the blended transition moves them by at most a few centimetres per step
    steps = np.linalg.norm(np.diff(np.asarray(traj.references), axis=0), axis=-1)
    assert steps.max() < 0.3
    assert np.asarray(traj.slots)[-1].tolist() == list(perms[7])
