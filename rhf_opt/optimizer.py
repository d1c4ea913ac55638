"""Solving the paper's eq. (8): choose leader sets, roles, the affine maneuver and switch times.

``optimize(mission, method)`` runs one of three methods through the same machinery, so their
comparison is fair:

* ``fixed`` (Zhao 2018's leader-follower affine formation): one leader set (the front of the
  shape) and one role assignment for the whole mission, flying the nominal shape (or the
  mission's keyframes); only the route timing is fitted.
* ``heuristic``: reorganize at every turn waypoint; the new leaders are the agents furthest ahead
  along the new direction of travel at that moment (the only public implementation of the idea);
  roles are not relabelled; nominal shape, fitted timing.
* ``optimized``: a beam search over role permutations (the shape's affine symmetries), leader
  sets and "no change" at each turn, candidates scored together in one batched rollout and seeded
  with the other two methods' schedules; then the continuous phase from several starts (the best
  beam schedules and both baselines' plans): route timing, shape keyframes, switch times anywhere
  along the route and blend times. The plan returned is the best feasible one by the
  hard-switch objective, so it is never worse than either baseline.

Every discrete candidate is a viable leader set and a symmetry of the shape whose relabelling
blend keeps the shape and fits the vehicles' speed, so det(Omega_FF) > 0 (1 in the power-centric
topology) and r in A(r_o) hold by construction; both are checked again on the result.

The continuous phase is Adam through the rollout with smoothed switches (width
``SWITCH_SMOOTHING``) on an augmented Lagrangian of the safety constraints (separation,
clearance, vehicle limits, arrival within the horizon): the multipliers are updated after each of
``AL_PHASES`` phases and the penalty grows tenfold; then an L-BFGS polish. Keyframes are
``R(a) diag(s) R(b)`` with ``s`` within ``[maneuver] scale`` (:mod:`rhf_opt.shape_keys`). Every
result is checked hard (:mod:`rhf_opt.constraints`): ``Result.feasible`` and ``violations``.
Everything a fit compiles is keyed on the mission's shape, so every method and every start on a
mission share one compilation.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import math
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import scipy.optimize
from jax.flatten_util import ravel_pytree

from . import runtime, shape_keys
from .affine import fit_affine
from .batch import evaluate_batch
from .errors import MissionError
from .formation import Formation
from .flight_metrics import metrics as hard_metrics
from .measures import det_omega_ff
from .mission import Mission
from .objectives import Context, active_terms, context, terms_of
from .plan import Plan, _relabelling, blend_keeps_shape, initial_plan, keyframe_anchors, validate_plan
from .references import plan_references
from .scan import run as run_rollout
from .scene import Config, Scene, as_device_plan, config
from .topology import front_leader_sets, greedy_leaders, viable_role_permutations

METHODS = ("fixed", "heuristic", "optimized")
#: Adam iterations per continuous fit (the CLI's --iterations default).
DEFAULT_ITERATIONS = 100
#: Logistic width (s) of the role blending used for gradients; results use hard switches.
SWITCH_SMOOTHING = 0.2
#: The safety constraints of the augmented Lagrangian (objective terms; "late" is the arrival
#: after the horizon).
CONSTRAINTS = ("separation", "clearance", "limits", "late")
#: Phases of the augmented Lagrangian; after each, multipliers += penalty * violation and the
#: penalty grows by PENALTY_GROWTH (from INITIAL_PENALTY, per unit violation squared).
AL_PHASES = 3
INITIAL_PENALTY = 100.0
PENALTY_GROWTH = 10.0
#: A constraint counts as met inside a fit when its violation measure is below this (m, m/s, s).
VIOLATION_TOL = 1e-3
#: L-BFGS iterations of the final polish (at most twice as many evaluations).
POLISH_ITERATIONS = 20
#: Adam stops early once the constraints are met and the hard objective has not improved by a
#: relative STALL_TOL for STALL_ITERATIONS iterations.
STALL_ITERATIONS = 30
STALL_TOL = 1e-3
#: Best beam schedules the continuous phase starts from (besides both baselines).
BEAM_STARTS = 2
#: Shortest relabelling blend (s) the optimizer may choose.
MIN_TRANSITION = 0.5
#: Switches stay this many legs (in fractional waypoint index) away from the route's ends.
SWITCH_EDGE = 0.05
#: Fits run this many at a time (the two baselines, then the beam starts): a rollout's scan is
#: one thread, so two fits side by side use both cores (lattice50: 13.4 -> 10.3 s for a pair of
#: fits). Each fit is independent and deterministic, so the results do not depend on it.
FIT_THREADS = 2


@dataclasses.dataclass(frozen=True)
class Result:
    """What :func:`optimize` returns. ``history`` has one dict per optimizer iteration;
    ``interrupted_in`` names the phase a Ctrl-C stopped ("search": the plan is the fixed
    baseline; "continuous": the best plan so far; "evaluation"), or None. ``feasible`` is
    ``metrics["feasible"]``: every safety constraint holds with the mission's margin (what
    fails is in ``metrics["violations"]``)."""

    method: str
    plan: Plan
    trajectory: Any
    metrics: dict
    history: list
    interrupted_in: str | None = None

    @property
    def interrupted(self) -> bool:
        return self.interrupted_in is not None

    @property
    def feasible(self) -> bool:
        return bool(self.metrics["feasible"])


# ----------------------------------------------------------------------------------------------
# Discrete schedules


def turn_waypoints(mission: Mission) -> list[int]:
    """Interior waypoints where the route turns, sharpest first, at most ``max_reorganizations``,
    returned in route order."""
    w = mission.waypoints[:, :2]
    legs = np.diff(w, axis=0)
    angles = []
    for k in range(1, len(w) - 1):
        a, b = legs[k - 1], legs[k]
        cos = a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-12)
        angles.append((np.arccos(np.clip(cos, -1, 1)), k))
    chosen = [k for ang, k in sorted(angles, reverse=True) if ang > np.radians(10)][: mission.max_reorganizations]
    return sorted(chosen)


def _leg_direction(mission: Mission, k: int) -> np.ndarray:
    v = mission.waypoints[k + 1, :2] - mission.waypoints[k, :2]
    return v / np.linalg.norm(v)


def _switch_times(mission: Mission, times: np.ndarray, turns: list[int]) -> np.ndarray:
    # centre the relabelling blend on the turn's apex, where the heading turns fastest
    return np.array([times[k] - 0.5 * mission.transition for k in turns])


def _scheduled(mission: Mission, base: Plan, switch, leaders, perms) -> Plan:
    """``base`` with these switches (blended over the mission's transition), leader sets and roles."""
    return dataclasses.replace(base, switch_times=np.asarray(switch, dtype=np.float64),
                               transitions=np.full(len(switch), mission.transition),
                               leaders=np.sort(np.asarray(leaders, dtype=np.int32), axis=1),
                               perms=np.asarray(perms, dtype=np.int32))


def fixed_plan(mission: Mission) -> Plan:
    """One segment, the mission's initial leaders or the front of the shape, identity roles."""
    return initial_plan(mission, switch_times=[], leaders=[mission.initial_leaders] if mission.initial_leaders else None,
                        perms=[list(range(mission.n))])


def heuristic_plan(mission: Mission) -> Plan:
    """Reorganize at each turn: leaders = furthest ahead along the new leg at the switch time."""
    turns = turn_waypoints(mission)
    base = fixed_plan(mission)
    if not turns:
        return base
    switch = _switch_times(mission, base.waypoint_times, turns)
    probe = _padded(mission, base)
    refs = plan_references(mission, probe).p_ref
    leaders = [base.leaders[0]]
    for k, s in zip(turns, switch):
        pos = refs[int(round(s / mission.dt))]
        leaders.append(greedy_leaders(mission.nominal, mission.n_leaders, pos[:, :2] @ _leg_direction(mission, k)))
    return _scheduled(mission, base, switch, leaders, probe.perms)


def _padded(mission: Mission, plan: Plan) -> Plan:
    """A one-segment plan as one segment per turn with switches that change nothing, so that every
    method's plan has the same shapes (one compilation) and the optimizer may keep a segment."""
    turns = turn_waypoints(mission)
    if plan.n_segments != 1 or not turns:
        return plan
    k = len(turns) + 1
    return _scheduled(mission, plan, _switch_times(mission, plan.waypoint_times, turns),
                      np.repeat(plan.leaders, k, 0), np.repeat(plan.perms, k, 0))


def collapse(plan: Plan) -> Plan:
    """Drop the switches that keep the leader set and the roles (they change nothing)."""
    leaders, perms = np.asarray(plan.leaders), np.asarray(plan.perms)
    keep = [k for k in range(1, plan.n_segments)
            if not (np.array_equal(leaders[k], leaders[k - 1]) and np.array_equal(perms[k], perms[k - 1]))]
    seg = [0] + keep
    return dataclasses.replace(plan, switch_times=np.asarray(plan.switch_times)[[k - 1 for k in keep]],
                               transitions=np.asarray(plan.transitions)[[k - 1 for k in keep]],
                               leaders=leaders[seg], perms=perms[seg])


def _turn_angle(mission: Mission, k: int) -> float:
    """Signed horizontal turn (rad) at interior waypoint k."""
    a = mission.waypoints[k, :2] - mission.waypoints[k - 1, :2]
    b = mission.waypoints[k + 1, :2] - mission.waypoints[k, :2]
    return math.atan2(a[0] * b[1] - a[1] * b[0], a @ b)


def _blend_fits(mission: Mission, prev, new, turn: float, longest: float | None = None) -> bool:
    """Whether the relabelling from roles ``prev`` to ``new`` at a turn of ``turn`` rad keeps
    the shape (:func:`rhf_opt.plan.blend_keeps_shape`) and the vehicles' speed: an agent moves
    from its old slot to its new one within ``longest`` seconds (the longest blend the optimizer
    may choose there; default the mission's transition) on top of cruising, worst case in the
    same direction (a smoothstep's peak speed is 1.5x its mean); a rotation about the vertical
    is an arc, less what the turn itself absorbs."""
    if tuple(prev) == tuple(new):
        return True
    q = _relabelling(prev, new)
    r = mission.nominal
    if not blend_keeps_shape(r, q):
        return False
    t, _, _ = fit_affine(r[q], r)
    radius = np.linalg.norm(r[:, :2], axis=1).max()
    angle = math.atan2(t[1, 0], t[0, 0])
    rigid = np.allclose(t[:2, :2].T @ t[:2, :2], np.eye(2), atol=1e-9) and (mission.d == 2 or np.allclose(t[2], [0, 0, 1], atol=1e-9))
    if rigid:
        residual = angle if mission.maneuver == "free" else min(abs(_wrap(angle - turn)), abs(_wrap(angle + turn)))
        travel = abs(residual) * radius
    else:
        travel = float(np.linalg.norm(r[list(new)] - r[list(prev)], axis=1).max())
    blend = max(mission.transition, longest or 0.0)
    return mission.cruise_speed + 1.5 * travel / blend <= mission.vehicle.max_speed


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _candidates(mission: Mission, perms: list, per_perm: int = 2):
    """(perm, leaders) options for a segment: for each symmetry, the best front leader sets
    (greedy front selection: at most ``per_perm`` per symmetry, never an enumeration)."""
    out = []
    for perm in perms:
        r = mission.nominal[list(perm)]
        # nominal +x is the front (heading-aligned frame); the runner-up drops the weakest leader
        out += [(tuple(perm), lead) for lead in front_leader_sets(r, mission.n_leaders, r[:, 0], per_perm)]
    return out


def beam_search(mission: Mission, seeds: list[Plan], beam: int = 4, progress=None, keep: int = 1,
                stop=None) -> tuple[list[Plan], list]:
    """Choose (permutation, leaders) at each turn, or no change, by beam search over batched hard
    rollouts; returns the ``keep`` best schedules (best first) and a log per stage.

    Candidates per stage: ``beam`` x (options + 1), options being at most two leader sets per
    symmetry of the shape (linear in n), filtered by :func:`_blend_fits`; ``seeds`` (plans with one
    segment per turn) join every stage. ``stop()`` turning True raises KeyboardInterrupt between
    stages."""
    turns = turn_waypoints(mission)
    base = _padded(mission, fixed_plan(mission))
    if not turns:
        return [base], []
    switch = _switch_times(mission, base.waypoint_times, turns)
    k_count = len(turns) + 1
    perms = [p for p in viable_role_permutations(mission.nominal) if blend_keeps_shape(mission.nominal, p)]
    options = _candidates(mission, perms)
    start = [(tuple(base.perms[0]), tuple(base.leaders[0]))] + [(p, l) for p, l in options if p == tuple(range(mission.n))]
    legs = np.diff(base.waypoint_times)
    # a blend may take up to half the shorter leg beside its turn (the continuous phase chooses it)
    longest = [0.5 * min(legs[k - 1], legs[k]) for k in turns]
    fits = functools.lru_cache(maxsize=None)(
        lambda a, b, stage: _blend_fits(mission, a, b, _turn_angle(mission, turns[stage - 1]), longest[stage - 1]))

    def make(schedule):
        sched = list(schedule) + [schedule[-1]] * (k_count - len(schedule))
        return _scheduled(mission, base, switch, [s[1] for s in sched], [s[0] for s in sched])

    seed_scheds = [[(tuple(p), tuple(l)) for p, l in zip(s.perms, s.leaders)] for s in seeds if s.n_segments == k_count]
    beams = [[opt] for opt in dict.fromkeys(start)]
    log = []
    size = beam * (len(options) + 1) + len(seed_scheds)
    for stage in range(1, k_count):
        if stop is not None and stop():
            raise KeyboardInterrupt
        grown = [b + [opt] for b in beams for opt in [b[-1]] + options if fits(b[-1][0], opt[0], stage)]
        cands = list({tuple(c): c for c in grown + [s[: stage + 1] for s in seed_scheds]}.values())
        # one batch size for every stage: a single compilation of the batched rollout
        plans = [make(c) for c in cands] + [make(cands[0])] * (size - len(cands))
        scores = evaluate_batch(mission, plans)["objective"][: len(cands)]
        order = np.argsort(scores, kind="stable")
        beams = [cands[i] for i in order[:max(beam, keep)]]
        log.append({"stage": stage, "candidates": len(cands), "best_objective": float(scores[order[0]])})
        if progress is not None:
            progress(f"beam stage {stage}/{k_count - 1}: {len(cands)} candidates, best {scores[order[0]]:.4f}")
    return [make(b) for b in beams[:keep]], log


# ----------------------------------------------------------------------------------------------
# Continuous optimization


class _Static(NamedTuple):
    """What shapes a fit's compiled functions (hashable): one compilation per mission shape."""

    cfg: Config
    names: tuple[str, ...]  # the weighted terms of the objective
    constrained: tuple[str, ...]  # the constraint terms evaluated (CONSTRAINTS less "late" and no-ops)
    shaped: bool  # the shape keyframes are variables
    anchors: tuple[float, ...] | None  # keyframes at these fractional waypoint indices (None: prescribed times)
    switched: bool  # the plan has switches


class _Data(NamedTuple):
    """A fit's traced inputs: changing any of them (weights, multipliers, which variables are
    free) does not recompile."""

    base: Plan
    scene: Scene
    radius: jax.Array
    comm_range: jax.Array
    horizon: jax.Array
    margin: jax.Array
    weights: tuple  # one per _Static.names
    scale: jax.Array  # (2,): bounds on the keyframes' singular values
    multipliers: jax.Array  # (C,), C = len(_Static.constrained) + 1
    penalties: jax.Array  # (C,)
    free: jax.Array  # (2,): 1 where the shape / the switches are variables, 0 where held


def _held(x, free):
    """``x`` with its gradient multiplied by ``free`` (0 holds a variable, same value)."""
    return jax.tree_util.tree_map(lambda v: free * v + (1 - free) * jax.lax.stop_gradient(v), x)


def _unpack(theta: dict, data: _Data, st: _Static) -> Plan:
    """Plan from parameters: leg durations by softplus; keyframes by :mod:`rhf_opt.shape_keys`;
    switch times as increasing fractional waypoint indices (a softmax of gaps, so a switch may sit
    anywhere along the route and stays put on its leg as the timing changes); blends by softplus."""
    base = data.base
    dur = jax.nn.softplus(theta["legs"]) + 0.05
    times = jnp.concatenate([jnp.zeros(1, dur.dtype), jnp.cumsum(dur)])
    plan = dataclasses.replace(base, waypoint_times=times)
    if st.shaped:
        keys = shape_keys.keys(_held(theta["keys"], data.free[0]), data.scale)
        at = base.shape_times if st.anchors is None else jnp.interp(jnp.asarray(st.anchors, times.dtype),
                                                                    jnp.arange(times.shape[0], dtype=times.dtype), times)
        plan = dataclasses.replace(plan, shape_keys=keys, shape_times=at)
    if st.switched:
        w = times.shape[0]
        frac = jnp.cumsum(jax.nn.softmax(_held(theta["switch"], data.free[1])))[:-1]
        index = SWITCH_EDGE + (w - 1 - 2 * SWITCH_EDGE) * frac
        plan = dataclasses.replace(plan, switch_times=jnp.interp(index, jnp.arange(w, dtype=times.dtype), times),
                                   transitions=MIN_TRANSITION + jax.nn.softplus(_held(theta["blend"], data.free[1])))
    return plan


def _measures(plan, traj, data: _Data, st: _Static):
    """The objective J and the violation measures g (C,) (m, m/s, s; 0 when the constraint holds)."""
    ctx = Context(st.cfg, data.scene, data.radius, data.comm_range, data.horizon, data.margin)
    terms = terms_of(ctx, tuple(dict.fromkeys(st.names + st.constrained)), plan, traj)
    j = sum(w * terms[n] for n, w in zip(st.names, data.weights))
    eps = 1e-6  # sqrt of a squared shortfall, smooth at 0
    g = [jnp.sqrt(terms[c] + eps * eps) - eps for c in st.constrained]
    return j, jnp.stack(g + [jax.nn.relu(plan.waypoint_times[-1] - data.horizon + 0.25)])


def _loss(theta, data: _Data, st: _Static, smoothing):
    """Augmented Lagrangian: the objective plus sum_c (lambda_c g_c + mu_c g_c^2 / 2) of the
    violation measures g_c. Returns (value, (J, g))."""
    plan = _unpack(theta, data, st)
    j, g = _measures(plan, run_rollout(st.cfg, data.scene, plan, smoothing), data, st)
    return j + jnp.sum(data.multipliers * g + 0.5 * data.penalties * g * g), (j, g)


@functools.partial(jax.jit, static_argnums=(2,))
def _scored(plan: Plan, data: _Data, st: _Static):
    """Hard-switch rollout, J and g of a plan: the one compiled scorer of a mission shape (fits'
    checkpoints, the heuristic's references, every result)."""
    traj = run_rollout(st.cfg, data.scene, plan)
    return (traj, *_measures(plan, traj, data, st))


_unpacked = jax.jit(_unpack, static_argnums=(2,))


@functools.partial(jax.jit, static_argnums=(2,))
def _value_and_grad(theta, data, st):
    return jax.value_and_grad(_loss, has_aux=True)(theta, data, st, SWITCH_SMOOTHING)


_ADAM = optax.scale_by_adam()


@jax.jit
def _adam_step(theta, state, grad, learning_rate):
    updates, state = _ADAM.update(grad, state, theta)
    return jax.tree_util.tree_map(lambda t, u: t - learning_rate * u, theta, updates), state


def _static(mission: Mission, plan: Plan) -> _Static:
    env = mission.environment
    obstacles = env.n_obstacles > 0 or mission.d == 3  # 3D: the floor and ceiling
    constrained = tuple(c for c in CONSTRAINTS if c != "late" and (c != "clearance" or obstacles))
    anchors = None if mission.keyframes else tuple(keyframe_anchors(mission).tolist())
    return _Static(config(mission), active_terms(mission.weights), constrained, mission.optimize_shape,
                   anchors, plan.n_segments > 1)


def _data(mission: Mission, plan: Plan, st: _Static, free_shape: bool, free_switches: bool) -> _Data:
    ctx = context(mission)
    f = lambda x: jnp.asarray(x, jnp.result_type(float))  # noqa: E731
    c = len(st.constrained) + 1
    return _Data(as_device_plan(plan), ctx.scene, f(ctx.radius), f(ctx.comm_range), f(ctx.horizon), f(ctx.margin),
                 tuple(f(mission.weights[n]) for n in st.names), f(mission.scale), jnp.zeros(c),
                 jnp.full(c, INITIAL_PENALTY), f([float(free_shape), float(free_switches)]))


def _inv_softplus(x):
    return np.log(np.expm1(np.maximum(x, 1e-6)))


def _initial_theta(mission: Mission, plan: Plan, st: _Static, rng, jitter: bool) -> dict:
    times = np.asarray(plan.waypoint_times)
    theta = {"legs": _inv_softplus(np.diff(times) - 0.05)}
    if st.shaped:  # free keyframes start a little off the start's (a seeded jitter breaks symmetric ties)
        p = shape_keys.params(plan.shape_keys, mission.scale)
        theta["keys"] = {k: v + (1e-3 * rng.standard_normal(v.shape) if jitter else 0.0) for k, v in p.items()}
    if st.switched:
        w = len(times)
        index = np.interp(np.asarray(plan.switch_times), times, np.arange(w))
        frac = np.clip((index - SWITCH_EDGE) / (w - 1 - 2 * SWITCH_EDGE), 1e-6, 1 - 1e-6)
        gaps = np.maximum(np.diff(np.concatenate([[0.0], frac, [1.0]])), 1e-6)
        theta["switch"] = np.log(gaps)
        theta["blend"] = _inv_softplus(np.asarray(plan.transitions) - MIN_TRANSITION)
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.result_type(float)), theta)


def fit_continuous(mission: Mission, plan: Plan, *, iterations: int = DEFAULT_ITERATIONS, seed: int = 0, learning_rate: float = 0.05,
                   free_shape: bool = True, free_switches: bool = True, progress=None, history=None,
                   deadline=None, stop=None) -> tuple[Plan, bool]:
    """Adam on the augmented Lagrangian (``AL_PHASES`` multiplier updates), then L-BFGS, on the
    leg durations and, where free, the shape keyframes (if the mission lets them change) and the
    switch and blend times.

    Returns the best plan seen (a met constraint set first, then the hard-switch objective) and
    whether the run was interrupted (Ctrl-C, or ``stop()`` turning True, polled each iteration).
    """
    stop = stop or (lambda: False)
    history = [] if history is None else history
    st = _static(mission, plan)
    free_shape = free_shape and mission.optimize_shape
    data = _data(mission, plan, st, free_shape, free_switches)
    theta = _initial_theta(mission, plan, st, np.random.default_rng(seed), free_shape)

    def key(th):
        _, j, g = _scored(_unpacked(th, data, st), data, st)
        j, worst = float(j), float(jnp.max(g))
        if not (math.isfinite(j) and math.isfinite(worst)):
            return (True, math.inf)  # never the best seen (NaN > tol is False: it read as "met")
        return (worst > VIOLATION_TOL, j)

    best = (key(theta), theta)
    interrupted = False
    state = _ADAM.init(theta)
    last_gain = 0
    per_phase = max(1, math.ceil(iterations / AL_PHASES))
    try:
        for it in range(iterations):
            if deadline is not None and time.perf_counter() > deadline:
                break
            if stop():
                raise KeyboardInterrupt
            (value, (_, g)), grad = _value_and_grad(theta, data, st)
            if not math.isfinite(float(value)):
                break  # a non-finite step: polish from the best point seen instead
            lr = learning_rate * 0.5 * (1 + math.cos(math.pi * it / iterations))
            theta, state = _adam_step(theta, state, grad, lr)
            if (it + 1) % per_phase == 0 and it + 1 < iterations:  # method of multipliers
                data = data._replace(multipliers=data.multipliers + data.penalties * g,
                                     penalties=data.penalties * PENALTY_GROWTH)
            if it % 10 == 9 or it == iterations - 1:
                k = key(theta)
                if k < best[0]:
                    if not k[0] and k[1] < best[0][1] - STALL_TOL * abs(best[0][1]):
                        last_gain = it
                    best = (k, theta)
                history.append({"iteration": it + 1, "phase": "adam", "smoothed_objective": float(value),
                                "objective": k[1], "constraints_met": not k[0]})
                if progress is not None:
                    progress(f"adam {it + 1}/{iterations}: objective {k[1]:.4f}")
                if not best[0][0] and it - last_gain >= STALL_ITERATIONS:
                    break  # constraints met and no gain for a while: on to the polish
        # L-BFGS polish of the final Lagrangian from the best point so far: SciPy's L-BFGS-B on the
        # value-and-gradient already compiled for Adam
        flat, unravel = ravel_pytree(best[1])
        first = len(history)

        def fun(x):
            (value, _), grad = _value_and_grad(unravel(jnp.asarray(x)), data, st)
            return float(value), np.asarray(ravel_pytree(grad)[0], dtype=np.float64)

        def polish_step(intermediate_result):  # scipy passes the OptimizeResult by this name
            nonlocal best
            th = unravel(jnp.asarray(intermediate_result.x))
            k = key(th)
            if np.isfinite(k[1]) and k < best[0]:
                best = (k, th)
            history.append({"iteration": iterations + len(history) - first + 1, "phase": "lbfgs",
                            "smoothed_objective": float(intermediate_result.fun), "objective": k[1],
                            "constraints_met": not k[0]})
            if stop():
                raise KeyboardInterrupt
            if deadline is not None and time.perf_counter() > deadline:
                raise StopIteration

        scipy.optimize.minimize(fun, np.asarray(flat, dtype=np.float64), jac=True, method="L-BFGS-B",
                                callback=polish_step, options={"maxiter": POLISH_ITERATIONS, "maxfun": 2 * POLISH_ITERATIONS})
    except KeyboardInterrupt:
        interrupted = True
    final = _unpack(best[1], data, st)
    out = Plan(*(np.asarray(getattr(final, f.name)) for f in dataclasses.fields(Plan)))
    return out, interrupted


# ----------------------------------------------------------------------------------------------


def _rolled(mission: Mission, plan: Plan) -> tuple[Any, float]:
    """Trajectory and hard-switch objective of a (validated) plan."""
    st = _static(mission, plan)
    traj, j, _ = _scored(as_device_plan(plan), _data(mission, plan, st, False, False), st)
    return traj, float(j)


def evaluate(mission: Mission, plan: Plan) -> tuple[Any, float, dict]:
    """Hard-switch rollout, objective and metrics (with the safety check) of a plan."""
    plan = validate_plan(mission, plan)
    traj, j = _rolled(mission, plan)
    return traj, j, hard_metrics(mission, plan, traj, j)


def inert_padding(mission: Mission, plan: Plan, k_count: int) -> Plan:
    """``plan`` with ``k_count`` segments: the extra ones repeat the last and start after the
    horizon, so they never act and the rollout is exactly ``plan``'s (evaluated with the
    compiled code of a ``k_count``-segment plan; not a valid plan to fly or export)."""
    extra = k_count - plan.n_segments
    end = mission.steps * mission.dt
    return dataclasses.replace(
        plan, switch_times=np.concatenate([plan.switch_times, end + 1.0 + np.arange(extra)]),
        transitions=np.concatenate([plan.transitions, np.ones(extra)]),
        leaders=np.concatenate([plan.leaders, np.repeat(plan.leaders[-1:], extra, 0)]),
        perms=np.concatenate([plan.perms, np.repeat(plan.perms[-1:], extra, 0)]))


def check_constraints(mission: Mission, plan: Plan) -> None:
    """Re-check the paper's constraints on a result: det(Omega_FF) > 0 and r in A(r_o)."""
    validate_plan(mission, plan)
    symmetries = set(viable_role_permutations(mission.nominal))
    for k, (lead, perm) in enumerate(zip(plan.leaders, plan.perms)):
        f = Formation.create(mission.nominal, lead.tolist(), perm.tolist())
        det = det_omega_ff(f)
        if not det > 0 or tuple(perm.tolist()) not in symmetries:
            raise MissionError(f"result segment {k}: det(Omega_FF) = {det} or roles {perm.tolist()} violate eq. (8)")


def _rank(met: dict) -> tuple[bool, float]:
    """Order of plans: feasible before infeasible, then the hard-switch objective."""
    return (not met["feasible"], met["objective"])


class _Evaluated(NamedTuple):
    plan: Plan
    trajectory: Any
    metrics: dict


def _evaluated(mission: Mission, plan: Plan) -> _Evaluated:
    check_constraints(mission, plan)
    traj, _, met = evaluate(mission, plan)
    return _Evaluated(plan, traj, met)


def _best_form(mission: Mission, full: _Evaluated) -> _Evaluated:
    """An evaluated plan, or the same without its no-op switches if that is no worse (a no-op
    switch during a blend re-times the blend, so dropping it is checked, not assumed; for the
    baselines, which never relabel, it is exact)."""
    short = collapse(full.plan)
    if short.n_segments == full.plan.n_segments:
        return full
    check_constraints(mission, short)
    traj, j = _rolled(mission, inert_padding(mission, short, full.plan.n_segments))  # no new compilation
    lean = _Evaluated(short, traj, hard_metrics(mission, short, traj, j))
    return lean if _rank(lean.metrics) <= _rank(full.metrics) else full


def _check_args(methods, iterations, seed, beam) -> None:
    for method in methods:
        if method not in METHODS:
            raise MissionError(f"method = {method!r}: expected one of {', '.join(METHODS)}")
    if isinstance(iterations, bool) or not (isinstance(iterations, int) and iterations >= 1):
        raise MissionError(f"iterations = {iterations!r} must be a positive integer")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise MissionError(f"seed = {seed!r} must be a non-negative integer")
    if isinstance(beam, bool) or not (isinstance(beam, int) and beam >= 1):
        raise MissionError(f"beam = {beam!r} must be a positive integer")


def solve(mission: Mission, methods=METHODS, *, seed: int = 0, iterations: int = DEFAULT_ITERATIONS, beam: int = 4,
          progress: bool = False, time_limit: float | None = None) -> dict[str, Result]:
    """Plan a mission with several methods at once (what ``rhf-opt compare`` runs): the baselines
    are fitted once and serve both as results and as the optimized method's candidates. See
    :func:`optimize` for the arguments; returns one :class:`Result` per method, in ``methods``
    order."""
    methods = tuple(methods)
    _check_args(methods, iterations, seed, beam)
    t0 = time.perf_counter()
    deadline = None if time_limit is None else t0 + time_limit
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=None, desc=f"{mission.name} [{', '.join(methods)}]", leave=False)
    say = (lambda msg: (bar.set_postfix_str(msg), bar.update(1))) if bar is not None else None
    interrupts = runtime.cooperative_interrupts()
    stop = interrupts.__enter__()  # left in the finally below, once the search is over
    fit = functools.partial(fit_continuous, mission, iterations=iterations, seed=seed, deadline=deadline, stop=stop)
    need = set(methods) | ({"fixed", "heuristic"} if "optimized" in methods else set())
    fitted: dict[str, tuple[Plan, list]] = {}  # label -> (plan, history)
    elapsed: dict[str, float] = {}
    stopped = None
    partial: set[str] = set()  # fits a Ctrl-C cut short
    log: list = []
    schedules = {"fixed": _padded(mission, fixed_plan(mission))}
    def fit_all(pool, starts: dict, **free):
        """Fit the labelled start plans side by side; record each, then stop if one was cut."""

        def one(label, start):
            t, hist = time.perf_counter(), []
            tagged = None if say is None else (lambda msg: say(f"{label}: {msg}"))
            plan, cut = fit(start, history=hist, progress=tagged, **free)
            return plan, hist, cut, time.perf_counter() - t

        jobs = {label: pool.submit(one, label, start) for label, start in starts.items()}
        for label, job in jobs.items():
            plan, hist, cut, elapsed[label] = job.result()
            fitted[label] = (plan, hist)
            if cut:
                partial.add(label)
        if partial:
            raise KeyboardInterrupt

    try:
        with concurrent.futures.ThreadPoolExecutor(FIT_THREADS) as pool:
            if "heuristic" in need:
                schedules["heuristic"] = heuristic_plan(mission)
            fit_all(pool, {label: schedules[label] for label in ("fixed", "heuristic") if label in need},
                    free_shape=False, free_switches=False)
            if "optimized" in methods:
                starts, log = beam_search(mission, list(schedules.values()), beam, say, keep=BEAM_STARTS, stop=stop)
                fit_all(pool, {f"beam {i + 1}": start for i, start in enumerate(starts)})
    except KeyboardInterrupt:
        stopped = "continuous" if fitted else "search"
    finally:
        interrupts.__exit__(None, None, None)
    if bar is not None:
        bar.close()
    with runtime.deferred_interrupts() as held:  # a further Ctrl-C waits for the best plan's numbers
        if not fitted:  # interrupted before any fit ended: the unfitted fixed schedule
            fitted["fixed"] = (fixed_plan(mission), [])
        # every candidate has the same segment count: one compiled rollout scores them all
        done = {label: _evaluated(mission, plan) for label, (plan, _) in fitted.items()}
        best = min(done, key=lambda k: _rank(done[k].metrics))
        for label in {m if m in done and m != "optimized" else best for m in methods}:
            done[label] = _best_form(mission, done[label])
    stopped = stopped or ("evaluation" if held else None)
    out = {}
    for method in methods:
        if method == "optimized":
            label = best
            extra = {"start": label, "candidates": [{"start": k, "objective": e.metrics["objective"],
                                                     "feasible": e.metrics["feasible"]} for k, e in done.items()]}
            history = [{"phase": "beam", **entry} for entry in log]
            history += [{"start": k, **h} for k, (_, hs) in fitted.items() for h in hs]
            wall = time.perf_counter() - t0
        elif method in done:
            label, extra, history, wall = method, {}, fitted[method][1], elapsed.get(method, time.perf_counter() - t0)
        else:  # interrupted before this method's fit: its best stand-in is what exists
            label = best
            extra, history, wall = {"start": label}, [], time.perf_counter() - t0
        ev = done[label]
        # a method is interrupted when its own work was cut (the optimized method's is everything)
        mine = stopped is not None and (method == "optimized" or method not in fitted or method in partial)
        cut = stopped if mine else None
        met = {"method": method, **ev.metrics, **extra, "interrupted": cut is not None, "interrupted_in": cut,
               "wall_time_s": wall}
        out[method] = Result(method, ev.plan, ev.trajectory, met, history, cut)
    return out


def optimize(mission: Mission, method: str = "optimized", *, seed: int = 0, iterations: int = DEFAULT_ITERATIONS,
             beam: int = 4, progress: bool = False, time_limit: float | None = None) -> Result:
    """Plan a mission with one of ``fixed``, ``heuristic`` or ``optimized`` (see the module doc).

    Deterministic for a given ``seed``; ``optimized`` fits both baselines too and never returns a
    plan ranked below them (feasible first, then the hard-switch objective). ``progress`` shows a
    tqdm bar on stderr. Ctrl-C stops the search and returns the best plan found so far
    (``Result.interrupted``). ``time_limit`` (s) ends the continuous phase early. A plan that
    breaks a safety constraint is still returned, with ``Result.feasible`` False and the
    violations in its metrics.
    """
    return solve(mission, (method,), seed=seed, iterations=iterations, beam=beam, progress=progress,
                 time_limit=time_limit)[method]
