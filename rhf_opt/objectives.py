"""The objective phi(G, r, E) as a weighted sum of pure, differentiable terms (MODEL.md section 5).

Every term maps ``(ctx, plan, trajectory)`` to a scalar, where ``ctx`` holds the mission's
static numbers and arrays. Terms are penalties (lower is better) in natural units:

========================  ===================================================================
mission_time              arrival time at the final waypoint (s)
path_length_spread        max - min per-drone path length (m)
path_length_std           standard deviation of the per-drone path lengths (m)
speed_spread              max - min per-drone mean speed (m/s) over the mission time
waypoints                 mean squared distance of the formation centre from each waypoint at
                          its arrival time, plus arrival after the horizon (m^2, s^2)
clearance                 squared shortfall of obstacle clearance below the margin (vehicle's
                          safety_margin + 0.02 m), summed over agents, its mean plus its L4 mean
                          over time (m^2); gates count 0.5 m deeper (see GATE_DEPTH)
separation                squared shortfall of pairwise distance below 2 radius + the margin,
                          summed over pairs, its mean plus its L4 mean over time (m^2)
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
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .environment import signed_distance
from .measures import distance, leaders_ahead, pair_distances, path_lengths, shape_scale
from .mission import DEFAULT_WEIGHTS
from .references import prepare
from .scan import integrate_streamed
from .scene import Config, Scene, config, scene

#: The penalties aim this far (m) beyond the vehicle's safety_margin, so that the optimum of the
#: sampled, smoothed terms lands inside the hard constraint (rhf_opt.constraints), not on its edge.
MARGIN_BUFFER = 0.02
#: At most this many time samples enter the O(n^2) separation term.
SEPARATION_SAMPLES = 400


class Context(NamedTuple):
    cfg: Config
    scene: Scene
    radius: float
    comm_range: float
    horizon: float
    margin: float  # m: the gap the clearance and separation terms ask for


def mission_time(ctx, plan, traj):
    return plan.waypoint_times[-1]


def path_length_spread(ctx, plan, traj):
    lengths = path_lengths(traj.positions, smooth=True)
    return jnp.max(lengths) - jnp.min(lengths)


def path_length_std(ctx, plan, traj):
    return jnp.std(path_lengths(traj.positions, smooth=True))


def speed_spread(ctx, plan, traj):
    speeds = path_lengths(traj.positions, smooth=True) / plan.waypoint_times[-1]
    return jnp.max(speeds) - jnp.min(speeds)


def _arrival_samples(cfg, plan):
    """The grid samples (i0, i0 + 1) around each waypoint time and the fraction between them."""
    s = jnp.clip(plan.waypoint_times / cfg.dt, 0, cfg.steps)
    i0 = jnp.minimum(jnp.floor(s).astype(jnp.int32), cfg.steps - 1)
    return i0, s - i0


def _waypoint_miss(ctx, plan, centre):
    late = jax.nn.relu(plan.waypoint_times[-1] - ctx.horizon + 1.0)
    return jnp.mean(jnp.sum((centre - ctx.scene.waypoints) ** 2, -1)) + late**2


def waypoints(ctx, plan, traj):
    # the centre at each arrival time, linearly interpolated between grid samples: a rounded
    # sample index would make the term piecewise in the waypoint times, its gradient blind to
    # the sampling instant moving along the path (it sees only the path being delayed)
    i0, frac = _arrival_samples(ctx.cfg, plan)
    frac = frac[:, None, None]
    centre = jnp.mean(traj.positions[i0] * (1 - frac) + traj.positions[i0 + 1] * frac, axis=1)
    return _waypoint_miss(ctx, plan, centre)


def _mean_and_peak(per_step):
    """Mean plus a smooth peak (the L4 mean over time) of a non-negative series: a brief contact
    must not average away, and the gradient stays smooth (a hard max is not)."""
    return _mean_plus_l4(jnp.mean(per_step), jnp.mean(per_step**4))


def _mean_plus_l4(mean, mean4):
    eps = 1e-16  # keeps the gradient finite where the series is all zero
    return mean + (mean4 + eps) ** 0.25 - eps**0.25


def _clearance_shortfall(ctx, env, p):
    """Squared clearance shortfall summed over agents, per sample: p (..., n, d) -> (...)."""
    gap = signed_distance(env, p) - ctx.radius
    return jnp.sum(jax.nn.relu(ctx.margin - gap) ** 2, axis=-1)


def clearance(ctx, plan, traj):
    return _mean_and_peak(_clearance_shortfall(ctx, ctx.scene.environment, traj.positions))


def _stride(cfg):
    return max(1, cfg.steps // SEPARATION_SAMPLES)


def _separation_shortfall(ctx, p):
    """Squared separation shortfall summed over pairs, per sample: p (..., n, d) -> (...)."""
    return jnp.sum(jax.nn.relu(2 * ctx.radius + ctx.margin - pair_distances(p, smooth=True)) ** 2, axis=-1)


def separation(ctx, plan, traj):
    return _mean_and_peak(_separation_shortfall(ctx, traj.positions[:: _stride(ctx.cfg)]))


def front(ctx, plan, traj):
    ahead = leaders_ahead(traj.positions, traj.heading, traj.leader_mask)
    return -jnp.mean(ahead) / shape_scale(ctx.scene.nominal, smooth=True)


def _comm_pairs(lead):
    """(..., n, n): 1 for each (follower, leader) pair."""
    return (1 - lead)[..., :, None] * lead[..., None, :]


def _comm_excess(ctx, p, lead):
    """Squared excess of follower-leader distances over comm_range, summed per sample."""
    dist = distance(p[..., :, None, :] - p[..., None, :, :], smooth=True)  # (..., n, n)
    return jnp.sum(_comm_pairs(lead) * jax.nn.relu(dist - ctx.comm_range) ** 2, (-2, -1))


def communication(ctx, plan, traj):
    return jnp.sum(_comm_excess(ctx, traj.positions, traj.leader_mask)) / jnp.sum(_comm_pairs(traj.leader_mask))


def distortion(ctx, plan, traj):
    s = plan.shape_keys
    g = jnp.swapaxes(s, 1, 2) @ s
    iso = jnp.trace(g, axis1=1, axis2=2) / s.shape[-1]
    dev = g - iso[:, None, None] * jnp.eye(s.shape[-1], dtype=s.dtype)
    # log(iso)/2 is the log of the keyframe's RMS scale: shrinking the shape is distortion too
    return jnp.mean(jnp.sqrt(jnp.sum(dev**2, (1, 2)) + 1e-12) / (iso + 1e-9) + (0.5 * jnp.log(iso + 1e-9)) ** 2)


def effort(ctx, plan, traj):
    return jnp.mean(jnp.sum(traj.accelerations**2, -1))


def _limits_excess(g, v_ref, v, a):
    """Squared excess of the reference speed, speed and acceleration over their limits, summed
    over agents per sample: (..., n, d) -> (...)."""
    ref = jax.nn.relu(distance(v_ref, smooth=True) - 0.95 * g.max_speed)
    speed = jax.nn.relu(distance(v, smooth=True) - g.max_speed)
    # 1% inside the acceleration limit: the hard check allows 1% for the grid's differences
    acc = jax.nn.relu(distance(a, smooth=True) - 0.99 * g.max_accel)
    return jnp.sum(ref**2 + speed**2 + acc**2, axis=-1)


def limits(ctx, plan, traj):
    return _mean_and_peak(_limits_excess(ctx.scene.agent, traj.reference_velocities, traj.velocities, traj.accelerations))


def formation_error(ctx, plan, traj):
    return jnp.mean(traj.formation_error**2)


TERMS = {
    "mission_time": mission_time,
    "path_length_spread": path_length_spread,
    "path_length_std": path_length_std,
    "speed_spread": speed_spread,
    "waypoints": waypoints,
    "clearance": clearance,
    "separation": separation,
    "front": front,
    "communication": communication,
    "distortion": distortion,
    "effort": effort,
    "limits": limits,
    "formation_error": formation_error,
}
assert set(TERMS) == set(DEFAULT_WEIGHTS)


def objective_terms(ctx: Context, weights: dict, plan, traj) -> dict:
    """Every term with a nonzero weight (a dict of scalars); pure and traceable."""
    return terms_of(ctx, active_terms(weights), plan, traj)


def active_terms(weights: dict) -> tuple[str, ...]:
    """The names of the terms with a nonzero weight (a static property of a mission)."""
    return tuple(name for name, w in weights.items() if w != 0)


def terms_of(ctx: Context, names: tuple[str, ...], plan, traj) -> dict:
    """The named terms (a dict of scalars); pure and traceable."""
    return {name: TERMS[name](ctx, plan, traj) for name in names}


def total(weights: dict, terms: dict):
    return sum(weights[name] * value for name, value in terms.items())


# The same terms streamed through the rollout's loop (scan.integrate_streamed): each sample
# adds its contributions to sums, and the terms are formed from the sums after the loop, so a
# batch never holds its (B, T, n, d) trajectories. Equal to the terms above (tested to 1e-12).

_PATH_TERMS = {"path_length_spread", "path_length_std", "speed_spread"}


def sample_inputs(ctx: Context, names: tuple[str, ...], plan, prep) -> dict:
    """The per-sample arrays (T, ...) that :func:`sample_sums` reads for ``names`` (one item)."""
    aux = {}
    if {"front", "communication"} & set(names):
        aux["lead"] = prep.weights @ prep.masks
    if "front" in names:
        aux["heading"] = prep.heading
    if "limits" in names:
        aux["v_ref"] = prep.v_ref
    if "waypoints" in names:  # each sample's weight in the interpolated centre at each arrival
        i0, frac = _arrival_samples(ctx.cfg, plan)
        j = jnp.arange(ctx.cfg.steps + 1)[:, None]
        aux["arrival"] = jnp.where(j == i0, 1 - frac, 0.0) + jnp.where(j == i0 + 1, frac, 0.0)  # (T, W)
    return aux


def sample_sums(ctx: Context, names: tuple[str, ...], s) -> dict:
    """One sample's contributions (a :class:`rhf_opt.scan.Sample` of one item) to the sums
    that :func:`terms_from_sums` turns into the named terms. ``s.const["environment"]``, when
    given, replaces the context's environment (batches of forests)."""
    cfg, names = ctx.cfg, set(names)
    env = s.const.get("environment", ctx.scene.environment)
    out = {}
    if names & _PATH_TERMS:
        out["lengths"] = jnp.where(s.j < cfg.steps, distance(s.dp, smooth=True), 0.0)
    if "waypoints" in names:
        out["centre"] = s.aux["arrival"][:, None] * jnp.mean(s.p, 0)
    if "clearance" in names:
        x = _clearance_shortfall(ctx, env, s.p)
        out["clearance"], out["clearance4"] = x, x**4
    if "separation" in names:  # on the term's own samples only (every _stride-th)
        x = jax.lax.cond(s.j % _stride(cfg) == 0, lambda p: _separation_shortfall(ctx, p),
                         lambda p: jnp.zeros((), p.dtype), s.p)
        out["separation"], out["separation4"] = x, x**4
    if "front" in names:
        out["front"] = leaders_ahead(s.p, s.aux["heading"], s.aux["lead"])
    if "communication" in names:
        out["communication"] = _comm_excess(ctx, s.p, s.aux["lead"])
        out["communication_pairs"] = jnp.sum(_comm_pairs(s.aux["lead"]))
    if "effort" in names:
        out["effort"] = jnp.sum(s.a**2)
    if "limits" in names:
        x = _limits_excess(ctx.scene.agent, s.aux["v_ref"], s.v, s.a)
        out["limits"], out["limits4"] = x, x**4
    if "formation_error" in names:
        out["formation_error"] = jnp.sum(s.err**2)
    return out


def terms_from_sums(ctx: Context, names: tuple[str, ...], plan, sums: dict) -> dict:
    """The named terms (as :func:`terms_of`) from one item's sums over the T samples."""
    cfg = ctx.cfg
    samples, per_agent = cfg.steps + 1, (cfg.steps + 1) * cfg.n
    lengths = sums.get("lengths")
    formed = {
        "mission_time": lambda: plan.waypoint_times[-1],
        "path_length_spread": lambda: jnp.max(lengths) - jnp.min(lengths),
        "path_length_std": lambda: jnp.std(lengths),
        "speed_spread": lambda: jnp.max(lengths / plan.waypoint_times[-1]) - jnp.min(lengths / plan.waypoint_times[-1]),
        "waypoints": lambda: _waypoint_miss(ctx, plan, sums["centre"]),
        "clearance": lambda: _mean_plus_l4(sums["clearance"] / samples, sums["clearance4"] / samples),
        "separation": lambda: _mean_plus_l4(*(sums[k] / len(range(0, samples, _stride(cfg)))
                                             for k in ("separation", "separation4"))),
        "front": lambda: -(sums["front"] / samples) / shape_scale(ctx.scene.nominal, smooth=True),
        "communication": lambda: sums["communication"] / sums["communication_pairs"],
        "distortion": lambda: distortion(ctx, plan, None),
        "effort": lambda: sums["effort"] / per_agent,
        "limits": lambda: _mean_plus_l4(sums["limits"] / samples, sums["limits4"] / samples),
        "formation_error": lambda: sums["formation_error"] / per_agent,
    }
    return {name: formed[name]() for name in names}


#: The clearance term sees each gate's walls this much (m) deeper on both sides of the gate plane.
#: Inside a thin wall the true distance points along the wall's normal (pushing a drone back and
#: forth as it flies through); a deeper wall makes it point to the opening, which is what the
#: shape must squeeze towards. Conservative: clear of the deeper walls is clear of the real ones.
GATE_DEPTH = 0.5


def penalty_environment(mission):
    """The mission's environment as the clearance term sees it: gates deepened by GATE_DEPTH."""
    env = mission.environment
    offset = len(env.spheres) + len(env.cylinders)
    rows = [k - offset for k, name in enumerate(mission.obstacle_names) if name.endswith("(gate)")]
    if not rows:
        return env
    boxes = np.array(env.boxes, dtype=np.float64)
    boxes[rows, mission.d] += GATE_DEPTH  # half extent along the gate's normal
    return dataclasses.replace(env, boxes=boxes)


def context(mission) -> Context:
    sc = dataclasses.replace(scene(mission), environment=jax.tree_util.tree_map(
        lambda x: jnp.asarray(x, jnp.result_type(float)), penalty_environment(mission)))
    return Context(config(mission), sc, mission.vehicle.radius, mission.comm_range, mission.horizon,
                   mission.vehicle.safety_margin + MARGIN_BUFFER)


def streamed_sums(ctx: Context, names: tuple[str, ...], plan, plan_batched: bool, extra=None, reducers=None,
                  const=None, const_axes=None, smoothing=None, initial_error=None, disturbance=None, events=None,
                  batch: int | None = None) -> dict:
    """Roll a batch out and reduce, per item, the sums of the named terms (:func:`sample_sums`)
    plus ``extra(sample)``'s contributions (reduced as ``reducers`` says), without storing a
    trajectory. Arguments as :func:`rhf_opt.scan.run_batch`; ``const`` (a dict, given to
    every sample as ``sample.const``, see :func:`rhf_opt.scan.integrate_streamed`) may hold
    ``"environment"``. Returns item-major arrays (B, ...)."""
    cfg = ctx.cfg
    prep = (jax.vmap(prepare, in_axes=(None, None, 0, None))(cfg, ctx.scene, plan, smoothing) if plan_batched
            else prepare(cfg, ctx.scene, plan, smoothing))
    aux = (jax.vmap(sample_inputs, in_axes=(None, None, 0, 0))(ctx, names, plan, prep) if plan_batched
           else sample_inputs(ctx, names, plan, prep))
    ref0 = prep.p_ref[:, 0] if plan_batched else prep.p_ref[0][None]
    p0 = ref0 + initial_error if initial_error is not None else jnp.broadcast_to(ref0, ((batch or ref0.shape[0]),) + ref0.shape[1:])

    def measure(s):
        return {**sample_sums(ctx, names, s), **({} if extra is None else extra(s))}

    dist = None if disturbance is None else jnp.moveaxis(disturbance, 0, -1)
    sums = integrate_streamed(cfg, ctx.scene.agent, prep, jnp.moveaxis(p0, 0, -1), measure, reducers or {}, aux, const or {},
                              const_axes, dist, plan_batched, events)
    return jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, -1, 0), sums)
