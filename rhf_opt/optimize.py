"""Solving the paper's eq. (8): choose leader sets, roles, the affine maneuver and switch times.

``optimize(mission, method)`` runs one of three methods through the same machinery, so their
comparison is fair:

* ``fixed`` (Zhao 2018's leader-follower affine formation): one leader set (the front of the
  shape) and one role assignment for the whole mission.
* ``heuristic``: reorganize at every turn waypoint; the new leaders are the agents furthest ahead
  along the new direction of travel at that moment (the only public implementation of the idea);
  roles are not relabelled.
* ``optimized``: a beam search over role permutations (the shape's affine symmetries) and leader
  sets at each turn, candidates scored together in one batched rollout, seeded with the other two
  methods' schedules; then the switch times and blend times join the continuous variables.

Every discrete candidate is a viable leader set and a symmetry of the shape, so det(Omega_FF) > 0
(it is 1 in the power-centric topology) and r in A(r_o) hold by construction; both are checked
again on the result. Continuous variables (leg durations, shape keyframes, switch times, blend times) are fitted
by Adam through the rollout with smoothed switches (width ``SWITCH_SMOOTHING``), under a penalty
continuation: the constraint terms (clearance, separation, vehicle limits, waypoints) are
multiplied by 1, 10 and 100 over three phases; then an L-BFGS polish. The plan kept is the one
with the lowest objective evaluated with hard switches.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
import scipy.optimize
from jax.flatten_util import ravel_pytree

from . import runtime
from .batch import evaluate_batch
from .errors import FormationError, MissionError
from .formation import Formation
from .metrics import metrics as hard_metrics
from .mission import Mission
from .objectives import context, objective_terms, total
from .plan import Plan, blend_keeps_shape, initial_plan, validate_plan
from .rollout import as_device_plan, rollout, simulate
from .topology import greedy_leaders, viable_role_permutations

METHODS = ("fixed", "heuristic", "optimized")
#: Logistic width (s) of the role blending used for gradients; results use hard switches.
SWITCH_SMOOTHING = 0.2
#: Constraint terms scaled by the penalty continuation.
CONSTRAINTS = ("clearance", "separation", "limits", "waypoints")
PENALTY_SCALES = (1.0, 10.0, 100.0)
#: L-BFGS iterations of the final polish.
POLISH_ITERATIONS = 20


@dataclasses.dataclass(frozen=True)
class Result:
    """What :func:`optimize` returns. ``history`` has one dict per optimizer iteration;
    ``interrupted_in`` names the phase a Ctrl-C stopped ("search": the plan is the fixed
    baseline; "continuous": the best plan so far; "evaluation"), or None."""

    method: str
    plan: Plan
    trajectory: Any
    metrics: dict
    history: list
    interrupted_in: str | None = None

    @property
    def interrupted(self) -> bool:
        return self.interrupted_in is not None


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
    probe = _scheduled(mission, base, switch, np.repeat(base.leaders, len(turns) + 1, 0),
                       np.repeat(base.perms, len(turns) + 1, 0))
    refs = np.asarray(rollout(mission, probe).references)
    leaders = [base.leaders[0]]
    for k, s in zip(turns, switch):
        pos = refs[int(round(s / mission.dt))]
        leaders.append(greedy_leaders(mission.nominal, mission.n_leaders, pos[:, :2] @ _leg_direction(mission, k)
                                      - 1e-9 * np.arange(mission.n)))
    return _scheduled(mission, base, switch, leaders, probe.perms)


def _candidates(mission: Mission, perms: list, per_perm: int = 2):
    """(perm, leaders) options for a segment: for each symmetry, the best front leader sets."""
    out = []
    for perm in perms:
        r = mission.nominal[list(perm)]
        score = r[:, :2] @ np.array([1.0, 0.0])  # nominal +x is the front (heading-aligned frame)
        first = greedy_leaders(r, mission.n_leaders, score - 1e-9 * np.arange(mission.n))
        out.append((tuple(perm), first))
        if per_perm > 1:
            # the runner-up: drop the lowest-scoring leader for the best spanning alternative
            alt = score.copy()
            alt[min(first, key=lambda i: score[i])] = -1e9
            try:
                second = greedy_leaders(r, mission.n_leaders, alt - 1e-9 * np.arange(mission.n))
                if second != first:
                    out.append((tuple(perm), second))
            except FormationError:  # the others do not span without it: no runner-up
                continue
    return out


def beam_search(mission: Mission, seeds: list[Plan], beam: int = 4, progress=None) -> tuple[Plan, list]:
    """Choose (permutation, leaders) at each turn by beam search over batched hard rollouts."""
    turns = turn_waypoints(mission)
    base = fixed_plan(mission)
    if not turns:
        return base, []
    times = base.waypoint_times
    switch = _switch_times(mission, times, turns)
    k_count = len(turns) + 1
    perms = [p for p in viable_role_permutations(mission.nominal) if blend_keeps_shape(mission.nominal, p)]
    options = _candidates(mission, perms)
    start = [(tuple(base.perms[0]), tuple(base.leaders[0]))] + [(p, l) for p, l in options if p == tuple(range(mission.n))]

    def make(schedule):
        sched = list(schedule) + [schedule[-1]] * (k_count - len(schedule))
        return _scheduled(mission, base, switch, [s[1] for s in sched], [s[0] for s in sched])

    seed_scheds = [[(tuple(p), tuple(l)) for p, l in zip(s.perms, s.leaders)] for s in seeds if s.n_segments == k_count]
    beams = [[opt] for opt in dict.fromkeys(start)]
    log = []
    for stage in range(1, k_count):
        cands = [b + [opt] for b in beams for opt in options] + [s[: stage + 1] for s in seed_scheds]
        cands = list({tuple(c): c for c in cands}.values())
        # one batch size for every stage: a single compilation of the batched rollout
        size = max(len(cands), beam * len(options) + len(seed_scheds))
        plans = [make(c) for c in cands] + [make(cands[0])] * (size - len(cands))
        scores = evaluate_batch(mission, plans)["objective"][: len(cands)]
        order = np.argsort(scores, kind="stable")
        beams = [cands[i] for i in order[:beam]]
        log.append({"stage": stage, "candidates": len(cands), "best_objective": float(scores[order[0]])})
        if progress is not None:
            progress(f"beam stage {stage}/{k_count - 1}: {len(cands)} candidates, best {scores[order[0]]:.4f}")
    return make(beams[0]), log


# ----------------------------------------------------------------------------------------------
# Continuous optimization


#: Shortest relabelling blend (s) the optimizer may choose.
MIN_TRANSITION = 0.5


def _unpack(mission: Mission, base: Plan, theta, shape_free: bool, switch_legs):
    """Plan from parameters: leg durations and blend times by softplus, switch times within
    their legs by tanh."""
    dur = jax.nn.softplus(theta["legs"]) + 0.05
    times = jnp.concatenate([jnp.zeros(1, dur.dtype), jnp.cumsum(dur)])
    plan = dataclasses.replace(base, waypoint_times=times)
    if shape_free:
        plan = dataclasses.replace(plan, shape_keys=theta["keys"], shape_times=times)
    if switch_legs:
        w = jnp.asarray(switch_legs)
        half = 0.45 * jnp.minimum(dur[w - 1], dur[jnp.minimum(w, dur.shape[0] - 1)])
        plan = dataclasses.replace(plan, switch_times=times[w] + half * jnp.tanh(theta["switch"]),
                                   transitions=MIN_TRANSITION + jax.nn.softplus(theta["blend"]))
    return plan


def _inv_softplus(x):
    return np.log(np.expm1(np.maximum(x, 1e-6)))


def fit_continuous(mission: Mission, plan: Plan, *, iterations: int = 150, seed: int = 0, learning_rate: float = 0.05,
                   optimize_switches: bool = True, progress=None, history=None, deadline=None) -> tuple[Plan, bool]:
    """Adam (penalty continuation) then L-BFGS on leg durations, shape keyframes, switch times and
    the relabelling blend time of each switch.

    Returns the best plan by the hard-switch objective and whether the run was interrupted.
    """
    history = [] if history is None else history
    ctx, base_w = context(mission), dict(mission.weights)
    shape_free = mission.optimize_shape
    turns = turn_waypoints(mission)
    switch_legs = turns if (optimize_switches and plan.n_segments == len(turns) + 1 and turns) else []
    dplan = as_device_plan(plan)
    legs = np.diff(np.asarray(plan.waypoint_times))
    rng = np.random.default_rng(seed)
    theta = {"legs": jnp.asarray(_inv_softplus(legs - 0.05))}
    if shape_free:
        keys = np.asarray(plan.shape_keys)
        theta["keys"] = jnp.asarray(keys + 1e-3 * rng.standard_normal(keys.shape))
    if switch_legs:
        times = np.asarray(plan.waypoint_times)
        w = np.asarray(switch_legs)
        half = 0.45 * np.minimum(legs[w - 1], legs[np.minimum(w, len(legs) - 1)])
        u = np.clip((np.asarray(plan.switch_times) - times[w]) / half, -0.99, 0.99)
        theta["switch"] = jnp.asarray(np.arctanh(u))
        theta["blend"] = jnp.asarray(_inv_softplus(np.asarray(plan.transitions) - MIN_TRANSITION))

    def loss(theta, scale, smoothing):
        p = _unpack(mission, dplan, theta, shape_free, switch_legs)
        traj = simulate(ctx.cfg, ctx.scene, p, smoothing)
        terms = objective_terms(ctx, base_w, p, traj)  # which terms: static, from the base weights
        w = {k: v * (scale if k in CONSTRAINTS else 1.0) for k, v in base_w.items()}
        return total(w, terms)

    hard = jax.jit(lambda th: loss(th, 1.0, None))
    vg = jax.jit(jax.value_and_grad(lambda th, s: loss(th, s, SWITCH_SMOOTHING)))
    best = (float(hard(theta)), theta)
    interrupted = False
    adam = optax.adam(optax.cosine_decay_schedule(learning_rate, iterations))
    state = adam.init(theta)
    step = jax.jit(lambda th, st, g: _apply(adam, th, st, g))
    per_phase = max(1, iterations // len(PENALTY_SCALES))
    try:
        for it in range(iterations):
            if deadline is not None and time.perf_counter() > deadline:
                break
            scale = PENALTY_SCALES[min(it // per_phase, len(PENALTY_SCALES) - 1)]
            value, grad = vg(theta, scale)
            theta, state = step(theta, state, grad)
            if it % 10 == 9 or it == iterations - 1:
                h = float(hard(theta))
                if h < best[0]:
                    best = (h, theta)
                history.append({"iteration": it + 1, "phase": "adam", "penalty_scale": scale,
                                "smoothed_objective": float(value), "objective": h})
                if progress is not None:
                    progress(f"adam {it + 1}/{iterations}: objective {h:.4f}")
        # L-BFGS polish on the final penalty from the best point so far: SciPy's L-BFGS-B on the
        # value-and-gradient already compiled for Adam (an optax L-BFGS would compile its line
        # search around a second copy of the rollout's gradient, about 15 s)
        scale = PENALTY_SCALES[-1]
        flat, unravel = ravel_pytree(best[1])
        first = len(history)

        def fun(x):
            value, grad = vg(unravel(jnp.asarray(x)), scale)
            return float(value), np.asarray(ravel_pytree(grad)[0], dtype=np.float64)

        def polish_step(intermediate_result):  # scipy passes the OptimizeResult by this name
            nonlocal best
            res = intermediate_result
            theta = unravel(jnp.asarray(res.x))
            h = float(hard(theta))
            if np.isfinite(h) and h < best[0]:
                best = (h, theta)
            history.append({"iteration": iterations + len(history) - first + 1, "phase": "lbfgs", "penalty_scale": scale,
                            "smoothed_objective": float(res.fun), "objective": h})
            if deadline is not None and time.perf_counter() > deadline:
                raise StopIteration

        scipy.optimize.minimize(fun, np.asarray(flat, dtype=np.float64), jac=True, method="L-BFGS-B",
                                callback=polish_step, options={"maxiter": POLISH_ITERATIONS})
    except KeyboardInterrupt:
        interrupted = True
    final = _unpack(mission, dplan, best[1], shape_free, switch_legs)
    out = Plan(*(np.asarray(getattr(final, f.name)) for f in dataclasses.fields(Plan)))
    return out, interrupted


def _apply(opt, theta, state, grad):
    updates, state = opt.update(grad, state, theta)
    return optax.apply_updates(theta, updates), state


# ----------------------------------------------------------------------------------------------


def evaluate(mission: Mission, plan: Plan) -> tuple[Any, float, dict]:
    """Hard-switch rollout, objective and metrics of a plan."""
    traj = rollout(mission, plan)
    ctx, w = context(mission), dict(mission.weights)
    j = float(total(w, objective_terms(ctx, w, as_device_plan(plan), traj)))
    return traj, j, hard_metrics(mission, plan, traj, j)


def check_constraints(mission: Mission, plan: Plan) -> None:
    """Re-check the paper's constraints on a result: det(Omega_FF) > 0 and r in A(r_o)."""
    validate_plan(mission, plan)
    symmetries = set(viable_role_permutations(mission.nominal))
    for k, (lead, perm) in enumerate(zip(plan.leaders, plan.perms)):
        f = Formation.create(mission.nominal, lead.tolist(), perm.tolist())
        fol = list(f.followers)
        det = float(np.linalg.det(f.stress[np.ix_(fol, fol)])) if fol else 1.0
        if not det > 0 or tuple(perm.tolist()) not in symmetries:
            raise MissionError(f"result segment {k}: det(Omega_FF) = {det} or roles {perm.tolist()} violate eq. (8)")


def optimize(mission: Mission, method: str = "optimized", *, seed: int = 0, iterations: int = 150,
             beam: int = 4, progress: bool = False, time_limit: float | None = None) -> Result:
    """Plan a mission with one of ``fixed``, ``heuristic`` or ``optimized`` (see the module doc).

    Deterministic for a given ``seed``. ``progress`` shows a tqdm bar on stderr. Ctrl-C stops the
    search and returns the best plan found so far (``Result.interrupted``). ``time_limit`` (s)
    ends the continuous phase early.
    """
    if method not in METHODS:
        raise MissionError(f"method = {method!r}: expected one of {', '.join(METHODS)}")
    if not (isinstance(iterations, int) and iterations >= 1):
        raise MissionError(f"iterations = {iterations!r} must be a positive integer")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise MissionError(f"seed = {seed!r} must be a non-negative integer")
    t0 = time.perf_counter()
    deadline = None if time_limit is None else t0 + time_limit
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=None, desc=f"{mission.name} [{method}]", leave=False)
    say = (lambda msg: (bar.set_postfix_str(msg), bar.update(1))) if bar is not None else None
    history: list = []
    stopped = None
    try:
        if method == "fixed":
            plan = fixed_plan(mission)
        elif method == "heuristic":
            plan = heuristic_plan(mission)
        else:
            plan, log = beam_search(mission, [fixed_plan(mission), heuristic_plan(mission)], beam, say)
            history.extend({"phase": "beam", **entry} for entry in log)
    except KeyboardInterrupt:
        plan, stopped = fixed_plan(mission), "search"
    if stopped is None:
        plan, cut = fit_continuous(mission, plan, iterations=iterations, seed=seed,
                                   optimize_switches=method == "optimized", progress=say,
                                   history=history, deadline=deadline)
        stopped = "continuous" if cut else None
    if bar is not None:
        bar.close()
    with runtime.deferred_interrupts() as held:  # a further Ctrl-C waits for the best plan's numbers
        check_constraints(mission, plan)
        traj, j, met = evaluate(mission, plan)
    stopped = stopped or ("evaluation" if held else None)
    met = {"method": method, **met, "interrupted": stopped is not None, "interrupted_in": stopped,
           "wall_time_s": time.perf_counter() - t0}
    return Result(method, plan, traj, met, history, stopped)
