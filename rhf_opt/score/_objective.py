"""The objective phi(G, r, E) as a weighted sum of its terms (:data:`rhf_opt.score.TERMS`),
formed from a stored trajectory or streamed through the rollout's loop.

Both forms come from each term's one definition: its contributions at every sample, reduced over
the samples (the stored form: all samples at once; the streamed form: one sample per step of
:func:`rhf_opt.simulation.integrate_streamed`, so a batch never holds its (B, T, n, d)
trajectories), and then formed into the term.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import jax
import jax.numpy as jnp

from ..mission._mission import Mission
from ..plan._references import References
from ..simulation._rollout import batch_references, initial_positions
from ..simulation._streamed import REDUCERS, Sample, integrate_streamed
from ..simulation._trajectory import Trajectory
from ._context import Context
from ._terms import TERMS, arrival_weights, stride


def active_terms(weights: Mapping[str, float]) -> tuple[str, ...]:
    """The names of the terms with a nonzero weight (a static property of a mission)."""
    return tuple(name for name, w in weights.items() if w != 0)


@dataclasses.dataclass(frozen=True)
class Objective:
    """The weighted terms of a mission: ``names`` (static) and one traced weight per name, so
    missions that differ only in the weights' values share one compilation."""

    names: tuple[str, ...]
    weights: tuple[jax.Array, ...]

    def total(self, terms: Mapping[str, jax.Array]) -> jax.Array:
        """sum_k w_k term_k of the named terms."""
        return sum(w * terms[name] for name, w in zip(self.names, self.weights))


jax.tree_util.register_dataclass(Objective, data_fields=["weights"], meta_fields=["names"])


def objective(mission: Mission, dtype=None) -> Objective:
    """The mission's :class:`Objective` (its terms of nonzero weight)."""
    dtype = dtype or jnp.result_type(float)
    names = active_terms(mission.weights)
    return Objective(names, tuple(jnp.asarray(mission.weights[k], dtype) for k in names))


def total(weights: Mapping[str, float], terms: Mapping[str, jax.Array]):
    """sum_k w_k term_k over the given terms."""
    return sum(weights[name] * value for name, value in terms.items())


def _inputs(names) -> set[str]:
    return {key for name in names for key in TERMS[name].inputs}


def sample_inputs(ctx: Context, names: tuple[str, ...], plan, refs: References) -> dict:
    """The per-sample arrays (T, ...) that the named terms read (``Sample.aux``; one item)."""
    wanted, aux = _inputs(names), {}
    if "lead" in wanted:
        aux["lead"] = refs.weights @ refs.masks
    if "heading" in wanted:
        aux["heading"] = refs.heading
    if "v_ref" in wanted:
        aux["v_ref"] = refs.v_ref
    if "arrival" in wanted:
        aux["arrival"] = arrival_weights(ctx.cfg, plan)
    return aux


def _reduce(name: str, key: str, x, axis=None):
    how = TERMS[name].reduce.get(key, "sum")
    return {"sum": jnp.sum, "min": jnp.min, "max": jnp.max}[how](x, axis=axis)


def _counts(ctx: Context, names) -> dict[str, int]:
    samples = ctx.cfg.steps + 1
    return {name: len(range(0, samples, stride(ctx.cfg))) if TERMS[name].strided else samples for name in names}


def terms_from_sums(ctx: Context, names: tuple[str, ...], plan, sums: Mapping[str, jax.Array]) -> dict:
    """The named terms of one item from its contributions reduced over the samples."""
    counts = _counts(ctx, names)
    return {name: TERMS[name].form(ctx, plan, sums, counts[name]) for name in names}


def terms_of(ctx: Context, names: tuple[str, ...], plan, traj: Trajectory) -> dict:
    """The named terms (a dict of scalars) of a stored trajectory; pure and traceable."""
    t = traj.positions.shape[0]
    aux = {"lead": traj.leader_mask, "heading": traj.heading, "v_ref": traj.reference_velocities}
    if "arrival" in _inputs(names):
        aux["arrival"] = arrival_weights(ctx.cfg, plan)
    dp = jnp.concatenate([traj.positions[1:] - traj.positions[:-1], jnp.zeros_like(traj.positions[:1])])
    every = Sample(
        jnp.arange(t), traj.positions, traj.velocities, traj.accelerations, traj.formation_error, dp, aux, {}
    )
    sums = {}
    for name in names:
        term = TERMS[name]
        if term.sample is None:
            continue
        s = jax.tree_util.tree_map(lambda x: x[:: stride(ctx.cfg)], every) if term.strided else every
        sums.update({k: _reduce(name, k, v, 0) for k, v in term.sample(ctx, s).items()})
    return terms_from_sums(ctx, names, plan, sums)


def objective_terms(ctx: Context, weights: Mapping[str, float], plan, traj: Trajectory) -> dict:
    """Every term with a nonzero weight (a dict of scalars) of a stored trajectory."""
    return terms_of(ctx, active_terms(weights), plan, traj)


def sample_sums(ctx: Context, names: tuple[str, ...], s: Sample) -> dict:
    """One sample's contributions to the named terms (a streamed sample of one item); strided
    terms contribute on their samples only."""
    out = {}
    for name in names:
        term = TERMS[name]
        if term.sample is None:
            continue
        out.update(_strided(ctx, term, s) if term.strided else term.sample(ctx, s))
    return out


def _strided(ctx: Context, term, s: Sample) -> dict:
    """A strided term's contributions at a streamed sample: zeros off its samples."""
    shapes = jax.eval_shape(lambda: term.sample(ctx, s))
    zeros = {k: jnp.zeros(v.shape, v.dtype) for k, v in shapes.items()}
    return jax.lax.cond(s.j % stride(ctx.cfg) == 0, lambda: term.sample(ctx, s), lambda: zeros)


def reducers_of(names: tuple[str, ...]) -> dict[str, str]:
    """How each streamed contribution of the named terms accumulates (see ``REDUCERS``)."""
    return {k: how for name in names for k, how in TERMS[name].reduce.items() if how in REDUCERS}


def streamed_sums(
    ctx: Context,
    names: tuple[str, ...],
    plan,
    *,
    plan_axis: int | None,
    extra=None,
    reducers=None,
    const=None,
    const_axes=None,
    smoothing=None,
    initial_error=None,
    disturbance=None,
    events=None,
    batch: int | None = None,
) -> dict:
    """Roll a batch out and reduce, per item, the contributions of the named terms
    (:func:`sample_sums`) plus ``extra(sample)``'s (reduced as ``reducers`` says), without storing
    a trajectory. Arguments as :func:`rhf_opt.simulation.run_rollout_batch`; ``const`` (a dict,
    given to every sample as ``sample.const``) may hold ``"environment"``. Returns item-major
    arrays (B, ...)."""
    cfg = ctx.cfg
    refs = batch_references(cfg, ctx.scene, plan, plan_axis=plan_axis, smoothing=smoothing)
    inputs = sample_inputs if plan_axis is None else jax.vmap(sample_inputs, in_axes=(None, None, plan_axis, plan_axis))
    aux = inputs(ctx, names, plan, refs)
    p0 = initial_positions(refs, plan_axis=plan_axis, initial_error=initial_error, batch=batch)
    p0 = jnp.moveaxis(p0, 0, -1)  # batch-last

    def measure(s):
        return {**sample_sums(ctx, names, s), **({} if extra is None else extra(s))}

    dist = None if disturbance is None else jnp.moveaxis(disturbance, 0, -1)
    kinds = {**reducers_of(names), **(reducers or {})}
    sums = integrate_streamed(
        cfg,
        ctx.scene.agent,
        refs,
        p0,
        measure,
        kinds,
        aux,
        const or {},
        const_axes,
        dist,
        plan_axis=plan_axis,
        events=events,
    )
    return jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, -1, 0), sums)
