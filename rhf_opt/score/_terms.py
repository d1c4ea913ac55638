"""The objective's terms (docs/design.md section 5), each defined once: its contributions at one
sample of a trajectory and how their reductions over the samples form the term.

Terms are penalties (lower is better) in natural units:

========================  ===================================================================
mission_time              arrival time at the final waypoint (s)
path_length_spread        max - min per-drone path length (m)
path_length_std           standard deviation of the per-drone path lengths (m)
speed_spread              max - min per-drone mean speed (m/s) over the mission time
waypoints                 mean squared distance of the formation centre from each waypoint at
                          its arrival time, plus arrival after the horizon (m^2, s^2)
clearance                 squared shortfall of obstacle clearance below the margin (vehicle's
                          safety_margin + MARGIN_BUFFER), summed over agents, its mean plus its
                          L4 mean over time (m^2); gates count GATE_DEPTH deeper
separation                squared shortfall of pairwise distance below 2 radius + the margin,
                          summed over the watched pairs (every pair up to 60 agents; see
                          ``_neighbours``), its mean plus its L4 mean over time (m^2)
front                     followers' minus leaders' mean position along the heading, over the
                          shape's scale (negative when the leaders are at the front)
communication             mean squared excess of follower-leader distances over comm_range (m^2)
distortion                distance of each keyframe's shape part from the nominal size and shape:
                          relative Frobenius norm of S^T S - (tr S^T S / d) I (0 for a
                          similarity) plus the squared log of its RMS scale
effort                    mean squared acceleration (m^2/s^4)
limits                    squared excess of reference speed over 95% of max_speed and of actual
                          speed/acceleration over their limits, summed over agents, its mean
                          plus its L4 mean over time
formation_error           mean squared follower formation error |p_i - sum_j w_ij p_j| (m^2)
========================  ===================================================================

A term's ``sample`` function reads a :class:`rhf_opt.simulation.Sample` whose arrays may carry
leading sample axes (it works on the trailing (n, d) axes), so the same function serves the
stored trajectory (all samples at once) and the streamed loop (one sample per step); see
:mod:`rhf_opt.score` ``_objective``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..mission._environment import signed_distance
from ..mission._schema import DEFAULT_WEIGHTS
from ._measures import distance, leaders_ahead, pair_distances, shape_scale

#: At most this many time samples enter the O(n^2) separation term.
SEPARATION_SAMPLES = 400


class Term(NamedTuple):
    """One objective term.

    ``sample(ctx, s)`` gives its contributions at a sample (a dict of arrays), ``reduce`` how
    each accumulates over the samples (``"sum"`` unless named ``"min"`` or ``"max"``), and
    ``form(ctx, plan, sums, count)`` the term from the reduced contributions and the number of
    samples that entered them. ``inputs`` names the per-sample arrays of the references it reads
    (``sample.aux``): ``lead`` (the leader mask), ``heading``, ``v_ref``, ``arrival`` (each
    sample's weight in the centre at each waypoint's arrival time). ``strided`` terms read every
    :func:`stride`-th sample only. A term of the plan alone has no ``sample``."""

    form: Callable
    sample: Callable | None = None
    reduce: Mapping[str, str] = MappingProxyType({})
    inputs: tuple[str, ...] = ()
    strided: bool = False


def stride(cfg) -> int:
    """The step between the samples a strided term reads."""
    return max(1, cfg.steps // SEPARATION_SAMPLES)


def mean_plus_l4(mean, mean4):
    """Mean plus a smooth peak (the L4 mean over time) of a non-negative series, from the means of
    its values and of their fourth powers: a brief contact must not average away, and the
    gradient stays smooth (a hard max is not)."""
    eps = 1e-16  # keeps the gradient finite where the series is all zero
    return mean + (mean4 + eps) ** 0.25 - eps**0.25


def _peaked(name: str, per_sample: Callable) -> Term:
    """A term that is the mean plus L4 mean over time of a non-negative series."""

    def sample(ctx, s):
        x = per_sample(ctx, s)
        return {name: x, f"{name}4": x**4}

    def form(ctx, plan, sums, count):
        return mean_plus_l4(sums[name] / count, sums[f"{name}4"] / count)

    return Term(form, sample)


# --- path lengths and speeds


def _lengths(ctx, s):
    """Each agent's step to the next sample (0 at the last)."""
    return {"lengths": jnp.where((s.j < ctx.cfg.steps)[..., None], distance(s.dp, smooth=True), 0.0)}


def _spread(x):
    return jnp.max(x) - jnp.min(x)


# --- waypoints


def arrival_samples(cfg, plan):
    """The grid samples (i0, i0 + 1) around each waypoint time and the fraction between them."""
    s = jnp.clip(plan.waypoint_times / cfg.dt, 0, cfg.steps)
    i0 = jnp.minimum(jnp.floor(s).astype(jnp.int32), cfg.steps - 1)
    return i0, s - i0


def arrival_weights(cfg, plan):
    """(T, W): each grid sample's weight in the formation centre at each waypoint's arrival time
    (linear interpolation between the two samples around it)."""
    i0, frac = arrival_samples(cfg, plan)
    j = jnp.arange(cfg.steps + 1)[:, None]
    return jnp.where(j == i0, 1 - frac, 0.0) + jnp.where(j == i0 + 1, frac, 0.0)


def _waypoint_centres(ctx, s):
    # the centre at each arrival time, linearly interpolated between grid samples: a rounded
    # sample index would make the term piecewise in the waypoint times, its gradient blind to
    # the sampling instant moving along the path (it sees only the path being delayed)
    return {"centre": s.aux["arrival"][..., :, None] * jnp.mean(s.p, -2)[..., None, :]}


def _waypoint_miss(ctx, plan, sums, count):
    late = jax.nn.relu(plan.waypoint_times[-1] - ctx.horizon + 1.0)
    return jnp.mean(jnp.sum((sums["centre"] - ctx.scene.waypoints) ** 2, -1)) + late**2


# --- safety


def clearance_shortfall(ctx, p, environment=None):
    """Squared clearance shortfall summed over agents, per sample: p (..., n, d) -> (...)."""
    env = ctx.scene.environment if environment is None else environment
    gap = signed_distance(env, p) - ctx.radius
    return jnp.sum(jax.nn.relu(ctx.margin - gap) ** 2, axis=-1)


def separation_shortfall(ctx, p):
    """Squared separation shortfall summed over the watched pairs, per sample: p (..., n, d) -> (...)."""
    gap = pair_distances(p, smooth=True, metric=ctx.metric, among=ctx.pairs)
    return jnp.sum(jax.nn.relu(2 * ctx.radius + ctx.margin - gap) ** 2, axis=-1)


def limits_excess(agent, v_ref, v, a):
    """Squared excess of the reference speed, speed and acceleration over their limits, summed
    over agents per sample: (..., n, d) -> (...)."""
    ref = jax.nn.relu(distance(v_ref, smooth=True) - 0.95 * agent.max_speed)
    speed = jax.nn.relu(distance(v, smooth=True) - agent.max_speed)
    # 1% inside the acceleration limit: the hard check allows 1% for the grid's differences
    acc = jax.nn.relu(distance(a, smooth=True) - 0.99 * agent.max_accel)
    return jnp.sum(ref**2 + speed**2 + acc**2, axis=-1)


# --- the formation's leaders and links


def _comm_pairs(lead):
    """(..., n, n): 1 for each (follower, leader) pair."""
    return (1 - lead)[..., :, None] * lead[..., None, :]


def _communication(ctx, s):
    dist = distance(s.p[..., :, None, :] - s.p[..., None, :, :], smooth=True)  # (..., n, n)
    pairs = _comm_pairs(s.aux["lead"])
    excess = jnp.sum(pairs * jax.nn.relu(dist - ctx.comm_range) ** 2, (-2, -1))
    return {"communication": excess, "communication_pairs": jnp.sum(pairs, (-2, -1))}


def distortion(ctx, plan):
    """The distortion term of the plan's shape keyframes."""
    s = plan.shape_keys
    g = jnp.swapaxes(s, 1, 2) @ s
    iso = jnp.trace(g, axis1=1, axis2=2) / s.shape[-1]
    dev = g - iso[:, None, None] * jnp.eye(s.shape[-1], dtype=s.dtype)
    # log(iso)/2 is the log of the keyframe's RMS scale: shrinking the shape is distortion too
    return jnp.mean(jnp.sqrt(jnp.sum(dev**2, (1, 2)) + 1e-12) / (iso + 1e-9) + (0.5 * jnp.log(iso + 1e-9)) ** 2)


def _per_agent(key, per_sample):
    """A term that is a sum per sample over agents, averaged over samples and agents."""
    return Term(lambda ctx, plan, sums, count: sums[key] / (count * ctx.cfg.n), lambda ctx, s: {key: per_sample(s)})


TERMS: Mapping[str, Term] = MappingProxyType(
    {
        "mission_time": Term(lambda ctx, plan, sums, count: plan.waypoint_times[-1]),
        "path_length_spread": Term(lambda ctx, plan, sums, count: _spread(sums["lengths"]), _lengths),
        "path_length_std": Term(lambda ctx, plan, sums, count: jnp.std(sums["lengths"]), _lengths),
        "speed_spread": Term(
            lambda ctx, plan, sums, count: _spread(sums["lengths"] / plan.waypoint_times[-1]), _lengths
        ),
        "waypoints": Term(_waypoint_miss, _waypoint_centres, inputs=("arrival",)),
        "clearance": _peaked("clearance", lambda ctx, s: clearance_shortfall(ctx, s.p, s.const.get("environment"))),
        "separation": _peaked("separation", lambda ctx, s: separation_shortfall(ctx, s.p))._replace(strided=True),
        "front": Term(
            lambda ctx, plan, sums, count: -(sums["front"] / count) / shape_scale(ctx.scene.nominal, smooth=True),
            lambda ctx, s: {"front": leaders_ahead(s.p, s.aux["heading"], s.aux["lead"])},
            inputs=("heading", "lead"),
        ),
        "communication": Term(
            lambda ctx, plan, sums, count: sums["communication"] / sums["communication_pairs"],
            _communication,
            inputs=("lead",),
        ),
        "distortion": Term(lambda ctx, plan, sums, count: distortion(ctx, plan)),
        "effort": _per_agent("effort", lambda s: jnp.sum(s.a**2, (-2, -1))),
        "limits": _peaked("limits", lambda ctx, s: limits_excess(ctx.scene.agent, s.aux["v_ref"], s.v, s.a))._replace(
            inputs=("v_ref",)
        ),
        "formation_error": _per_agent("formation_error", lambda s: jnp.sum(s.err**2, -1)),
    }
)
assert set(TERMS) == set(DEFAULT_WEIGHTS)
