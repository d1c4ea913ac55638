"""Rollouts: a plan flown by the agent model on the mission's grid, one or a batch, as pure
functions (trace them) and as the validated, jit-compiled :func:`rollout`."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._persistent_jit import persistent_jit
from ..errors import MissionError
from ..mission._load import as_mission
from ..mission._mission import Mission
from ..mission._scene import Config, Scene, config, scene
from ..plan._check import as_plan
from ..plan._plan import Plan, as_arrays
from ..plan._references import References, references
from ._loop import Events
from ._stored import integrate
from ._trajectory import Trajectory


def trajectory(cfg: Config, refs: References, plan: Plan, out) -> Trajectory:
    """Assemble one item's :class:`Trajectory` from its :func:`integrate` output (p, v, a, err)."""
    p, v, a, err = out
    seg = refs.seg
    mask = refs.weights @ refs.masks
    return Trajectory(
        refs.t, p, v, a, refs.p_ref, refs.v_ref, mask, plan.perms[seg], seg, refs.heading, refs.shape, err
    )


def run_rollout(
    cfg: Config,
    sc: Scene,
    plan: Plan,
    smoothing=None,
    initial_error=None,
    disturbance=None,
    events: Events | None = None,
) -> Trajectory:
    """One rollout as a pure function (trace it under ``jit``/``grad``; see :func:`run_rollout_batch`
    to batch).

    Args:
        cfg: static configuration (:func:`rhf_opt.mission.config`).
        sc: mission arrays (:func:`rhf_opt.mission.scene`).
        plan: the plan (validated).
        smoothing: ``None`` for hard switches, else the logistic width (seconds) of role blending.
        initial_error: (n, d) offset of the initial positions from the references.
        disturbance: (steps, n, d) acceleration disturbance (wind gusts).
        events: agent failures and communication dropouts (:class:`Events`, (steps, n) each).
    """
    refs = references(cfg, sc, plan, smoothing)
    p0 = refs.p_ref[0] if initial_error is None else refs.p_ref[0] + initial_error
    return trajectory(cfg, refs, plan, integrate(cfg, sc.agent, refs, p0, disturbance, events=events))


def batch_references(cfg: Config, sc: Scene, plan: Plan, *, plan_axis: int | None, smoothing=None) -> References:
    """The references of a batch of plans (every leaf with a leading batch axis: ``plan_axis``
    0) or of one plan shared by the batch (``plan_axis`` None), as ``jax.vmap``'s ``in_axes``."""
    if plan_axis == 0:
        return jax.vmap(references, in_axes=(None, None, 0, None))(cfg, sc, plan, smoothing)
    return references(cfg, sc, plan, smoothing)


def initial_positions(refs: References, *, plan_axis: int | None, initial_error=None, batch: int | None = None):
    """The batch's initial positions (B, n, d): the references' at t = 0 plus ``initial_error``
    (B, n, d); ``batch`` gives B when neither the plans nor the errors are batched."""
    ref0 = refs.p_ref[:, 0] if plan_axis == 0 else refs.p_ref[0][None]
    if initial_error is not None:
        return ref0 + initial_error
    return jnp.broadcast_to(ref0, ((batch or ref0.shape[0]),) + ref0.shape[1:])


def run_rollout_batch(
    cfg: Config,
    sc: Scene,
    plan: Plan,
    *,
    plan_axis: int | None,
    smoothing=None,
    initial_error=None,
    disturbance=None,
    batch: int | None = None,
    events: Events | None = None,
) -> Trajectory:
    """Many rollouts in one batch-last loop; returns a Trajectory with a leading batch axis.

    ``plan`` has a leading batch axis on every leaf if ``plan_axis`` is 0 (None: one plan for all); ``initial_error``
    (B, n, d), ``disturbance`` (B, steps, n, d) and ``events`` ((B, steps, n) each) are batched
    when given. ``batch`` gives B when no argument is batched (the same rollout B times, e.g. to
    score B environments).
    """
    refs = batch_references(cfg, sc, plan, plan_axis=plan_axis, smoothing=smoothing)
    p0 = initial_positions(refs, plan_axis=plan_axis, initial_error=initial_error, batch=batch)
    dist = None if disturbance is None else jnp.moveaxis(disturbance, 0, -1)
    out = integrate(cfg, sc.agent, refs, jnp.moveaxis(p0, 0, -1), dist, plan_axis=plan_axis, events=events)
    out = tuple(jnp.moveaxis(x, -1, 0) for x in out)
    return jax.vmap(lambda pr, pl, o: trajectory(cfg, pr, pl, o), in_axes=(plan_axis, plan_axis, 0))(refs, plan, out)


@functools.partial(persistent_jit, static_argnames=("cfg", "soft"))
def _run_jit(cfg, sc, plan, smoothing, initial_error, disturbance, soft):
    return run_rollout(cfg, sc, plan, smoothing if soft else None, initial_error, disturbance)


def rollout(
    mission: Mission, plan: Plan, *, switch_smoothing: float | None = None, initial_error=None, disturbance=None
) -> Trajectory:
    """Roll ``plan`` out on ``mission`` (validated first); jit-compiled, cached per mission shape.

    ``switch_smoothing``: ``None`` (hard switches) or the logistic width in seconds of the role
    blending around each switch time (e.g. 0.1), which makes the result differentiable in the
    switch times. Returns a :class:`Trajectory` of JAX arrays.
    """
    mission = as_mission(mission)
    plan = as_plan(plan, mission)
    if switch_smoothing is not None and not (np.isfinite(switch_smoothing) and switch_smoothing > 0):
        raise MissionError(f"switch_smoothing = {switch_smoothing!r} must be None or a positive number of seconds")
    cfg, sc = config(mission), scene(mission)
    dtype = sc.nominal.dtype
    ie = None if initial_error is None else _checked(initial_error, (mission.n, mission.d), "initial_error", dtype)
    dist = (
        None
        if disturbance is None
        else _checked(disturbance, (mission.steps, mission.n, mission.d), "disturbance", dtype)
    )
    smoothing = jnp.asarray(1.0 if switch_smoothing is None else switch_smoothing, dtype)
    return _run_jit(cfg, sc, as_arrays(plan, dtype), smoothing, ie, dist, switch_smoothing is not None)


def _checked(x, shape, name, dtype):
    a = np.asarray(x, dtype=np.float64)
    if a.shape != shape:
        raise MissionError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise MissionError(f"{name}: contains non-finite values")
    return jnp.asarray(a, dtype)
