"""The rollout's loop streamed: a measure of every sample accumulated inside the loop instead of a
stored trajectory (memory O(n d B) instead of O(T n d B)), with a chunked backward pass."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.custom_derivatives import CustomVJPPrimal, SymbolicZero

from ..mission._scene import AgentParams, Config
from ..plan._references import References
from ._loop import Carry, Events, checkpointed, events_on_the_grid, initial_carry, loop_step, pack_inputs


class Sample(NamedTuple):
    """Sample j of one rollout as a streamed measure sees it (one item: no batch axis)."""

    j: jax.Array  # () int: the sample's index on the grid
    p: jax.Array  # (n, d) positions
    v: jax.Array  # (n, d) velocities
    a: jax.Array  # (n, d) net accelerations over the next step (the last sample repeats the one before)
    err: jax.Array  # (n,) formation errors (the last sample repeats the one before)
    dp: jax.Array  # (n, d) p_{j+1} - p_j (0 at the last sample)
    aux: object  # the measure's own inputs at sample j (a pytree of arrays)
    const: object  # the measure's per-item inputs (a pytree of arrays; the same at every sample)


#: Steps per chunk of the streamed loop's backward pass (:func:`integrate_streamed`).
STREAM_CHUNK = 100
#: How a streamed measure's contributions accumulate over the samples.
REDUCERS = {"sum": (jnp.add, 0.0), "min": (jnp.minimum, jnp.inf), "max": (jnp.maximum, -jnp.inf)}


def integrate_streamed(
    cfg: Config,
    agent: AgentParams,
    refs: References,
    p0,
    measure,
    reducers: dict,
    aux,
    const=None,
    const_axes=None,
    disturbance=None,
    *,
    plan_axis: int | None = None,
    events: Events | None = None,
) -> dict:
    """The loop of :func:`integrate`, accumulating a measure of every sample instead of
    stacking the trajectory: memory O(n d B) instead of O(T n d B).

    Args:
        measure: ``measure(sample: Sample) -> dict`` of arrays, one item's contributions at one
            sample (vmapped over the batch here).
        reducers: how a contribution accumulates over the T samples, by name: ``"min"`` or
            ``"max"``; any other contribution is summed (see :data:`REDUCERS`).
        aux: a pytree of per-sample arrays (T, ...), with a leading batch axis if
            ``plan_axis`` is 0, handed to ``measure`` as ``sample.aux`` (at the sample's index).
        const: a pytree of per-item arrays (``sample.const``); ``const_axes`` says which carry a
            leading batch axis (0) and which are shared (None), as ``jax.vmap``'s ``in_axes``.

    Returns:
        Each contribution reduced over the samples, batch-last (..., B) when batched.

    The forward pass measures each sample inside the loop's step. The backward pass
    (a custom VJP) recomputes the loop in chunks of :data:`STREAM_CHUNK` steps instead: a
    chunk's states are stacked by an inner scan, measured in one vectorized pass and reduced,
    and each chunk is recomputed when differentiated, so the gradient's memory stays
    O(STREAM_CHUNK n d B) and the measure's backward runs as a few large operations per chunk
    rather than many small ones per step (2-3x faster on CPU; the step-wise forward is 2x faster
    than the chunked one). Both give the same sums up to rounding.
    """
    run = _Streamed(cfg, measure, tuple(sorted(reducers.items())), const_axes, plan_axis == 0)
    return _streamed(run, (agent, refs, p0, aux, const, disturbance, events))


class _Streamed(NamedTuple):
    """The static part of a streamed loop (hashable: the custom VJP's non-differentiable argument)."""

    cfg: Config
    measure: object
    reducers: tuple
    const_axes: object
    plan_batched: bool

    def __call__(self, args, chunked: bool, keep: tuple | None = None) -> dict:
        """The reduced contributions (only those named in ``keep``, when given)."""
        cfg, reducers, plan_batched = self.cfg, dict(self.reducers), self.plan_batched
        agent, refs, p0, aux, const, disturbance, events = args
        events = events_on_the_grid(events)
        slab = pack_inputs(cfg, agent, refs, plan_batched=plan_batched, state_batched=p0.ndim == 3, events=events)
        step = functools.partial(loop_step, cfg, refs.wn.shape[-1], events is not None, agent)
        aux_t = jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, 0, 1) if plan_batched else x, aux)  # time first
        index = jnp.arange(cfg.steps + 1)
        measure = self.measure if keep is None else (lambda s: {k: v for k, v in self.measure(s).items() if k in keep})
        if p0.ndim == 3:
            axes = Sample(None, -1, -1, -1, -1, -1, 0 if plan_batched else None, self.const_axes)
            measure = jax.vmap(measure, in_axes=(axes,), out_axes=-1)
        kinds = lambda c: {k: REDUCERS[reducers.get(k, "sum")] for k in c}  # noqa: E731

        def reduce(acc, c):
            return {k: op(acc[k], c[k]) for k, (op, _) in kinds(c).items()}

        at = lambda tree, s: jax.tree_util.tree_map(lambda x: x[s], tree)  # noqa: E731
        carry0 = initial_carry(p0, events is not None)
        shapes = jax.eval_shape(lambda: measure(Sample(index[0], p0, p0, p0, p0[:, 0], p0, at(aux_t, 0), const)))
        acc0 = {k: jnp.full(shapes[k].shape, identity, shapes[k].dtype) for k, (_, identity) in kinds(shapes).items()}
        # every step but the last runs in the loop; the last runs after it, since its
        # acceleration and error are also the final sample's
        dist = None if disturbance is None else disturbance[:-1]
        loop = _chunked_loop if chunked else _stepwise_loop
        carry, acc = loop(
            cfg,
            step,
            measure,
            kinds,
            reduce,
            const,
            carry0,
            acc0,
            (slab[:-2], dist, at(aux_t, slice(0, -2)), index[:-2]),
        )
        last, _, _, err, a = step(carry, slab[-2], None if disturbance is None else disturbance[-1])
        for sample in (
            Sample(index[-2], carry.p, carry.v, a, err, last.p - carry.p, at(aux_t, -2), const),
            Sample(index[-1], last.p, last.v, a, err, jnp.zeros_like(last.p), at(aux_t, -1), const),
        ):
            acc = reduce(acc, measure(sample))
        return acc


def _stepwise_loop(cfg, step, measure, kinds, reduce, const, carry0, acc0, xs):
    """Each step measures its sample; the sums accumulate outside the checkpointed step."""

    def advance(carry: Carry, row, dist, aux_j, j):
        new, p1, _, err, a = step(carry, row, dist)
        return new, measure(Sample(j, carry.p, carry.v, a, err, p1 - carry.p, aux_j, const))

    advance = checkpointed(advance)

    def body(state, x):
        carry, acc = state
        carry, c = advance(carry, *x)
        return (carry, reduce(acc, c)), None

    return jax.lax.scan(body, (carry0, acc0), xs)[0]


def _chunked_loop(cfg, step, measure, kinds, reduce, const, carry0, acc0, xs):
    """Chunks of STREAM_CHUNK steps: an inner scan stacks the chunk's states, one vectorized
    pass measures them; each chunk is checkpointed (recomputed in the backward pass)."""
    looped = xs[3].shape[0]
    size = max(1, min(STREAM_CHUNK, looped))
    chunks = -(-looped // size)

    def chunked(x):  # (looped, ...) -> (chunks, size, ...), the padding repeating the last row
        pad = chunks * size - looped
        x = jnp.concatenate([x, jnp.repeat(x[-1:], pad, 0)]) if pad else x
        return x.reshape((chunks, size) + x.shape[1:])

    over_chunk = jax.vmap(measure, in_axes=(Sample(0, 0, 0, 0, 0, 0, 0, None),))
    totals = {jnp.add: jnp.sum, jnp.minimum: jnp.min, jnp.maximum: jnp.max}

    def inner(carry: Carry, x):
        row, dist, j = x
        new, p1, _, err, a = step(carry, row, dist)
        new = jax.tree_util.tree_map(lambda n, o: jnp.where(j < looped, n, o), new, carry)  # padding: frozen
        return new, (carry.p, carry.v, a, err, p1 - carry.p)

    def chunk(carry: Carry, x):
        rows, dist, aux_c, j = x
        carry, (p, v, a, err, dp) = jax.lax.scan(checkpointed(inner), carry, (rows, dist, j))
        c = over_chunk(Sample(j, p, v, a, err, dp, aux_c, const))
        valid = j < looped
        return carry, {
            k: totals[op](jnp.where(valid.reshape(valid.shape + (1,) * (c[k].ndim - 1)), c[k], identity), axis=0)
            for k, (op, identity) in kinds(c).items()
        }

    chunk = checkpointed(chunk)

    def body(state, x):
        carry, acc = state
        carry, c = chunk(carry, x)
        return (carry, reduce(acc, c)), None

    rows, dist, aux, _ = xs
    xs = (
        chunked(rows),
        None if dist is None else chunked(dist),
        jax.tree_util.tree_map(chunked, aux),
        jnp.arange(chunks * size).reshape(chunks, size),
    )
    return jax.lax.scan(body, (carry0, acc0), xs)[0]


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _streamed(run: _Streamed, args):
    return run(args, chunked=False)


def _streamed_fwd(run: _Streamed, args):
    args = jax.tree_util.tree_map(lambda x: x.value, args, is_leaf=lambda x: isinstance(x, CustomVJPPrimal))
    return run(args, chunked=False), args


def _streamed_bwd(run: _Streamed, args, cotangent):
    # recompute only the contributions that are differentiated (a batch's summary numbers ride
    # along in the forward pass but have no cotangent: measured 20-30% of the gradient's time)
    live = {k: c for k, c in cotangent.items() if not isinstance(c, SymbolicZero)}

    def needed(a):
        return run(a, chunked=True, keep=tuple(live))

    return jax.vjp(needed, args)[1](live)


_streamed.defvjp(_streamed_fwd, _streamed_bwd, symbolic_zeros=True)
