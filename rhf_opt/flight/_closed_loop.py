"""Closed loop: leaders track the plan, followers compute their targets online from the leaders'
*measured* states through the current stress (docs/design.md section 4), a controller (MPC or PD) per
step, the rollout's own step (:mod:`rhf_opt.simulation.dynamics`) with the vehicle's hard limits, seeded
wind gusts and position noise. Each drone estimates the gust acting on it from the velocity change the plant model does
not explain under its command (a disturbance observer, :func:`observe_gust`) and subtracts the
estimate from its command.

Follower i's reference over the horizon is ``sum_j w_ij (p_j,measured + (p*_j(t+k) - p*_j(t)))``:
the leaders' measured positions carried forward by their planned motion, through the follower
weights of the active segment. A solver failure never stops the flight: the controller falls
back (shifted previous solution or braking), the failure is counted and reported.
"""

from __future__ import annotations

import dataclasses
import signal
import time

import numpy as np

from .. import interrupts
from .._arguments import choice
from ..errors import MissionError
from ..mission._disturbance import Disturbance, initial_offsets
from ..mission._disturbance import gusts as ou_gusts
from ..mission._load import as_mission
from ..mission._mission import Mission
from ..plan._check import as_plan, segment_formations
from ..plan._plan import Plan
from ..plan._references import plan_references
from ..result import Result
from ..score._measures import distance
from ..score._metrics import metrics as hard_metrics
from ..simulation import dynamics
from ..simulation._trajectory import Trajectory
from ._events import check_found_obstacles, event_failure, event_log, reveal_steps
from ._failures import best_survivor_set, with_failure
from ._settings import Draws, FlightSettings
from .control._make import CONTROLLERS, make_controller

#: Where a controller that has lost its plan hands over: RTI -> converged solve -> OSQP -> PD.
FALLBACK = {"casadi_rti": "casadi", "casadi": "osqp", "osqp": "pd", "pd": None}
#: A drone farther than this (m) from its planned position, beyond its initial error, has left the plan.
DIVERGENCE_M = 3.0
#: A drone still this far (m) from its planned position at the end has not flown the plan.
FINAL_M = 1.0
#: Solves slower than this (s per drone) are over budget; this many in a row hand over.
SOLVE_BUDGET_S, OVER_BUDGET_STEPS = 0.25, 5
#: This many failed solves in a row hand over too (a controller that only brakes is lost).
FAILING_STEPS = 5


#: Time constant (s) of the gust observer's low-pass filter.
OBSERVER_TAU = 0.2


def observe_gust(g_hat, v1, v1_model, dt: float):
    """One step of each drone's gust observer (a first-order disturbance observer): the velocity
    change the plant model does not explain (``v1_model``: its next velocity under the command
    alone), low-passed over ``OBSERVER_TAU``. Without wind it stays at 0."""
    seen = (v1 - v1_model) / dt
    return g_hat + dt / (dt + OBSERVER_TAU) * (seen - g_hat)


def follower_references(formation, p_meas, v_meas, p_ref, v_ref, a_ref):
    """Horizon references (N+1, n, d) of positions, velocities and accelerations for every
    agent: leaders keep the plan's; followers get ``W (x_L,measured + (x*_L(t+k) - x*_L(t)))``
    for x = p, v through the current stress, and ``W a*_L(t+k)`` (their derivative)."""
    lead, fol, w = list(formation.leaders), list(formation.followers), formation.follower_map
    pr, vr, ar = p_ref.copy(), v_ref.copy(), a_ref.copy()
    if fol:
        for out, meas, plan in ((pr, p_meas, p_ref), (vr, v_meas, v_ref)):
            carried = meas[lead][None] + (plan[:, lead] - plan[:1, lead])
            out[:, fol] = np.einsum("fl,kld->kfd", w, carried)
        ar[:, fol] = np.einsum("fl,kld->kfd", w, a_ref[:, lead])
    return pr, vr, ar


def simulate(
    mission: Mission,
    plan: Plan,
    controller: str = "osqp",
    disturbance: Disturbance | None = None,
    *,
    seed: int = 0,
    failure=None,
    settings: FlightSettings | None = None,
    draws: Draws | None = None,
    progress: bool = False,
) -> Result:
    """Fly ``plan`` in closed loop.

    Returns a :class:`rhf_opt.Result`: the plan flown (with the survivors' reorganization after a
    loss), the flown trajectory, its measures (``metrics``: everything :func:`rhf_opt.score.metrics`
    reports, tracking and formation errors, and the verdict: ``diverged`` when a drone left its
    plan (farther than ``DIVERGENCE_M`` beyond its initial error, ``left_plan_at_s`` the first
    time), went below the floor, became non-finite or ended more than ``FINAL_M`` off
    (``ended_off_plan``), whether or not a fallback controller brought it back) and the run's
    ``stats`` (the controller flown last, solver time per step per drone (median, p95, max, ms),
    solver failures, divergences, fallbacks, ``interrupted_in``, ``wall_time_s``).

    The mission's ``[[events]]`` happen in flight: a loss or dropout as a ``failure``; an
    obstacle found at its time joins the controllers' rows from then (the plan, made without it,
    is flown as it is); a moved waypoint is judged where it moved to. The metrics are those of
    everything revealed (:attr:`rhf_opt.Mission.truth`); ``stats["events"]`` says when each
    happened and was detected.

    ``failure`` (:class:`rhf_opt.mission.Failure`) injects a lost agent (it brakes to a hover,
    its last broadcast is held) or a follower's dropout (it dead-reckons its leaders). With
    ``settings.reorganize`` the survivors switch to their best leader set after the heartbeat
    timeout (:func:`rhf_opt.flight.best_survivor_set`); otherwise they keep their leaders (Zhao
    2018). ``settings`` (:class:`FlightSettings`) also holds the MPC's horizon and the steps flown.

    The disturbance is drawn from ``seed`` (initial error, then gusts, then noise per step)
    unless ``draws`` (:class:`Draws`: the initial offset (n, d), the gusts (steps, n, d)) gives
    them (a Monte Carlo scenario's own draws). ``progress`` shows a tqdm bar on stderr (steps,
    the controller flown, the events met)."""
    mission = as_mission(mission)
    plan = as_plan(plan, mission)
    choice("controller", controller, CONTROLLERS)
    settings = FlightSettings() if settings is None else settings
    if not isinstance(settings, FlightSettings):
        raise TypeError(f"settings: expected rhf_opt.flight.FlightSettings, got {type(settings).__name__}")
    draws = Draws() if draws is None else Draws(*draws)
    if disturbance is not None and not isinstance(disturbance, Disturbance):
        raise TypeError(f"disturbance: expected a Disturbance, got {type(disturbance).__name__}")
    scripted = event_failure(mission, plan)
    if scripted is not None:
        if failure is not None:
            held = f"a {scripted.kind} of agent {scripted.agent}"
            raise MissionError(f"failure: {mission.source}'s [[events]] already hold {held}; pass one or the other")
        failure = scripted
    if failure is not None and failure.loses_agent and settings.reorganize:
        plan = with_failure(mission, plan, failure, best_survivor_set(mission, plan, failure))
    with interrupts.stop_requests():
        return fly(mission, plan, controller, disturbance, seed, failure, settings, draws, progress=progress)


def _progress_bar(mission: Mission, controller: str, total: int):
    from tqdm import tqdm

    return tqdm(total=total, desc=f"{mission.name} [{controller}]", unit="step", leave=False)


def fly(
    mission, plan, controller, disturbance, seed, failure, settings: FlightSettings, draws: Draws, *, progress=False
):
    """:func:`simulate` of a plan derived inside (a failure's reorganization already in it): no
    argument checks, no reorganization of its own."""
    horizon, steps, (initial_offset, gusts) = settings.horizon, settings.steps, draws
    started = time.perf_counter()
    dist = disturbance or Disturbance()
    ctrl = make_controller(controller, mission, horizon)
    pd = make_controller("pd", mission, horizon)
    ref = plan_references(mission, plan)
    p_ref, v_ref, a_ref, seg = ref.p_ref, ref.v_ref, ref.a_ref, ref.seg
    check_found_obstacles(mission, p_ref)
    reveals, known = reveal_steps(mission), mission  # the controllers see what is known at each step
    forms = segment_formations(mission, plan)
    total = mission.steps if steps is None else min(steps, mission.steps)
    n, d, dt, veh = mission.n, mission.d, mission.dt, mission.vehicle
    rng = np.random.default_rng(seed)
    floor = float(mission.environment.bounds[0]) - mission.vehicle.radius
    offset = (
        initial_offsets(rng, p_ref[0], dist.initial_error, floor + 2 * mission.vehicle.radius)
        if initial_offset is None
        else np.asarray(initial_offset)
    )
    if gusts is None:
        gusts = ou_gusts(rng, (total, n, d), dt, dist.wind, dist.wind_time)
    p = p_ref[0] + offset
    v = np.zeros((n, d))
    # the loop has left its plan when a drone is this far off (its initial error allowed for)
    off_plan = DIVERGENCE_M + float(np.linalg.norm(offset, axis=1).max())
    fallbacks, divergences, over_budget, failing, settle_until, left_at = [], 0, 0, 0, 0.0, None
    g_hat = np.zeros((n, d))  # each drone's estimate of the gust acting on it
    pos, vel, acc, times, ferr = [p.copy()], [v.copy()], [], [], [np.zeros(n)]
    failures = 0
    last = p_ref.shape[0] - 1
    alive_t = [np.ones(n, bool)]
    held_p, held_v = p.copy(), v.copy()  # what the followers last heard from each agent
    stale_p, stale_v, stale_t = p.copy(), v.copy(), 0.0  # what a follower in dropout last heard, when
    interrupted = False
    bar = _progress_bar(mission, controller, total) if progress else None
    try:
        for k in range(total):
            if interrupts.requested():  # SIGINT or SIGTERM: stop here and report the flight so far
                interrupted = True
                break
            t = k * dt
            while reveals and k >= reveals[0][0]:  # an obstacle found: the controllers' rows hold it from now
                known = reveals.pop(0)[1]
                ctrl = make_controller(ctrl.name, known, horizon)
            f = forms[seg[k]]
            lead, fol = list(f.leaders), list(f.followers)
            meas_p = p + dist.noise * rng.standard_normal((n, d))
            lost = failure is not None and failure.kind != "dropout" and t >= failure.time
            dropped = (
                failure is not None
                and failure.kind == "dropout"
                and failure.time <= t < failure.time + failure.duration
            )
            alive = np.ones(n, bool)
            if lost:
                alive[failure.agent] = False
            held_p[alive], held_v[alive] = meas_p[alive], v[alive]
            window = np.minimum(np.arange(k, k + horizon + 1), last)
            planned = p_ref[window], v_ref[window], a_ref[window]
            pr, vr, ar = follower_references(f, held_p, held_v, *planned)
            if dropped:  # dead-reckoned: the positions last heard carried on at their velocities
                reckoned = dynamics.dead_reckoned(stale_p, stale_v, t - stale_t)
                spr, svr, sar = follower_references(f, reckoned, stale_v, *planned)
                i = failure.agent
                pr[:, i], vr[:, i], ar[:, i] = spr[:, i], svr[:, i], sar[:, i]
            else:
                stale_p, stale_v, stale_t = held_p.copy(), held_v.copy(), t
            t0 = time.perf_counter()
            try:
                a, ok = ctrl(meas_p, v, pr, vr, ar)
                a = np.asarray(a, dtype=np.float64)
            except (ArithmeticError, RuntimeError, ValueError):  # a solver that raises has failed this step
                a, ok = np.full((n, d), np.nan), False
            times.append((time.perf_counter() - t0) / n)
            over_budget = over_budget + 1 if times[-1] > SOLVE_BUDGET_S else 0
            if not np.all(np.isfinite(a)):
                ok = False
                a = np.asarray(pd(meas_p, v, pr, vr, ar)[0])  # never fly a non-finite command
            failures += not ok
            failing = 0 if ok else failing + 1
            # compensate the estimated gust, within the vehicle's acceleration limit
            a = dynamics.clip_norm(a - g_hat, veh.max_accel)
            if lost:
                a[failure.agent] = dynamics.brake(v[failure.agent][None], mission.gains.kv_leader, veh.max_accel)[0]
            p1, v1 = dynamics.plant_step(p, v, a + gusts[k], dt, veh.max_speed, veh.max_accel, flown=True)
            g_hat = observe_gust(g_hat, v1, dynamics.flown_velocity(v, a, dt, veh.max_speed), dt)
            p = p1
            acc.append((v1 - v) / dt)
            v = v1
            pos.append(p.copy())
            vel.append(v.copy())
            target = np.zeros(n)
            if fol:
                target[fol] = distance(p[fol] - f.follower_map @ p[lead])
            ferr.append(np.where(alive, target, 0.0))  # a lost agent is out of the formation
            # divergence: off the plan, below the floor, non-finite, or too slow; hand over
            err = distance(p - p_ref[min(k + 1, last)])[alive]
            bad = (
                not np.all(np.isfinite(p))
                or err.max(initial=0.0) > off_plan
                or (d == 3 and bool(np.any(p[alive, -1] < floor)))
            )
            if bad and left_at is None:
                left_at = round(t + dt, 4)
            slow, lost = over_budget >= OVER_BUDGET_STEPS, failing >= FAILING_STEPS
            if (bad or slow or lost) and t >= settle_until:
                divergences += 1
                nxt = FALLBACK[ctrl.name]
                if nxt is not None:
                    reason = (
                        "left the plan"
                        if bad
                        else "over its time budget"
                        if slow
                        else f"its solver failed {FAILING_STEPS} times in a row"
                    )
                    fallbacks.append({"time_s": round(t + dt, 4), "from": ctrl.name, "to": nxt, "reason": reason})
                    ctrl = make_controller(nxt, known, horizon)
                    over_budget = failing = 0
                settle_until = t + 1.0  # give the new controller a second before judging again
            alive_t.append(alive)
            if bar is not None:
                met = sum(e.time <= t for e in mission.events)
                bar.set_postfix_str(
                    f"{ctrl.name}, t = {t + dt:.1f} s" + (f", {met} events" if met else ""), refresh=False
                )
                bar.update(1)
    except KeyboardInterrupt:  # outside a stop_requests block (another thread's caller): the same
        interrupted = True
    if bar is not None:
        bar.close()
    T = min(len(pos), len(vel), len(ferr), len(alive_t), len(acc) + 1, len(times) + 1)
    if T < 2:  # stopped before the first step: no flight to report
        raise interrupts.Interrupted(interrupts.received() or signal.SIGINT)
    pos, vel, ferr, alive_t, acc, times = pos[:T], vel[:T], ferr[:T], alive_t[:T], acc[: T - 1], times[: T - 1]
    acc.append(acc[-1])
    leader_mask = (ref.weights @ ref.masks)[:T]
    traj = Trajectory(
        ref.t[:T],
        np.array(pos),
        np.array(vel),
        np.array(acc),
        p_ref[:T],
        v_ref[:T],
        leader_mask,
        np.asarray(plan.perms)[seg[:T]],
        seg[:T],
        ref.heading[:T],
        ref.shape[:T],
        np.array(ferr),
    )
    final = distance(np.asarray(pos[-1]) - p_ref[T - 1])[np.asarray(alive_t[-1])]
    below = d == 3 and bool(np.any(np.array(pos)[..., -1] < floor))
    # a flight that left its plan failed, even where a fallback brought it back: a drone metres
    # off its place in the formation is what the plan was to prevent
    ended_off = bool(final.max(initial=0.0) > FINAL_M)
    diverged = bool(not np.all(np.isfinite(np.array(pos))) or below or ended_off or left_at is not None)
    # judged against everything the events reveal (obstacles found late, waypoints moved)
    truth = mission.truth
    sub = dataclasses.replace(truth, horizon=(T - 1) * dt) if T - 1 < mission.steps else truth
    met = hard_metrics(sub, plan, traj)
    lead_mask = leader_mask > 0.5
    alive_t = np.array(alive_t)
    err = distance(traj.positions - p_ref[:T])
    fe = np.array(ferr)[~lead_mask & alive_t]
    lead_mask = lead_mask & alive_t
    ms = 1e3 * np.array(times)
    met.update(
        tracking_err_mean_m=float(err[lead_mask].mean()),
        tracking_err_max_m=float(err[lead_mask].max()),
        formation_err_mean_m=float(fe.mean()) if fe.size else 0.0,
        formation_err_max_m=float(fe.max()) if fe.size else 0.0,
        diverged=diverged,
        left_plan_at_s=left_at,
        ended_off_plan=ended_off,
    )
    stats = {
        "controller": ctrl.name,
        "horizon": horizon,
        "solver_ms_per_drone_median": float(np.median(ms)),
        "solver_ms_per_drone_p95": float(np.percentile(ms, 95)),
        "solver_ms_per_drone_max": float(ms.max()),
        "solver_failures": int(failures),
        "divergences": int(divergences),
        "fallbacks": fallbacks,
        "final_controller": ctrl.name,
        "events": event_log(mission, failure),
        "interrupted_in": "flight" if interrupted else None,
        "wall_time_s": time.perf_counter() - started,
    }
    return Result(plan, traj, met, stats)
