"""Leader failure, follower failure and communication dropout: reorganize and keep flying.

A failed agent brakes to a hover and falls silent at ``time`` (what it last broadcast is held by
its followers). The survivors notice after the mission's heartbeat timeout and reorganize: the
lost slot is dropped, the best viable leader set among the survivors is chosen (the candidate
sets scored together in one batched rollout against the mission's objective), the topology is
reset to power-centric and the rest of the maneuver continues with the survivors' slots. A
formation with fixed leaders (Zhao 2018) has no such move: its followers keep listening to the
lost leader. With fewer than d+1 survivors that affinely span R^d the formation lands and says why.

``montecarlo`` evaluates many seeded scenarios (failure time, failed agent, initial errors and
wind gusts) in one batch-last vmapped rollout per method.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from .affine import affine_rank
from .errors import FormationError, MissionError
from .formation import Formation
from .mission import Mission
from .objectives import context, objective_terms, total
from .plan import Plan, validate_plan
from .rollout import Events, as_device_plan, simulate_batch
from .topology import greedy_leaders

KINDS = ("leader", "follower", "dropout")


@dataclasses.dataclass(frozen=True)
class Failure:
    kind: str  # "leader", "follower" (the agent stops) or "dropout" (its link is down)
    agent: int
    time: float
    duration: float = 0.0  # dropout length (s)


def _segment_at(plan: Plan, t: float) -> int:
    return int(np.searchsorted(np.asarray(plan.switch_times), t, side="right"))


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
    k = min(mission.n_leaders, len(keep))
    score = r[:, 0].copy()
    out = []
    for _ in range(n_candidates):
        s = np.where(np.isin(np.arange(mission.n), keep), score, -1e9) - 1e-9 * np.arange(mission.n)
        try:
            cand = greedy_leaders(r, k, s)
        except FormationError:
            break
        if lost in cand or cand in out:
            break
        out.append(cand)
        score[min(cand, key=lambda i: score[i])] -= 1e3  # next: swap out the weakest leader
    return out


def with_failure(mission: Mission, plan: Plan, failure: Failure, leaders_after=None) -> Plan:
    """The plan with a reorganization inserted at ``time + heartbeat`` (leader/follower loss):
    the lost agent is dropped from every later leader set (replaced by ``leaders_after`` in the
    first new segment, by the front-most survivor set later). Before detection the plan is
    unchanged."""
    out = _same_segments(mission, plan, failure)
    first = _segment_at(plan, failure.time + mission.heartbeat_timeout) + 1  # starts at detection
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


def _outcome(ctx, mission, weights, plan, traj, alive_final, t_fail, t_detect):
    """Per-scenario numbers (traceable): survivors' errors, separation, waypoints, recovery."""
    pos = traj.positions  # (T, n, d)
    t = traj.t
    surv = alive_final  # (n,) 1 for survivors
    ferr = traj.formation_error * surv  # leaders are 0
    after = t >= t_fail
    threshold = mission.formation_error_threshold
    bad = (jnp.max(ferr, axis=1) > threshold) & after
    last_bad = jnp.max(jnp.where(bad, t, -1.0))
    # recovered: the lost agent is noticed (heartbeat) and the followers are back in formation
    recovery = jnp.maximum(t_detect - t_fail, jnp.where(last_bad < 0, 0.0, last_bad + mission.dt - t_fail))
    settled = last_bad < t[-1] - 2.0  # error back under the threshold for the last 2 s at least
    iu = jnp.triu_indices(mission.n, 1)
    both = surv[iu[0]] * surv[iu[1]]
    dist = jnp.linalg.norm(pos[:, iu[0]] - pos[:, iu[1]], axis=-1)
    collide = jnp.any((dist < 2 * mission.vehicle.radius) & (both > 0))
    centre = jnp.sum(pos * surv[None, :, None], 1) / jnp.sum(surv)
    near = jnp.linalg.norm(centre[:, None, :] - ctx.scene.waypoints[None], axis=-1) <= mission.waypoint_tolerance
    # waypoints still ahead at the failure must be reached after it
    wp_time = plan.waypoint_times
    needed = wp_time >= t_fail
    reached = jnp.any(near & after[:, None], axis=0)
    all_wp = jnp.all(jnp.where(needed, reached, True))
    return {
        "success": (~collide) & all_wp & settled,
        "recovery_time_s": recovery,
        "collision": collide,
        "waypoints": all_wp,
        "settled": settled,
        "max_formation_error_m": jnp.max(ferr),
    }


def montecarlo(mission: Mission, plan: Plan, runs: int, kind: str = "leader", seed: int = 0,
               wind: float = 0.1, initial_error: float = 0.05, batch: int = 250) -> dict:
    """Seeded Monte Carlo of single failures, with and without reorganization.

    Returns ``{"runs", "failure", "reorganize": STATS, "fixed": STATS}`` with STATS =
    ``{"success_rate", "ci95", "median_recovery_time_s", "collisions", "median_reorganization_ms"}``
    (Wilson 95% interval) plus the recovery times for the histogram.
    """
    if kind not in KINDS:
        raise MissionError(f"failure = {kind!r}: expected one of {', '.join(KINDS)}")
    if not (isinstance(runs, int) and runs >= 1):
        raise MissionError(f"runs = {runs!r} must be a positive integer")
    plan = validate_plan(mission, plan)
    rng = np.random.default_rng(seed)
    horizon_end = float(plan.waypoint_times[-1])
    scenarios = []
    for _ in range(runs):
        t_f = float(rng.uniform(0.15, 0.7) * horizon_end)
        seg = _segment_at(plan, t_f)
        lead = [int(i) for i in plan.leaders[seg]]
        fol = [i for i in range(mission.n) if i not in lead]
        agent = int(rng.choice(lead if kind == "leader" else fol))
        scenarios.append(Failure(kind, agent, t_f, float(rng.uniform(1.0, 3.0)) if kind == "dropout" else 0.0))
    errors = initial_error * rng.standard_normal((runs, mission.n, mission.d))
    gusts = _gusts(rng, runs, mission, wind)

    fn = _evaluator(mission)
    # the survivors' best leader set per (lost agent, segment): candidates scored in one batch
    choice, reorg_ms = {}, []
    for f in scenarios:
        if kind == "dropout":
            continue
        key = (f.agent, _segment_at(plan, f.time + mission.heartbeat_timeout))
        t0 = time.perf_counter()
        if key not in choice:
            choice[key] = _best_survivor_set(fn, mission, plan, f, errors[:1])
        seg = min(_segment_at(plan, f.time), len(plan.leaders) - 1)
        form = Formation.create(mission.nominal, plan.leaders[seg].tolist(), plan.perms[seg].tolist())
        form.reorganize(lost=f.agent)  # the survivors' own topology, stress and follower map
        reorg_ms.append(1e3 * (time.perf_counter() - t0))
    out = {"runs": runs, "failure": kind}
    for method in ("reorganize", "fixed"):
        plans = []
        for f in scenarios:
            if kind == "dropout":  # nobody is lost: the links come back, no reorganization
                plans.append(_same_segments(mission, plan, f))
            elif method == "reorganize":
                key = (f.agent, _segment_at(plan, f.time + mission.heartbeat_timeout))
                plans.append(with_failure(mission, plan, f, choice[key]))
            else:
                plans.append(_same_segments(mission, plan, f))
        res = _evaluate(fn, mission, plans, scenarios, errors, gusts, batch)
        ok = res["success"]
        lo, hi = _wilson(int(ok.sum()), runs)
        rec = res["recovery_time_s"]
        out[method] = {
            "success_rate": float(ok.mean()),
            "ci95": [lo, hi],
            "median_recovery_time_s": float(np.median(rec[res["settled"]])) if res["settled"].any() else None,
            "collisions": int(res["collision"].sum()),
            "median_reorganization_ms": float(np.median(reorg_ms)) if (reorg_ms and method == "reorganize") else None,
            "recovery_times_s": rec[res["settled"]].round(4).tolist(),
        }
    return out


def _same_segments(mission, plan, failure):
    """The plan with a no-op switch at the detection time (a copy of the segment active then), so
    every scenario has the same shape."""
    t = failure.time + mission.heartbeat_timeout
    seg = _segment_at(plan, t)  # active at detection; its copy starts at t
    return dataclasses.replace(
        plan,
        switch_times=np.insert(np.asarray(plan.switch_times, dtype=np.float64), seg, t),
        transitions=np.insert(np.asarray(plan.transitions, dtype=np.float64), seg, mission.transition),
        leaders=np.insert(np.asarray(plan.leaders), seg + 1, plan.leaders[seg], axis=0).astype(np.int32),
        perms=np.insert(np.asarray(plan.perms), seg + 1, plan.perms[seg], axis=0).astype(np.int32),
    )


#: Candidate leader sets scored per reorganization (padded to this many: one compilation).
N_CANDIDATES = 4


def _best_survivor_set(fn, mission, plan, failure, error):
    """The survivors' leader set with the best outcome, candidates scored in one batch."""
    cands = survivor_leader_sets(mission, plan.perms[min(_segment_at(plan, failure.time), len(plan.perms) - 1)],
                                 failure.agent, N_CANDIDATES)
    plans = [with_failure(mission, plan, failure, c) for c in cands]
    plans += [plans[0]] * (N_CANDIDATES - len(plans))
    res = _evaluate(fn, mission, plans, [failure] * N_CANDIDATES, np.repeat(error, N_CANDIDATES, 0), None, N_CANDIDATES)
    res = {k: v[: len(cands)] for k, v in res.items()}
    score = np.where(res["success"], 0.0, 1e6) + res["objective"]
    return cands[int(np.argmin(score))]


def _gusts(rng, runs, mission, wind):
    """Ornstein-Uhlenbeck gusts (runs, steps, n, d), correlation time 2 s."""
    steps, n, d, dt = mission.steps, mission.n, mission.d, mission.dt
    if wind <= 0:
        return None
    out = np.zeros((runs, steps, n, d))
    g = np.zeros((runs, n, d))
    for k in range(steps):
        g += -g / 2.0 * dt + wind * np.sqrt(dt) * rng.standard_normal((runs, n, d))
        out[:, k] = g
    return out


def _evaluator(mission: Mission):
    """A jit-compiled batch evaluator of failure scenarios for this mission (compiled once per
    batch shape and reused across the batches of one Monte Carlo run)."""
    ctx = context(mission)
    w = dict(mission.weights)

    @jax.jit
    def go(plans, errors, gusts, alive, listening, t_fail, t_detect):
        trajs = simulate_batch(ctx.cfg, ctx.scene, plans, True, None, errors, gusts, events=Events(alive, listening))

        def one(plan, traj, alive_i, tf, td):
            o = _outcome(ctx, mission, w, plan, traj, alive_i[-1], tf, td)
            o["objective"] = total(w, objective_terms(ctx, w, plan, traj))
            return o

        return jax.vmap(one)(plans, trajs, alive, t_fail, t_detect)

    return go


def _evaluate(fn, mission, plans, scenarios, errors, gusts, batch):
    results = []
    for start in range(0, len(plans), batch):
        sl = slice(start, start + batch)
        chunk = plans[sl]
        pad = batch - len(chunk) if len(plans) > batch else 0
        chunk = chunk + [chunk[0]] * pad
        sc = scenarios[sl] + [scenarios[sl][0]] * pad
        stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *[as_device_plan(p) for p in chunk])
        masks = [events_for(mission, f) for f in sc]
        alive = np.stack([a for a, _ in masks])
        listening = np.stack([b for _, b in masks])
        e = np.concatenate([errors[sl], np.repeat(errors[sl][:1], pad, 0)])
        g = None if gusts is None else np.concatenate([gusts[sl], np.repeat(gusts[sl][:1], pad, 0)])
        t_fail = np.array([f.time for f in sc])
        # the loss is noticed after the heartbeat timeout; a dropout needs no detection
        t_detect = t_fail + np.array([0.0 if f.kind == "dropout" else mission.heartbeat_timeout for f in sc])
        out = fn(stacked, jnp.asarray(e), None if g is None else jnp.asarray(g), jnp.asarray(alive),
                 jnp.asarray(listening), jnp.asarray(t_fail), jnp.asarray(t_detect))
        results.append({k: np.asarray(v)[: len(plans[sl])] for k, v in out.items()})
    return {k: np.concatenate([r[k] for r in results]) for k in results[0]}


def _wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, float(centre - half)), min(1.0, float(centre + half))


def montecarlo_closed_loop(mission: Mission, plan: Plan, runs: int, kind: str, controller: str,
                           seed: int = 0, wind: float = 0.1, initial_error: float = 0.05) -> dict:
    """The Monte Carlo of :func:`montecarlo` flown in closed loop with an MPC or PD controller
    (one run after another: use it for tens of runs, not thousands)."""
    from .simulate import Disturbance, simulate

    if kind not in KINDS:
        raise MissionError(f"failure = {kind!r}: expected one of {', '.join(KINDS)}")
    plan = validate_plan(mission, plan)
    rng = np.random.default_rng(seed)
    end = float(plan.waypoint_times[-1])
    out = {"runs": runs, "failure": kind, "controller": controller}
    scenarios = []
    for r in range(runs):
        t_f = float(rng.uniform(0.15, 0.7) * end)
        seg = _segment_at(plan, t_f)
        lead = [int(i) for i in plan.leaders[seg]]
        pool = lead if kind == "leader" else [i for i in range(mission.n) if i not in lead]
        scenarios.append((Failure(kind, int(rng.choice(pool)), t_f, float(rng.uniform(1.0, 3.0))), r))
    for method in ("reorganize", "fixed"):
        ok, rec, col, ms = [], [], 0, []
        for failure, r in scenarios:
            t0 = time.perf_counter()
            traj, met = simulate(mission, plan, controller, Disturbance(wind=wind, initial_error=initial_error),
                                 seed=seed + r, failure=failure, reorganize=method == "reorganize")
            ms.append(1e3 * (time.perf_counter() - t0))
            surv = np.array([i != failure.agent or kind == "dropout" for i in range(mission.n)])
            o = _outcome(context(mission), mission, None, plan, traj, jnp.asarray(surv, float),
                         failure.time, failure.time + (0.0 if kind == "dropout" else mission.heartbeat_timeout))
            ok.append(bool(o["success"]))
            col += bool(o["collision"])
            if bool(o["settled"]):
                rec.append(float(o["recovery_time_s"]))
        lo, hi = _wilson(sum(ok), runs)
        out[method] = {"success_rate": float(np.mean(ok)), "ci95": [lo, hi],
                       "median_recovery_time_s": float(np.median(rec)) if rec else None, "collisions": col,
                       "median_reorganization_ms": None, "recovery_times_s": rec}
    return out
