"""Failures: what can go wrong in flight, and the survivors' reorganization.

A failed agent (a leader or a follower) brakes to a hover and falls silent at ``time``: what it
last broadcast is held by its followers. The survivors notice after the mission's heartbeat
timeout and reorganize: the lost agent is dropped from every later leader set, the topology is
reset to power-centric and the maneuver continues. A follower's communication dropout loses no
agent: it dead-reckons its leaders until the link is back. A formation with fixed leaders
(Zhao 2018) has no such move: its followers keep listening to the lost leader. With fewer than
d+1 survivors that affinely span R^d no leader set remains and the formation must land.

The survivors' new leader set is chosen by :func:`best_survivor_set`: the candidate sets are
scored together in one batched rollout of the nominal scenario, so the choice depends only on
(lost agent, segment), whoever flies it (the rollout, the closed loop, a Monte Carlo).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._persistent_jit import persistent_jit
from ..errors import FormationError
from ..geometry._affine import affine_rank
from ..geometry._topology import front_leader_sets
from ..mission._mission import Failure, Mission
from ..plan._plan import Plan, as_arrays, segment_at, with_noop_switches
from ..score._context import context
from ..score._measures import near_waypoints, pair_distances, pairs
from ..score._objective import objective, streamed_sums, terms_from_sums
from ..simulation._loop import Events


def detection_time(mission: Mission, failure: Failure) -> float:
    """When the survivors notice: after the heartbeat timeout for a lost agent, at once for a dropout."""
    return failure.time + (mission.heartbeat_timeout if failure.loses_agent else 0.0)


def survivor_leader_sets(mission: Mission, perm, lost: int, n_candidates: int = 4) -> list[tuple[int, ...]]:
    """Candidate leader sets among the survivors for roles ``perm``: the best front sets."""
    r = mission.nominal[list(perm)]
    keep = [i for i in range(mission.n) if i != lost]
    d = mission.d
    if len(keep) < d + 1 or affine_rank(r[keep]) < d + 1:
        raise FormationError(
            f"after losing agent {lost} the {len(keep)} survivors do not affinely span R^{d}: "
            "no viable leader set remains, the formation must land"
        )
    return front_leader_sets(r, min(mission.n_leaders, len(keep)), r[:, 0], n_candidates, exclude=(lost,))


def with_noop_switch(mission: Mission, plan: Plan, failure: Failure) -> Plan:
    """The plan with a no-op switch at the detection time (a copy of the segment active then), so
    that every scenario of a batch has the same number of segments."""
    return with_noop_switches(plan, failure.time + mission.heartbeat_timeout, mission.transition)


def with_failure(mission: Mission, plan: Plan, failure: Failure, leaders_after=None) -> Plan:
    """The plan with a reorganization inserted at ``time + heartbeat`` (leader/follower loss):
    the lost agent is dropped from every later leader set (replaced by ``leaders_after`` in the
    first new segment, by the front-most survivor set later). Before detection the plan is
    unchanged."""
    out = with_noop_switch(mission, plan, failure)
    first = segment_at(plan.switch_times, failure.time + mission.heartbeat_timeout) + 1  # starts at detection
    leaders = np.array(out.leaders)
    for k in range(first, len(leaders)):
        if k == first and leaders_after is not None:
            leaders[k] = np.sort(leaders_after)
        elif failure.agent in leaders[k]:
            leaders[k] = np.sort(survivor_leader_sets(mission, out.perms[k], failure.agent, 1)[0])
    return dataclasses.replace(out, leaders=leaders.astype(np.int32))


def events_for(mission: Mission, failure: Failure | None) -> tuple[np.ndarray, np.ndarray]:
    """(steps, n) alive and listening masks of one scenario."""
    steps, n = mission.steps, mission.n
    t = np.arange(steps) * mission.dt
    alive, listening = np.ones((steps, n)), np.ones((steps, n))
    if failure is not None:
        if failure.kind == "dropout":
            listening[(t >= failure.time) & (t < failure.time + failure.duration), failure.agent] = 0
        else:
            alive[t >= failure.time, failure.agent] = 0
    return alive, listening


#: Candidate leader sets scored per reorganization (padded to this many: one compilation).
N_CANDIDATES = 4


class OutcomeThresholds(NamedTuple):
    """The numbers a scenario's outcome is judged by (traced: missions that differ only in them
    share the evaluator's compilation)."""

    threshold: jax.Array  # m: the formation error a recovered formation stays under
    radius: jax.Array  # m: two bodies closer than two radii collide
    metric: jax.Array  # (d,): the separation's coordinate scales (the vertical over the downwash)
    waypoints: jax.Array  # (W, d)
    tolerance: jax.Array  # m: the centre reaches a waypoint within it


def _thresholds(mission: Mission) -> OutcomeThresholds:
    numbers = (
        mission.formation_error_threshold,
        mission.vehicle.radius,
        mission.separation_metric,
        mission.waypoints,
        mission.waypoint_tolerance,
    )
    return OutcomeThresholds(*(jnp.asarray(x, jnp.result_type(float)) for x in numbers))


def evaluator(mission: Mission):
    """The batch evaluator of failure scenarios for this mission: ``go(plans, errors, gusts,
    alive, listening, t_fail, t_detect)``. One jit-compiled function serves every mission of the
    same shapes (their weights, radii, thresholds, gains and limits are traced), compiled once per
    batch shape. Trajectories are not stored: the objective and the outcome accumulate inside the
    rollout's loop."""
    return functools.partial(_evaluate, context(mission), objective(mission), _thresholds(mission))


@persistent_jit
def _evaluate(ctx, weights, thresholds, plans, errors, gusts, alive, listening, t_fail, t_detect):
    cfg, names = ctx.cfg, weights.names
    const = {"environment": ctx.scene.environment, "alive": alive[:, -1], "t_fail": t_fail}

    def outcome_sums(s):
        return _outcome_sample(thresholds, s.j * cfg.dt, s.p, s.err, s.const["alive"], s.const["t_fail"])

    sums = streamed_sums(
        ctx,
        names,
        plans,
        plan_axis=0,
        extra=outcome_sums,
        reducers={k: "max" for k in _OUTCOME_KEYS},
        const=const,
        const_axes={"environment": None, "alive": 0, "t_fail": 0},
        initial_error=errors,
        disturbance=gusts,
        events=Events(alive, listening),
    )

    def one(plan, sums, tf, td):
        o = _outcome(cfg.dt, plan, sums, tf, td, cfg.steps * cfg.dt)
        o["objective"] = weights.total(terms_from_sums(ctx, names, plan, sums))
        return o

    return jax.vmap(one)(plans, sums, t_fail, t_detect)


_OUTCOME_KEYS = ("last_bad", "collision", "reached", "max_formation_error_m")


def _outcome_sample(thresholds: OutcomeThresholds, t, p, ferr, surv, t_fail) -> dict:
    """One sample's part of :func:`outcome`, each reduced by its maximum over the samples: t (),
    positions p (n, d), formation errors ferr (n,), survivors surv (n,)."""
    ferr = ferr * surv  # leaders are 0
    after = t >= t_fail
    bad = (jnp.max(ferr) > thresholds.threshold) & after
    i, j = pairs(p.shape[0])
    both = surv[i] * surv[j]
    dist = pair_distances(p, metric=thresholds.metric)
    centre = jnp.sum(p * surv[:, None], 0) / jnp.sum(surv)
    near = near_waypoints(centre, thresholds.waypoints, thresholds.tolerance)
    return {
        "last_bad": jnp.where(bad, t, -1.0),
        "collision": jnp.any((dist < 2 * thresholds.radius) & (both > 0)).astype(p.dtype),
        "reached": (near & after).astype(p.dtype),  # (W,)
        "max_formation_error_m": jnp.max(ferr),
    }


def _outcome(dt: float, plan, peaks: dict, t_fail, t_detect, t_end) -> dict:
    """:func:`outcome` from the maxima of :func:`_outcome_sample` over the samples."""
    last_bad = peaks["last_bad"]
    recovery = jnp.maximum(t_detect - t_fail, jnp.where(last_bad < 0, 0.0, last_bad + dt - t_fail))
    settled = last_bad < t_end - 2.0  # error back under the threshold for the last 2 s at least
    collide = peaks["collision"] > 0
    needed = plan.waypoint_times >= t_fail  # waypoints still ahead at the failure are reached after it
    all_wp = jnp.all(jnp.where(needed, peaks["reached"] > 0, True))
    return {
        "success": (~collide) & all_wp & settled,
        "recovery_time_s": recovery,
        "collision": collide,
        "waypoints": all_wp,
        "settled": settled,
        "max_formation_error_m": peaks["max_formation_error_m"],
    }


def outcome(mission: Mission, plan, traj, alive_final, t_fail, t_detect) -> dict:
    """Per-scenario numbers (traceable): collisions, waypoints, the survivors' formation error
    and the recovery time (detection, then back under the threshold)."""
    thresholds = _thresholds(mission)
    per = jax.vmap(lambda t, p, e: _outcome_sample(thresholds, t, p, e, alive_final, t_fail))(
        traj.t, traj.positions, traj.formation_error
    )
    return _outcome(mission.dt, plan, {k: jnp.max(v, axis=0) for k, v in per.items()}, t_fail, t_detect, traj.t[-1])


def run_failure_batch(
    fn, mission: Mission, plans: list[Plan], failures: list, errors: np.ndarray, gusts_, pad_to: int
) -> dict:
    """One padded batch through the evaluator; results for the unpadded items."""
    m = len(plans)
    pad = pad_to - m
    plans = plans + [plans[0]] * pad
    failures = failures + [failures[0]] * pad
    stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *[as_arrays(p) for p in plans])
    masks = [events_for(mission, f) for f in failures]
    e = np.concatenate([errors, np.repeat(errors[:1], pad, 0)])
    g = None if gusts_ is None else np.concatenate([gusts_, np.repeat(gusts_[:1], pad, 0)])
    t_fail = np.array([0.0 if f is None else f.time for f in failures])
    t_detect = np.array([0.0 if f is None else detection_time(mission, f) for f in failures])
    out = fn(
        stacked,
        jnp.asarray(e),
        None if g is None else jnp.asarray(g),
        jnp.asarray(np.stack([a for a, _ in masks])),
        jnp.asarray(np.stack([b for _, b in masks])),
        jnp.asarray(t_fail),
        jnp.asarray(t_detect),
    )
    return {k: np.asarray(v)[:m] for k, v in out.items()}


def best_survivor_set(mission: Mission, plan: Plan, failure: Failure) -> tuple[int, ...]:
    """The survivors' leader set with the best nominal outcome, candidates scored in one batch.
    Raises :class:`FormationError` when the survivors cannot form (the formation must land)."""
    perm = plan.perms[min(segment_at(plan.switch_times, failure.time), len(plan.perms) - 1)]
    cands = survivor_leader_sets(mission, perm, failure.agent, N_CANDIDATES)
    plans = [with_failure(mission, plan, failure, c) for c in cands]
    res = run_failure_batch(
        evaluator(mission),
        mission,
        plans,
        [failure] * len(plans),
        np.zeros((len(plans), mission.n, mission.d)),
        None,
        N_CANDIDATES,
    )
    score = np.where(res["success"], 0.0, 1e6) + res["objective"]
    return cands[int(np.argmin(score))]
