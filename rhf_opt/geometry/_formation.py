"""The immutable ``Formation`` value: slots, roles, topology, stress, follower map.

Conventions: ``nominal`` (n, d) holds the *slots* of the shape; agent i holds slot
``permutation[i]``, so the agents' own nominal configuration is ``nominal[permutation]``. Leaders
are agents. The stress and the follower map are over agents. After an agent is lost the agents
are renumbered 0..n-2 and ``agent_ids`` keeps their original numbers.

A Formation is a JAX pytree: the arrays (``nominal``, ``stress``, ``follower_map``) are leaves,
the discrete structure (leaders, permutation, edges, ids, kind) is static metadata.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import FormationError
from . import _checks
from ._affine import MAX_FOLLOWER_GAIN, affine_rank, fit_affine
from ._stress import localization_map, stress_on_edges
from ._topology import SYMMETRY_RTOL, best_leader_set, greedy_leaders


@dataclasses.dataclass(frozen=True, eq=False)
class Formation:
    """A formation at one instant of its hierarchy. Build it with :meth:`Formation.create`."""

    nominal: np.ndarray  # (n, d) slot coordinates
    stress: np.ndarray  # (n, n) over agents
    follower_map: np.ndarray  # (n_f, n_l): p_F = follower_map @ p_L
    leaders: tuple[int, ...] = dataclasses.field(metadata=dict(static=True))
    permutation: tuple[int, ...] = dataclasses.field(metadata=dict(static=True))
    edges: tuple[tuple[int, int], ...] = dataclasses.field(metadata=dict(static=True))
    agent_ids: tuple[int, ...] = dataclasses.field(metadata=dict(static=True))
    kind: str = dataclasses.field(default="directed", metadata=dict(static=True))

    @classmethod
    def create(
        cls,
        nominal,
        leaders,
        permutation=None,
        edges=None,
        kind: str = "directed",
        agent_ids=None,
    ) -> Formation:
        """Validate and build a formation.

        Args:
            nominal: (n, d) slots; they must affinely span R^d.
            leaders: agent indices (at least d+1) whose slots affinely span R^d; stored sorted.
            permutation: slot of each agent (default identity).
            edges: topology (default the power-centric one, ``(leader, follower)`` pairs).
            kind: ``"directed"`` or ``"undirected"`` stress (see :func:`rhf_opt.stress_matrix`).
            agent_ids: original agent numbers (default ``range(n)``).
        """
        r = _checks.points(nominal, "nominal")
        n, d = r.shape
        if n < d + 1:
            raise FormationError(f"nominal: {n} slots cannot affinely span R^{d} (need at least {d + 1})")
        perm = tuple(range(n)) if permutation is None else _checks.permutation(permutation, n)
        lead = tuple(sorted(_checks.indices(leaders, n, "leaders")))
        agents_r = r[list(perm)]
        if len(lead) < d + 1:
            raise FormationError(f"leaders {list(lead)}: a formation in R^{d} needs at least {d + 1} leaders")
        if affine_rank(agents_r[list(lead)]) < d + 1:
            raise FormationError(
                f"leaders {list(lead)}: their slots {[perm[i] for i in lead]} do not affinely span "
                f"R^{d} (collinear{' or coplanar' if d == 3 else ''}), so followers cannot be localized"
            )
        ids = tuple(range(n)) if agent_ids is None else tuple(int(i) for i in agent_ids)
        if len(ids) != n:
            raise FormationError(f"agent_ids: has {len(ids)} entries for {n} agents")
        if kind not in ("directed", "undirected"):
            raise FormationError(f"kind = {kind!r}: expected 'directed' or 'undirected'")
        lead_set = set(lead)
        e = (
            tuple((j, i) for i in range(n) if i not in lead_set for j in lead)
            if edges is None
            else _checks.edge_list(edges, n, directed=kind == "directed")
        )
        # With every agent leading there is nothing to localize: the stress is zero.
        omega = stress_on_edges(agents_r, e, kind) if e else np.zeros((n, n))
        fmap = localization_map(omega, lead)
        gain = float(np.linalg.norm(fmap, 2)) if fmap.size else 0.0
        if gain > MAX_FOLLOWER_GAIN:
            raise FormationError(
                f"leaders {list(lead)}: their slots are nearly degenerate: the follower map's gain is {gain:.3g} "
                f"(> {MAX_FOLLOWER_GAIN:g}), so 1 mm of leader error moves a follower by up to {gain / 1e3:.3g} m; "
                "choose leaders that span the shape"
            )
        return cls(r, omega, fmap, lead, perm, e, ids, kind)

    @property
    def n(self) -> int:
        return len(self.permutation)

    @property
    def d(self) -> int:
        return self.nominal.shape[1]

    @property
    def followers(self) -> tuple[int, ...]:
        lead = set(self.leaders)
        return tuple(i for i in range(self.n) if i not in lead)

    @property
    def agent_nominal(self) -> np.ndarray:
        """(n, d) nominal position of each agent, ``nominal[permutation]``."""
        return self.nominal[list(self.permutation)]

    def localize(self, leader_positions):
        """All agents' positions (n, d) from the leaders' (n_l, d), followers by the stress.

        Works on NumPy arrays and, unchanged, on JAX arrays under ``jit``/``vmap``.
        """
        xp = jnp if isinstance(leader_positions, jax.Array) or isinstance(self.follower_map, jax.Array) else np
        pl = xp.asarray(leader_positions)
        if pl.shape != (len(self.leaders), self.d):
            raise FormationError(f"leader_positions: expected shape ({len(self.leaders)}, {self.d}), got {pl.shape}")
        stacked = xp.concatenate([pl, self.follower_map @ pl])
        order = np.argsort(np.array(self.leaders + self.followers))
        return stacked[order]

    def reorganize(self, leaders=None, permutation=None, lost=None, score=None) -> Formation:
        """The formation after a hierarchical reorganization (topology reset to power-centric).

        Args:
            leaders: the new leader agents; if omitted they are chosen by ``score``.
            permutation: the new role assignment; it must be an affine relabelling of the current
                one (a symmetry of the shape), else agents would have to jump.
            lost: an agent that is removed (leader failure). Its slot goes with it, survivors are
                renumbered in order; ``leaders``, ``permutation`` and ``score`` then refer to the
                survivors' new numbers.
            score: (n,) per-agent score for :func:`rhf_opt.best_leader_set`, used when
                ``leaders`` is omitted. Without it the current leaders are kept when they are
                still viable, else the survivors that keep most of them are preferred.
        """
        r, perm, ids, n_l = self.nominal, self.permutation, self.agent_ids, len(self.leaders)
        old_leaders = set(self.leaders)
        if lost is not None:
            gone_all = _checks.indices(lost, self.n, "lost")
            if len(gone_all) != 1:
                raise FormationError(
                    f"lost = {list(gone_all)}: reorganize after one loss at a time "
                    "(call reorganize again for the next agent)"
                )
            (gone,) = gone_all
            keep = [i for i in range(self.n) if i != gone]
            slots = [perm[i] for i in keep]
            slot_index = {s: k for k, s in enumerate(sorted(slots))}
            r = r[sorted(slots)]
            perm = tuple(slot_index[s] for s in slots)
            ids = tuple(ids[i] for i in keep)
            old_leaders = {k for k, i in enumerate(keep) if i in old_leaders}
            d = r.shape[1]
            if len(keep) < d + 1 or affine_rank(r) < d + 1:
                raise FormationError(
                    f"after losing agent {self.agent_ids[gone]} the {len(keep)} survivors do not "
                    f"affinely span R^{d}: no viable leader set remains, the formation must land"
                )
            n_l = max(d + 1, min(n_l, len(keep)))
        n = len(perm)
        if permutation is not None:
            new_perm = _checks.permutation(permutation, n)
            scale = float(np.max(np.linalg.norm(r - r.mean(axis=0), axis=1)))
            _, _, misfit = fit_affine(r[list(perm)], r[list(new_perm)])
            if misfit > SYMMETRY_RTOL * 10 * scale:
                raise FormationError(
                    f"permutation {list(new_perm)} is not a symmetry of the shape relative to "
                    f"{list(perm)} (misfit {misfit:.3g}); see viable_role_permutations()"
                )
            perm = new_perm
        if leaders is None:
            if score is None:
                score = np.array([1.0 if i in old_leaders else 0.0 for i in range(n)])  # ties: lower index
            leaders = (
                greedy_leaders(r[list(perm)], n_l, np.asarray(score, dtype=np.float64))
                if isinstance(score, np.ndarray) and score.shape == (n,) and np.all(np.isfinite(score))
                else best_leader_set(r[list(perm)], n_l, score)  # validates and explains
            )
        return Formation.create(r, leaders, perm, None, self.kind, ids)


jax.tree_util.register_dataclass(
    Formation,
    data_fields=["nominal", "stress", "follower_map"],
    meta_fields=["leaders", "permutation", "edges", "agent_ids", "kind"],
)
