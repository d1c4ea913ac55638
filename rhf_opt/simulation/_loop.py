"""The closed loop of leaders and followers one rollout step at a time: its state, its packed
per-step inputs and the step itself (shared by the stored and the streamed loops).

The agent model is :mod:`rhf_opt.simulation.dynamics`: double integrators with smooth speed
and acceleration limits; leaders track their references (:func:`rhf_opt.plan.references`) with
PD feedback plus the reference's feed-forward acceleration; followers run the double-integrator
follower law (Zhao 2018 eq. 25) on the current power-centric topology, from the leaders'
*simulated* states: with the normalized directed stress (weights summing to one)

    a_i = kp (sum_j w_ij p_j - p_i) + kv (sum_j w_ij v_j - v_i) + sum_j w_ij a_j.

At a switch time the leader set, roles and topology change; the maneuver is re-expressed
(:func:`rhf_opt.plan.relabel_transforms`) so that no reference jumps. With smoothed switches the
role arrays (follower weights, leader selection, leader mask) blend through logistic weights, so
gradients reach the switch times; hard switches are used for every reported result.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._xla import computed_once
from ..mission._scene import AgentParams, Config
from ..plan._references import References
from . import _step, dynamics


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
    :func:`pack_inputs`. One slab, sliced once per step: as separate scanned arrays the gradient of
    the batched loop measured 7x slower (their cotangents are stacked one by one)."""

    drive: jax.Array  # (n, d[, B]) the leader law's reference terms (dynamics.reference_drive)
    wn: jax.Array  # (n, n_l[, B]) follower weights, blended by the segment weights
    select_t: jax.Array  # (n, n_l[, B]) transposed leader selection, blended the same way
    mask: jax.Array  # (n, 1[, B]) leader mask, blended the same way
    alive: jax.Array | None  # (n, 1[, B]) (None without events)
    listening: jax.Array | None  # (n, 1[, B])

    @classmethod
    def of(cls, row, d: int, n_l: int, with_events: bool) -> StepInputs:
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


def pack_inputs(
    cfg: Config, agent: AgentParams, refs: References, *, plan_batched: bool, state_batched: bool, events: Events | None
):
    """The loop's inputs at every grid sample packed as one (T, n, F[, B]) slab
    (:class:`StepInputs`): the leaders' reference drive, the role arrays blended by
    ``refs.weights``, the event masks ((T, n[, B]) each)."""
    w = refs.weights  # (T, K)
    # the small role table computed once, not for every element of the blend (see rhf_opt._xla)
    roles = computed_once(jnp.concatenate([refs.wn, refs.select_t, refs.masks[..., None]], -1))  # (K, n, 2 n_l + 1)
    # a broadcast-and-sum: XLA:CPU runs this tiny contraction as an einsum 1.6x slower
    blended = jnp.sum(w[..., :, :, None, None] * jnp.expand_dims(roles, -4), axis=-3)  # (T, n, 2 n_l + 1)
    p_ref, v_ref, a_ref = (_last(x, plan_batched, state_batched) for x in (refs.p_ref, refs.v_ref, refs.a_ref))
    drive = dynamics.reference_drive(p_ref, v_ref, a_ref, agent.kp_leader, agent.kv_leader)
    columns = [drive, _last(blended, plan_batched, state_batched)]
    if events is not None:  # (T, n) for one rollout, (B, T, n) for a batch
        columns += [_last(e[..., None], e.ndim == 3, state_batched) for e in events]
    return jnp.concatenate(columns, axis=2)


def loop_step(cfg: Config, n_l: int, with_events: bool, g: AgentParams, carry: Carry, row, dist):
    """One step of the closed loop from one slab row: (next carry, next positions, next
    velocities, the formation error at the step's start (n[, B]), the net acceleration
    (n, d[, B]))."""
    d = cfg.d
    x = StepInputs.of(row, d, n_l, with_events)
    p, v = carry.p, carry.v
    if x.alive is None:  # the common case, with its hand-written derivative
        p1, v1, a, err = _step.step(cfg.dt, p, v, x.drive, x.wn, x.select_t, x.mask, dist, g)
        return Carry(p1, v1, carry.held, carry.stale, carry.age), p1, v1, err, a
    a_lead = dynamics.driven_command(p, v, x.drive, g.kp_leader, g.kv_leader, g.max_accel)
    broadcast = jnp.concatenate([p, v, a_lead], axis=1)
    target, comms = dynamics.hear(
        broadcast, carry.held, carry.stale, carry.age, x.wn, x.select_t, x.alive, x.listening[:, 0], cfg.dt
    )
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


def initial_carry(p0, with_events: bool):
    """Agents at rest at p0; the communication state only where there are events to model."""
    zeros = jnp.zeros_like(p0)
    if not with_events:
        return Carry(p0, zeros, None, None, None)
    broadcast0 = jnp.concatenate([p0, zeros, zeros], axis=1)
    return Carry(p0, zeros, broadcast0, broadcast0, jnp.zeros_like(p0[:1, :1]))


# Recompute each step in the backward pass instead of stacking every intermediate: memory O(one
# step) and, for a batch, fewer, larger kernels per step (measured faster on CPU; one rollout,
# whose intermediates are small, keeps them: see integrate).
checkpointed = functools.partial(jax.checkpoint, policy=jax.checkpoint_policies.nothing_saveable, prevent_cse=False)


def events_on_the_grid(events: Events | None) -> Events | None:
    """Per-step events (T-1, n[, B]) at every grid sample (T, n[, B]): the last step's repeat."""
    if events is None:
        return None
    return Events(*(jnp.concatenate([e, e[..., -1:, :]], axis=-2) for e in events))
