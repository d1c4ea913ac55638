"""Jit-compiled formation rollouts (``lax.scan``) with hard or smoothed reorganizations.

The agent model is :mod:`rhf_opt.dynamics`: double integrators with smooth speed and
acceleration limits; leaders track their references (:mod:`rhf_opt.references`) with PD
feedback plus the reference's feed-forward acceleration; followers run the double-integrator
follower law (Zhao 2018 eq. 25) on the current power-centric topology, from the leaders'
*simulated* states: with the normalized directed stress (weights summing to one)

    a_i = kp (sum_j w_ij p_j - p_i) + kv (sum_j w_ij v_j - v_i) + sum_j w_ij a_j.

At a switch time the leader set, roles and topology change; the maneuver is re-expressed
(maneuver.relabel_transforms) so that no reference jumps. With ``switch_smoothing = tau`` the
role arrays (follower weights, leader selection, leader mask) blend through logistic weights of
width tau seconds, so gradients reach the switch times; ``None`` gives hard switches (used for
every reported result).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import CustomVJPPrimal, SymbolicZero

from . import dynamics, loop_step
from .errors import MissionError
from .materialize import materialize
from .mission import Mission
from .plan import Plan, validate_plan
from .references import Prepared, prepare
from .scene import AgentParams, Config, Scene, as_device_plan, config, scene
from .trajectory import Trajectory


class Carry(NamedTuple):
    """The scan's state (batch-last, as the states)."""

    p: jax.Array  # (n, d[, B]) positions
    v: jax.Array  # (n, d[, B]) velocities
    # the communication state (None without failures or dropouts to model):
    held: jax.Array | None  # (n, 3d[, B]) each agent's last broadcast [p, v, a_lead] (frozen once it failed)
    stale: jax.Array | None  # (n, 3d[, B]) the broadcasts last heard by every follower (before a dropout)
    age: jax.Array | None  # (1, 1[, B]) seconds since ``stale`` was heard, minus one step


class StepInputs(NamedTuple):
    """What the loop reads at one step (batch-last, or a trailing broadcast axis when only the
    states are batched): named views of one row of the packed (steps, n, F[, B]) slab of
    :func:`_inputs`. One slab, sliced once per step: as separate scanned arrays the gradient of
    the batched loop measured 7x slower (their cotangents are stacked one by one)."""

    drive: jax.Array  # (n, d[, B]) the leader law's reference terms (dynamics.reference_drive)
    wn: jax.Array  # (n, n_l[, B]) follower weights, blended by the segment weights
    select_t: jax.Array  # (n, n_l[, B]) transposed leader selection, blended the same way
    mask: jax.Array  # (n, 1[, B]) leader mask, blended the same way
    alive: jax.Array | None  # (n, 1[, B]) (None without events)
    listening: jax.Array | None  # (n, 1[, B])

    @classmethod
    def of(cls, row, d: int, n_l: int, with_events: bool) -> "StepInputs":
        """The named views of one slab row (n, F[, B])."""
        edges = np.cumsum([0, d, n_l, n_l, 1] + ([1, 1] if with_events else []))
        parts = [row[:, a:b] for a, b in zip(edges[:-1], edges[1:])]
        return cls(*parts, *([] if with_events else [None, None]))


def _last(x, batched: bool, state_batched: bool):
    """Move a leading batch axis to the end; broadcastable trailing axis when only the state is batched."""
    if batched:
        return jnp.moveaxis(x, 0, -1)
    return x[..., None] if state_batched else x


class Events(NamedTuple):
    """Per-step agent events (T-1, n[, B]): ``alive`` 0 once an agent has failed (it brakes to a
    hover and falls silent: what it last broadcast is held), ``listening`` 0 while a follower's
    link to its leaders is down (it dead-reckons what it last heard: the leaders' positions
    carried on at their last heard velocities)."""

    alive: jax.Array
    listening: jax.Array


def _inputs(cfg: Config, agent: AgentParams, prep: Prepared, plan_batched: bool, state_batched: bool,
            events: Events | None):
    """The loop's inputs at every grid sample packed as one (T, n, F[, B]) slab
    (:class:`StepInputs`): the leaders' reference drive, the role arrays blended by
    ``prep.weights``, the event masks ((T, n[, B]) each)."""
    w = prep.weights  # (T, K)
    # the small role table computed once, not for every element of the blend (see materialize)
    roles = materialize(jnp.concatenate([prep.wn, prep.select_t, prep.masks[..., None]], -1))  # (K, n, 2 n_l + 1)
    # a broadcast-and-sum: XLA:CPU runs this tiny contraction as an einsum 1.6x slower
    blended = jnp.sum(w[..., :, :, None, None] * jnp.expand_dims(roles, -4), axis=-3)  # (T, n, 2 n_l + 1)
    p_ref, v_ref, a_ref = (_last(x, plan_batched, state_batched) for x in (prep.p_ref, prep.v_ref, prep.a_ref))
    drive = dynamics.reference_drive(p_ref, v_ref, a_ref, agent.kp_leader, agent.kv_leader)
    columns = [drive, _last(blended, plan_batched, state_batched)]
    if events is not None:  # (T, n) for one rollout, (B, T, n) for a batch
        columns += [_last(e[..., None], e.ndim == 3, state_batched) for e in events]
    return jnp.concatenate(columns, axis=2)


def _step(cfg: Config, n_l: int, with_events: bool, g: AgentParams, carry: Carry, row, dist):
    """One step of the closed loop from one slab row: (next carry, next positions, next
    velocities, the formation error at the step's start (n[, B]), the net acceleration
    (n, d[, B]))."""
    d = cfg.d
    x = StepInputs.of(row, d, n_l, with_events)
    p, v = carry.p, carry.v
    if x.alive is None:  # the common case, with its hand-written derivative
        p1, v1, a, err = loop_step.step(cfg.dt, p, v, x.drive, x.wn, x.select_t, x.mask, dist, g)
        return Carry(p1, v1, carry.held, carry.stale, carry.age), p1, v1, err, a
    a_lead = dynamics.driven_command(p, v, x.drive, g.kp_leader, g.kv_leader, g.max_accel)
    broadcast = jnp.concatenate([p, v, a_lead], axis=1)
    target, comms = dynamics.hear(broadcast, carry.held, carry.stale, carry.age, x.wn, x.select_t,
                                  x.alive, x.listening[:, 0], cfg.dt)
    a_follow = dynamics.follower_command(p, v, target, g.kp_follower, g.kv_follower, g.max_accel)
    # the commands blended by the leader mask: exact for hard roles (0 or 1); a smoothed mask is
    # positive (if tiny) long before a switch, so a test mask > 0 would fly future leaders as leaders
    a = x.mask * a_lead + (1.0 - x.mask) * a_follow
    # formation error against the leaders' actual positions (not what a follower heard)
    err = dynamics.safe_norm(p - dynamics.leader_mix(x.wn, x.select_t, p), axis=1)[:, 0]
    a = jnp.where(x.alive > 0, a, dynamics.brake(v, g.kv_leader, g.max_accel))
    if dist is not None:
        a = a + dist
    p1, v1 = dynamics.plant_step(p, v, a, cfg.dt, g.max_speed, g.max_accel)
    return Carry(p1, v1, *comms), p1, v1, err, (v1 - v) / cfg.dt


def _initial_carry(p0, with_events: bool):
    """Agents at rest at p0; the communication state only where there are events to model."""
    zeros = jnp.zeros_like(p0)
    if not with_events:
        return Carry(p0, zeros, None, None, None)
    broadcast0 = jnp.concatenate([p0, zeros, zeros], axis=1)
    return Carry(p0, zeros, broadcast0, broadcast0, jnp.zeros_like(p0[:1, :1]))


# Recompute each step in the backward pass instead of stacking every intermediate: memory O(one
# step) and, for a batch, fewer, larger kernels per step (measured faster on CPU; one rollout,
# whose intermediates are small, keeps them: see integrate).
_checkpointed = functools.partial(jax.checkpoint, policy=jax.checkpoint_policies.nothing_saveable, prevent_cse=False)


def _events_on_the_grid(events: Events | None) -> Events | None:
    """Per-step events (T-1, n[, B]) at every grid sample (T, n[, B]): the last step's repeat."""
    if events is None:
        return None
    return Events(*(jnp.concatenate([e, e[..., -1:, :]], axis=-2) for e in events))


def integrate(cfg: Config, agent: AgentParams, prep: Prepared, p0, disturbance=None, plan_batched: bool = False,
              events: Events | None = None):
    """The closed loop of leaders and followers over the grid, batch-last.

    Each step uses the role arrays blended by ``prep.weights``: with hard switches (one-hot
    weights) exactly the active segment's roles; with smoothed switches a logistic blend of the
    neighbouring segments' follower weights, leader selections and leader masks, which is smooth
    in the switch times and costs no more than a hard step.

    Args:
        agent: the gains and limits (``Scene.agent``).
        prep: :func:`prepare` output, with a leading batch axis on every leaf if ``plan_batched``.
        p0: (n, d) or (n, d, B) initial positions (agents start at rest).
        disturbance: (steps, n, d[, B]) acceleration disturbance, or None.
        events: failures and communication dropouts (:class:`Events`), or None.

    Returns:
        At each of the T = steps + 1 grid samples: positions (T, n, d[, B]), velocities
        (T, n, d[, B]), the net acceleration over the next step (T, n, d[, B]) and the
        formation error |p_i - sum_l w_il p_l| (T, n[, B]) (the roles in force then, blended
        with smoothed switches; 0 for a leader); the last sample repeats the acceleration and
        error of the one before. Separate arrays: slices of one stacked output cost, in the
        gradient, a zero-padded copy of the whole stack per slice.
    """
    # the loop runs one step past the grid, so that it emits every sample itself: prepending the
    # initial state afterwards copied the whole trajectory, and its gradient again
    events = _events_on_the_grid(events)
    if disturbance is not None:
        disturbance = jnp.concatenate([disturbance, jnp.zeros_like(disturbance[:1])])
    slab = _inputs(cfg, agent, prep, plan_batched, p0.ndim == 3, events)
    step = functools.partial(_step, cfg, prep.wn.shape[-1], events is not None, agent)
    last = jnp.arange(cfg.steps + 1) == cfg.steps

    def body(state, x):
        carry, a_before, err_before = state
        row, dist, past = x
        new, _, _, err, a = step(carry, row, dist)
        # the step past the grid is not kept: its sample repeats the acceleration and error of
        # the one before (a select in the loop; fixing the output up afterwards cost a pass over
        # the whole trajectory in the gradient)
        a, err = jnp.where(past, a_before, a), jnp.where(past, err_before, err)
        return (new, a, err), (carry.p, carry.v, a, err)

    carry0 = _initial_carry(p0, events is not None)
    state0 = (carry0, jnp.zeros_like(p0), jnp.zeros_like(p0[:, 0]))
    # one rollout keeps its steps' intermediates for the gradient (the hand-written rule's
    # residuals: the compiled value and gradient's temporaries +10-17% at 5 and 50 agents; 4-15%
    # faster than recomputing each step); a batch recomputes them, its memory O(n d B) a step
    body = body if p0.ndim == 2 else _checkpointed(body)
    return jax.lax.scan(body, state0, (slab, disturbance, last))[1]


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


def integrate_streamed(cfg: Config, agent: AgentParams, prep: Prepared, p0, measure, reducers: dict, aux, const=None,
                       const_axes=None, disturbance=None, plan_batched: bool = False,
                       events: Events | None = None) -> dict:
    """The loop of :func:`integrate`, accumulating a measure of every sample instead of
    stacking the trajectory: memory O(n d B) instead of O(T n d B).

    Args:
        measure: ``measure(sample: Sample) -> dict`` of arrays, one item's contributions at one
            sample (vmapped over the batch here).
        reducers: how a contribution accumulates over the T samples, by name: ``"min"`` or
            ``"max"``; any other contribution is summed (see :data:`REDUCERS`).
        aux: a pytree of per-sample arrays (T, ...), with a leading batch axis if
            ``plan_batched``, handed to ``measure`` as ``sample.aux`` (at the sample's index).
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
    run = _Streamed(cfg, measure, tuple(sorted(reducers.items())), const_axes, plan_batched)
    return _streamed(run, (agent, prep, p0, aux, const, disturbance, events))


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
        agent, prep, p0, aux, const, disturbance, events = args
        events = _events_on_the_grid(events)
        slab = _inputs(cfg, agent, prep, plan_batched, p0.ndim == 3, events)
        step = functools.partial(_step, cfg, prep.wn.shape[-1], events is not None, agent)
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
        carry0 = _initial_carry(p0, events is not None)
        shapes = jax.eval_shape(lambda: measure(Sample(index[0], p0, p0, p0, p0[:, 0], p0, at(aux_t, 0), const)))
        acc0 = {k: jnp.full(shapes[k].shape, identity, shapes[k].dtype) for k, (_, identity) in kinds(shapes).items()}
        # every step but the last runs in the loop; the last runs after it, since its
        # acceleration and error are also the final sample's
        dist = None if disturbance is None else disturbance[:-1]
        loop = _chunked_loop if chunked else _stepwise_loop
        carry, acc = loop(cfg, step, measure, kinds, reduce, const, carry0, acc0,
                          (slab[:-2], dist, at(aux_t, slice(0, -2)), index[:-2]))
        last, _, _, err, a = step(carry, slab[-2], None if disturbance is None else disturbance[-1])
        for sample in (Sample(index[-2], carry.p, carry.v, a, err, last.p - carry.p, at(aux_t, -2), const),
                       Sample(index[-1], last.p, last.v, a, err, jnp.zeros_like(last.p), at(aux_t, -1), const)):
            acc = reduce(acc, measure(sample))
        return acc


def _stepwise_loop(cfg, step, measure, kinds, reduce, const, carry0, acc0, xs):
    """Each step measures its sample; the sums accumulate outside the checkpointed step."""

    def advance(carry: Carry, row, dist, aux_j, j):
        new, p1, _, err, a = step(carry, row, dist)
        return new, measure(Sample(j, carry.p, carry.v, a, err, p1 - carry.p, aux_j, const))

    advance = _checkpointed(advance)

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
        carry, (p, v, a, err, dp) = jax.lax.scan(_checkpointed(inner), carry, (rows, dist, j))
        c = over_chunk(Sample(j, p, v, a, err, dp, aux_c, const))
        valid = j < looped
        return carry, {k: totals[op](jnp.where(valid.reshape(valid.shape + (1,) * (c[k].ndim - 1)), c[k], identity),
                                     axis=0) for k, (op, identity) in kinds(c).items()}

    chunk = _checkpointed(chunk)

    def body(state, x):
        carry, acc = state
        carry, c = chunk(carry, x)
        return (carry, reduce(acc, c)), None

    rows, dist, aux, _ = xs
    xs = (chunked(rows), None if dist is None else chunked(dist), jax.tree_util.tree_map(chunked, aux),
          jnp.arange(chunks * size).reshape(chunks, size))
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


def trajectory(cfg: Config, prep: Prepared, plan: Plan, out) -> Trajectory:
    """Assemble one item's :class:`Trajectory` from its :func:`integrate` output (p, v, a, err)."""
    p, v, a, err = out
    seg = prep.seg
    mask = prep.weights @ prep.masks
    return Trajectory(prep.t, p, v, a, prep.p_ref, prep.v_ref, mask, plan.perms[seg], seg, prep.heading, prep.shape, err)


def run(cfg: Config, sc: Scene, plan: Plan, smoothing=None, initial_error=None, disturbance=None,
             events: Events | None = None) -> Trajectory:
    """One rollout as a pure function (trace it under ``jit``/``grad``; see :func:`run_batch`
    to batch).

    Args:
        cfg: static configuration (:func:`config`).
        sc: mission arrays (:func:`scene`).
        plan: the plan (validated).
        smoothing: ``None`` for hard switches, else the logistic width (seconds) of role blending.
        initial_error: (n, d) offset of the initial positions from the references.
        disturbance: (steps, n, d) acceleration disturbance (wind gusts).
        events: agent failures and communication dropouts (:class:`Events`, (steps, n) each).
    """
    prep = prepare(cfg, sc, plan, smoothing)
    p0 = prep.p_ref[0] if initial_error is None else prep.p_ref[0] + initial_error
    return trajectory(cfg, prep, plan, integrate(cfg, sc.agent, prep, p0, disturbance, events=events))


def run_batch(cfg: Config, sc: Scene, plan: Plan, plan_batched: bool, smoothing=None,
                   initial_error=None, disturbance=None, batch: int | None = None,
                   events: Events | None = None) -> Trajectory:
    """Many rollouts in one batch-last loop; returns a Trajectory with a leading batch axis.

    ``plan`` has a leading batch axis on every leaf if ``plan_batched``; ``initial_error``
    (B, n, d), ``disturbance`` (B, steps, n, d) and ``events`` ((B, steps, n) each) are batched
    when given. ``batch`` gives B when
    no argument is batched (the same rollout B times, e.g. to score B environments).
    """
    prep = (jax.vmap(prepare, in_axes=(None, None, 0, None))(cfg, sc, plan, smoothing) if plan_batched
            else prepare(cfg, sc, plan, smoothing))
    ref0 = prep.p_ref[:, 0] if plan_batched else prep.p_ref[0][None]
    if initial_error is not None:
        p0 = ref0 + initial_error
    else:
        p0 = jnp.broadcast_to(ref0, ((batch or ref0.shape[0]),) + ref0.shape[1:])
    dist = None if disturbance is None else jnp.moveaxis(disturbance, 0, -1)
    out = integrate(cfg, sc.agent, prep, jnp.moveaxis(p0, 0, -1), dist, plan_batched, events)
    out = tuple(jnp.moveaxis(x, -1, 0) for x in out)
    item = (0 if plan_batched else None)
    return jax.vmap(lambda pr, pl, o: trajectory(cfg, pr, pl, o), in_axes=(item, item, 0))(prep, plan, out)


@functools.partial(jax.jit, static_argnames=("cfg", "soft"))
def _run_jit(cfg, sc, plan, smoothing, initial_error, disturbance, soft):
    return run(cfg, sc, plan, smoothing if soft else None, initial_error, disturbance)


def rollout(mission: Mission, plan: Plan, *, switch_smoothing: float | None = None,
            initial_error=None, disturbance=None) -> Trajectory:
    """Roll ``plan`` out on ``mission`` (validated first); jit-compiled, cached per mission shape.

    ``switch_smoothing``: ``None`` (hard switches) or the logistic width in seconds of the role
    blending around each switch time (e.g. 0.1), which makes the result differentiable in the
    switch times. Returns a :class:`Trajectory` of JAX arrays.
    """
    plan = validate_plan(mission, plan)
    if switch_smoothing is not None and not (np.isfinite(switch_smoothing) and switch_smoothing > 0):
        raise MissionError(f"switch_smoothing = {switch_smoothing!r} must be None or a positive number of seconds")
    cfg, sc = config(mission), scene(mission)
    dtype = sc.nominal.dtype
    ie = None if initial_error is None else _checked(initial_error, (mission.n, mission.d), "initial_error", dtype)
    dist = None if disturbance is None else _checked(disturbance, (mission.steps, mission.n, mission.d), "disturbance", dtype)
    smoothing = jnp.asarray(1.0 if switch_smoothing is None else switch_smoothing, dtype)
    return _run_jit(cfg, sc, as_device_plan(plan, dtype), smoothing, ie, dist, switch_smoothing is not None)


def _checked(x, shape, name, dtype):
    a = np.asarray(x, dtype=np.float64)
    if a.shape != shape:
        raise MissionError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise MissionError(f"{name}: contains non-finite values")
    return jnp.asarray(a, dtype)
