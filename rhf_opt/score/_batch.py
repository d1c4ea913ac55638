"""Evaluate many plans or many perturbed missions in one ``vmap``, sharded over the local devices
(:mod:`rhf_opt.score` ``_sharding``), their objective and summary numbers streamed through the
rollout's loop (no trajectory is stored)."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._persistent_jit import persistent_jit
from ..errors import MissionError
from ..mission._environment import Environment, signed_distance
from ..mission._load import as_mission
from ..mission._mission import Mission
from ..plan._check import check_plan
from ..plan._initial import initial_plan
from ..plan._plan import Plan, with_noop_switches
from ._context import Context, context, penalty_environment
from ._measures import distance, pair_distances
from ._objective import Objective, objective, streamed_sums, terms_from_sums
from ._sharding import BATCH, EVERY, layout


def stack(items):
    """Stack a list of pytrees of equal structure (plans, environments) along a new batch axis."""
    return jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *items)


def _same_segment_count(mission: Mission, plans: list[Plan]) -> list[Plan]:
    """The plans with as many segments each: a plan with fewer gets switches that change nothing
    (its last leaders and roles again), after its last blend has ended. Plans of different shape
    keyframe counts cannot share a batch (a clear error names the first that differs)."""
    for i, p in enumerate(plans):
        if len(p.shape_times) != len(plans[0].shape_times):
            raise MissionError(
                f"plans[{i}] has {len(p.shape_times)} shape keyframes and plans[0] "
                f"{len(plans[0].shape_times)}: plans in one batch need as many keyframes"
            )
    most = max(p.n_segments for p in plans)
    out = []
    for i, p in enumerate(plans):
        extra = most - p.n_segments
        if extra:
            st, tr = np.asarray(p.switch_times), np.asarray(p.transitions)
            settled = float(st[-1] + tr[-1]) if len(st) else 0.0
            if settled >= mission.horizon:
                raise MissionError(
                    f"plans[{i}]: has {p.n_segments} segments where others have {most}, and its last blend ends "
                    f"at {settled:.3g} s, past the horizon: no room for switches that change nothing; batch it apart"
                )
            p = with_noop_switches(p, np.linspace(settled, mission.horizon, extra + 2)[1:-1], mission.transition)
        out.append(p)
    return out


def _summary_sums(ctx: Context, s) -> dict:
    """One sample's contributions to the summary numbers of :func:`evaluate_batch` (one item)."""
    env = s.const["environment"]
    # no obstacles (known from the shapes): skip a reduction XLA would constant-fold at length
    empty = (
        all(x.shape[0] == 0 for x in (env.spheres, env.cylinders, env.boxes, env.hoops))
        and env.grid.size == 0
        and ctx.cfg.d == 2
    )
    last = s.j == ctx.cfg.steps
    return {
        "path_m": jnp.where(last, 0.0, distance(s.dp)),
        "min_pair": jnp.min(pair_distances(s.p, metric=ctx.metric, among=ctx.pairs)),
        "min_clearance": jnp.full((), jnp.inf, s.p.dtype) if empty else jnp.min(signed_distance(env, s.p)),
        "max_formation_error": jnp.max(s.err),
        "max_speed": jnp.max(distance(s.v)),
        "max_accel": jnp.max(distance(s.a)),
        "final_centre": jnp.where(last, jnp.mean(s.p, 0), 0.0),
        # (W,): the centre's closest approach to each waypoint, in any order
        "waypoint_distance": distance(jnp.mean(s.p, 0) - ctx.scene.waypoints),
    }


_SUMMARY_REDUCERS = {
    "path_m": "sum",
    "min_pair": "min",
    "min_clearance": "min",
    "max_formation_error": "max",
    "max_speed": "max",
    "max_accel": "max",
    "final_centre": "sum",
    "waypoint_distance": "min",
}


def batch_scores(
    ctx: Context,
    objective: Objective,
    plan,
    *,
    plan_axis: int | None,
    smoothing=None,
    initial_error=None,
    disturbance=None,
    environment=None,
    environment_batched: bool = False,
    batch: int | None = None,
) -> dict:
    """Roll out and score a batch without storing its trajectories (pure; trace it).

    The objective's terms and the summary numbers are accumulated sample by sample inside the
    rollout's loop (:func:`rhf_opt.simulation.integrate_streamed`); arguments as
    :func:`rhf_opt.simulation.run_rollout_batch`, plus ``environment`` (the penalty
    environment, with a leading batch axis if ``environment_batched``). Returns (B,) arrays:
    ``objective``, ``term_<name>`` and the summary numbers of :func:`evaluate_batch`.
    """
    names = objective.names
    environment = ctx.scene.environment if environment is None else environment
    sums = streamed_sums(
        ctx,
        names,
        plan,
        plan_axis=plan_axis,
        extra=functools.partial(_summary_sums, ctx),
        reducers=_SUMMARY_REDUCERS,
        const={"environment": environment},
        const_axes={"environment": 0 if environment_batched else None},
        smoothing=smoothing,
        initial_error=initial_error,
        disturbance=disturbance,
        batch=batch,
    )

    def one(plan, sums):
        terms = terms_from_sums(ctx, names, plan, sums)
        out = {f"term_{k}": v for k, v in terms.items()}
        out.update(
            objective=objective.total(terms),
            path_length_spread_m=jnp.max(sums["path_m"]) - jnp.min(sums["path_m"]),
            min_separation_m=sums["min_pair"] - 2 * ctx.radius,
            min_clearance_m=sums["min_clearance"] - ctx.radius,
            max_formation_error_m=sums["max_formation_error"],
            max_speed_mps=sums["max_speed"],
            max_accel_mps2=sums["max_accel"],
            final_error_m=distance(sums["final_centre"] - ctx.scene.waypoints[-1]),
            max_waypoint_distance_m=jnp.max(sums["waypoint_distance"]),
        )
        return out

    return jax.vmap(one, in_axes=(plan_axis, 0))(plan, sums)


@functools.partial(persistent_jit, static_argnames=("axes", "soft", "mesh"))
def _batched(axes, soft, mesh, ctx, objective, plan, initial_error, disturbance, environment, smoothing):
    # the context's numbers, the weights' values and the scene's gains and limits are traced: a
    # mission that differs in them only does not recompile
    plan_axis, ie_axis, dist_axis, env_axis = axes

    def local(ctx, objective, plan, initial_error, disturbance, environment, smoothing):
        # each device scores its own slice of the batch (shard_map: no cross-device traffic)
        batch = jax.tree_util.tree_leaves(environment)[0].shape[0] if env_axis == 0 else None
        return batch_scores(
            ctx,
            objective,
            plan,
            plan_axis=plan_axis,
            smoothing=smoothing if soft else None,
            initial_error=initial_error,
            disturbance=disturbance,
            environment=environment,
            environment_batched=env_axis == 0,
            batch=batch,
        )

    spec = lambda axis: BATCH if axis == 0 else EVERY  # noqa: E731
    in_specs = (EVERY, EVERY, spec(plan_axis), spec(ie_axis), spec(dist_axis), spec(env_axis), EVERY)
    return jax.shard_map(local, mesh=mesh, in_specs=in_specs, out_specs=BATCH, check_vma=False)(
        ctx, objective, plan, initial_error, disturbance, environment, smoothing
    )


def evaluate_batch(
    mission: Mission,
    plans=None,
    *,
    initial_errors=None,
    disturbances=None,
    environments: Environment | None = None,
    switch_smoothing: float | None = None,
    dtype=None,
) -> dict[str, np.ndarray]:
    """Roll out and score a batch in one vmapped, sharded, jit-compiled call.

    Args:
        mission: the mission.
        plans: one :class:`Plan` (shared by the batch), a list of plans (of as many shape
            keyframes; fewer segments are padded with switches that change nothing), or a Plan
            whose every leaf has a leading batch axis (see :func:`stack`). Default: the
            mission's initial plan.
        initial_errors: (B, n, d) initial position errors.
        disturbances: (B, steps, n, d) acceleration disturbances.
        environments: an Environment whose arrays have a leading batch axis (e.g. random forests
            of equal size, see :func:`stack`).
        switch_smoothing: as in :func:`rhf_opt.rollout`.
        dtype: floating dtype of the computation (default JAX's default float; float32 halves the
            memory of large batches).

    Returns:
        NumPy arrays of shape (B,): ``objective``, ``term_<name>`` for every weighted term,
        ``path_length_spread_m``, ``min_separation_m``, ``min_clearance_m`` (gates counted as the
        objective sees them, GATE_DEPTH deeper), ``max_formation_error_m``, ``max_speed_mps``,
        ``max_accel_mps2``, ``final_error_m``, ``max_waypoint_distance_m`` (the centre's closest
        approach to its worst-served waypoint).
    """
    mission = as_mission(mission)
    dtype = dtype or jnp.result_type(float)
    if plans is None:
        plans = initial_plan(mission)
    if isinstance(plans, (list, tuple)):
        if not plans:
            raise MissionError("plans: the list of plans is empty")
        plans = stack(_same_segment_count(mission, [check_plan(mission, p) for p in plans]))
        plan_axis = 0
    elif np.ndim(plans.waypoint_times) == 2:
        plan_axis = 0
        for b in range(np.shape(plans.waypoint_times)[0]):
            check_plan(mission, jax.tree_util.tree_map(lambda x, b=b: np.asarray(x)[b], plans))
    else:
        plans, plan_axis = check_plan(mission, plans), None
    sizes = {}
    if plan_axis == 0:
        sizes["plans"] = np.shape(plans.waypoint_times)[0]
    n, d, steps = mission.n, mission.d, mission.steps
    arrays = {}
    for name, value, shape in (
        ("initial_errors", initial_errors, (n, d)),
        ("disturbances", disturbances, (steps, n, d)),
    ):
        if value is None:
            arrays[name] = None
            continue
        a = np.asarray(value, dtype=np.float64)
        if a.ndim != len(shape) + 1 or a.shape[1:] != shape:
            raise MissionError(f"{name}: expected shape (B,) + {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise MissionError(f"{name}: contains non-finite values")
        arrays[name], sizes[name] = a, a.shape[0]
    env = penalty_environment(mission)
    if environments is not None:
        batch_env = np.shape(environments.cylinders)[0]
        for f in dataclasses.fields(Environment):
            got, ref = np.shape(getattr(environments, f.name)), np.shape(getattr(env, f.name))
            if len(got) != len(ref) + 1 or got[0] != batch_env or got[2:] != ref[1:]:
                raise MissionError(f"environments.{f.name}: expected shape (B, count) + {ref[1:]}, got {got}")
        sizes["environments"], env = batch_env, environments
    if not sizes:
        raise MissionError(
            "evaluate_batch: nothing is batched; pass several plans, initial_errors, disturbances or environments"
        )
    if len(set(sizes.values())) != 1:
        raise MissionError(f"evaluate_batch: batch sizes disagree: {sizes}")
    batch = next(iter(sizes.values()))

    lay = layout(batch)
    put = functools.partial(_put, lay, dtype)
    dev_plan = _device_plan(lay, plans, plan_axis == 0, dtype)
    dev_env = jax.tree_util.tree_map(lambda x: put(x, environments is not None), env)
    ie, dist = put(arrays["initial_errors"], True), put(arrays["disturbances"], True)
    axes = (plan_axis, None if ie is None else 0, None if dist is None else 0, 0 if environments is not None else None)
    ctx = lay.replicated(context(mission, dtype))
    weights = lay.replicated(objective(mission, dtype))
    smoothing = jnp.asarray(1.0 if switch_smoothing is None else switch_smoothing, dtype)
    out = _batched(axes, switch_smoothing is not None, lay.mesh, ctx, weights, dev_plan, ie, dist, dev_env, smoothing)
    return lay.unpadded(out)


def _put(lay, dtype, x, batched: bool, integer: bool = False):
    if x is None:
        return None
    kind = jnp.int32 if integer else dtype
    return lay.batched(x, kind) if batched else lay.replicated(x, kind)


def _device_plan(lay, plans, batched: bool, dtype) -> Plan:
    """A plan (or a batch of them) laid over the devices: times in ``dtype``, indices int32."""
    return Plan(
        *(
            _put(lay, dtype, getattr(plans, f.name), batched, f.name in ("leaders", "perms"))
            for f in dataclasses.fields(Plan)
        )
    )


#: The memory one scoring call may give its plans' per-sample arrays (the references and the
#: loop's input slab, steps x n x (4 d + 2 n_l + 1) numbers a plan, about twice that with XLA's
#: temporaries). A batch needing more is scored in equal chunks that fit: the work is the same
#: (a chunk of 40 plans of 200 drones scores as fast per plan as 160 at once, measured) and the
#: peak memory stays bounded as the swarm grows.
SCORE_MEMORY_BYTES = 1 << 30


def chunk_size(mission: Mission, size: int, dtype) -> int:
    """How many plans of ``mission`` one scoring call of a batch of ``size`` holds: ``size``, or
    equal chunks within :data:`SCORE_MEMORY_BYTES` (at least one plan per device)."""
    per_plan = 2 * mission.steps * mission.n * (4 * mission.d + 2 * mission.n_leaders + 1) * np.dtype(dtype).itemsize
    fits = max(len(jax.devices()), SCORE_MEMORY_BYTES // per_plan)
    return -(-size // -(-size // fits))  # ceil(size / chunks) for the fewest chunks that fit


class PlanScorer:
    """Hard-switch scores of batches of plans, ``size`` at a time: one compiled call for any
    number of plans (the last chunk padded), shared by every caller of the same mission shape and
    size (the beam search and the population search). ``size`` shrinks to :func:`chunk_size`
    where a call of ``size`` plans would pass :data:`SCORE_MEMORY_BYTES`. It validates nothing:
    its plans come from :func:`rhf_opt.plan.check_plan` or from the optimizer's own
    parametrization.

    ``scorer(plans)`` takes a :class:`Plan` whose every leaf has a leading axis (m, ...) and
    returns the (m,) NumPy arrays of :func:`evaluate_batch`."""

    def __init__(self, mission: Mission, size: int, dtype=None):
        self.dtype = dtype or jnp.result_type(float)
        self.size = chunk_size(mission, size, self.dtype)
        self.lay = layout(self.size)
        self.ctx = self.lay.replicated(context(mission, self.dtype))
        self.weights = self.lay.replicated(objective(mission, self.dtype))
        self.env = self.lay.replicated(penalty_environment(mission), self.dtype)
        self.smoothing = jnp.asarray(1.0, self.dtype)

    def __call__(self, plans: Plan) -> dict[str, np.ndarray]:
        plans = jax.tree_util.tree_map(np.asarray, plans)  # sliced and padded on the host
        m = int(plans.waypoint_times.shape[0])
        parts = []
        for start in range(0, m, self.size):
            chunk = jax.tree_util.tree_map(lambda x, s=start: _padded(x[s : s + self.size], self.size), plans)
            dev = _device_plan(self.lay, chunk, True, self.dtype)
            out = _batched((0, None, None, None), False, self.lay.mesh, self.ctx, self.weights, dev, None, None,
                           self.env, self.smoothing)  # fmt: skip
            parts.append(self.lay.unpadded(out))
        return {k: np.concatenate([p[k] for p in parts])[:m] for k in parts[0]}


def _padded(x, size: int):
    """``x`` (m, ...) with its last row repeated up to ``size`` rows."""
    pad = size - x.shape[0]
    return x if pad == 0 else np.concatenate([x, np.repeat(x[-1:], pad, axis=0)])
