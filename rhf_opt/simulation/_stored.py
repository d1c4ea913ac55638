"""The rollout's loop stored: every sample of the trajectory kept (for one rollout's measures and
gradient, and for the trajectories a run writes)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ..mission._scene import AgentParams, Config
from ..plan._references import References
from ._loop import Events, checkpointed, events_on_the_grid, initial_carry, loop_step, pack_inputs


def integrate(
    cfg: Config,
    agent: AgentParams,
    refs: References,
    p0,
    disturbance=None,
    *,
    plan_axis: int | None = None,
    events: Events | None = None,
):
    """The closed loop of leaders and followers over the grid, batch-last.

    Each step uses the role arrays blended by ``refs.weights``: with hard switches (one-hot
    weights) exactly the active segment's roles; with smoothed switches a logistic blend of the
    neighbouring segments' follower weights, leader selections and leader masks, which is smooth
    in the switch times and costs no more than a hard step.

    Args:
        agent: the gains and limits (``Scene.agent``).
        refs: :func:`rhf_opt.plan.references`, with a leading batch axis on every leaf if
            ``plan_axis`` is 0 (None: one plan for the batch).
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
    events = events_on_the_grid(events)
    if disturbance is not None:
        disturbance = jnp.concatenate([disturbance, jnp.zeros_like(disturbance[:1])])
    slab = pack_inputs(cfg, agent, refs, plan_batched=plan_axis == 0, state_batched=p0.ndim == 3, events=events)
    step = functools.partial(loop_step, cfg, refs.wn.shape[-1], events is not None, agent)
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

    carry0 = initial_carry(p0, events is not None)
    state0 = (carry0, jnp.zeros_like(p0), jnp.zeros_like(p0[:, 0]))
    # one rollout keeps its steps' intermediates for the gradient (the hand-written rule's
    # residuals: the compiled value and gradient's temporaries +10-17% at 5 and 50 agents; 4-15%
    # faster than recomputing each step); a batch recomputes them, its memory O(n d B) a step
    body = body if p0.ndim == 2 else checkpointed(body)
    return jax.lax.scan(body, state0, (slab, disturbance, last))[1]
