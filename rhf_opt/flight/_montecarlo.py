"""One Monte Carlo of failures, flown by the batched JAX rollout or by a closed-loop controller.

Scenario ``k`` of a (mission, failure kind, seed) draws its numbers from its own
``numpy.random.SeedSequence(seed, spawn_key=(mission, kind, k, stream))``: the failure time
(15-70% of the route), the failed agent (a leader or a follower of the segment in force then),
a dropout's length (1-3 s), the initial position errors and the wind gusts. So the same seed
gives the same scenarios to every backend, every batch size and every worker of a sweep, and
scenario ``k`` does not depend on how many others are drawn.

With reorganization the survivors switch, at detection, to their best leader set: the candidate
sets are scored together in one batched rollout of the nominal scenario (no noise), so the
choice depends only on (lost agent, segment) and is the same for both backends. A run succeeds
when no bodies touch, every waypoint still ahead at the failure is reached, and the survivors'
formation error is back under the mission's threshold for the last 2 s.
"""

from __future__ import annotations

import dataclasses
import time
import zlib

import jax.numpy as jnp
import numpy as np

from .. import interrupts
from .._arguments import choice, integer
from ..errors import FormationError, MissionError
from ..geometry._formation import Formation
from ..mission._disturbance import Disturbance, gusts, initial_offsets
from ..mission._load import as_mission
from ..mission._mission import FAILURE_KINDS, Failure, Mission
from ..plan._check import as_plan
from ..plan._plan import Plan, segment_at
from ..plan._references import planned_start
from ..planning._options import FitSettings, Options
from ..planning._solve import optimize
from ..result import Result
from ._closed_loop import fly
from ._failures import (
    best_survivor_set,
    detection_time,
    evaluator,
    outcome,
    run_failure_batch,
    with_failure,
    with_noop_switch,
)
from ._settings import Draws, FlightSettings
from .control._make import CONTROLLERS

#: What a scenario injects: nothing, or one failure of a kind.
SCENARIO_KINDS = ("none", *FAILURE_KINDS)
BACKENDS = ("rollout", *CONTROLLERS)
#: How the survivors answer a lost agent: reorganize, or keep their leaders (Zhao 2018).
#: What each Monte Carlo run draws from its seed by default: gusts and initial errors, no noise.
MONTE_CARLO_DISTURBANCE = Disturbance(wind=0.1, initial_error=0.05)
RESPONSES = ("reorganize", "fixed")
_EVENTS, _GUSTS, _NOISE = 0, 1, 2  # independent random streams of a scenario


@dataclasses.dataclass(frozen=True)
class Scenario:
    index: int
    kind: str
    failure: Failure | None
    initial_error: np.ndarray  # (n, d) m


def _rng(seed: int, mission: Mission, kind: str, k: int, stream: int) -> np.random.Generator:
    key = (zlib.crc32(mission.name.encode()), SCENARIO_KINDS.index(kind), int(k), stream)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def check_kind(kind: str) -> None:
    if kind not in SCENARIO_KINDS:
        raise MissionError(f"failure = {kind!r}: expected one of {', '.join(SCENARIO_KINDS)}")


def sample_scenarios(
    mission: Mission, plan: Plan, kind: str, seed: int, indices, initial_error: float = 0.05
) -> list[Scenario]:
    """Scenarios ``indices`` of (mission, kind, seed); see the module doc."""
    check_kind(kind)
    end = float(plan.waypoint_times[-1])
    start, floor = planned_start(mission, plan), float(mission.environment.bounds[0]) + mission.vehicle.radius
    out = []
    for k in indices:
        rng = _rng(seed, mission, kind, k, _EVENTS)
        t_f = float(rng.uniform(0.15, 0.7) * end)
        failure = None
        if kind != "none":
            seg = segment_at(plan.switch_times, t_f)
            lead = [int(i) for i in plan.leaders[seg]]
            pool = lead if kind == "leader" else [i for i in range(mission.n) if i not in lead]
            if not pool:
                raise MissionError(
                    f"failure = {kind!r}: plan segment {seg} has no follower to fail "
                    "(every agent leads); use failure = 'leader'"
                )
            duration = float(rng.uniform(1.0, 3.0)) if kind == "dropout" else 0.0
            failure = Failure(kind, pool[int(rng.integers(len(pool)))], t_f, duration)
        out.append(Scenario(int(k), kind, failure, initial_offsets(rng, start, initial_error, floor)))
    return out


def scenario_gusts(mission: Mission, seed: int, sc: Scenario, wind: float) -> np.ndarray | None:
    """The scenario's gusts (steps, n, d), or None without wind."""
    if wind <= 0:
        return None
    rng = _rng(seed, mission, sc.kind, sc.index, _GUSTS)
    return gusts(rng, (mission.steps, mission.n, mission.d), mission.dt, wind)


def run_scenarios(
    mission: Mission,
    plan: Plan,
    scenarios: list[Scenario],
    method: str = "reorganize",
    backend: str = "rollout",
    *,
    seed: int = 0,
    disturbance: Disturbance = MONTE_CARLO_DISTURBANCE,
    settings: FlightSettings | None = None,
    survivors: dict | None = None,
) -> dict[str, np.ndarray]:
    """Fly ``scenarios`` and return per-scenario arrays: ``success``, ``collision``, ``waypoints``,
    ``settled``, ``landed`` (no viable leader set remained), ``recovery_time_s``,
    ``max_formation_error_m`` and ``reorganization_ms`` (NaN where nothing was reorganized).

    ``backend`` "rollout" flies them in vmapped batches of ``settings.batch`` (each padded to it:
    one compilation, and the same numbers however the scenarios are chunked); a controller name
    flies each in closed loop (:func:`rhf_opt.flight.simulate`), with ``disturbance.noise``. The
    gusts are drawn at ``disturbance.wind``; the initial errors are the scenarios' own.
    ``survivors`` caches the survivors' leader set per (lost agent, segment) across calls.
    """
    if method not in RESPONSES:
        raise MissionError(f"method = {method!r}: expected one of {', '.join(RESPONSES)}")
    if backend not in BACKENDS:
        raise MissionError(f"backend = {backend!r}: expected one of {', '.join(BACKENDS)}")
    settings = FlightSettings() if settings is None else settings
    wind, noise, batch = disturbance.wind, disturbance.noise, settings.batch
    if backend == "rollout" and noise > 0:
        raise MissionError("noise: the batched rollout has no measurement model; use a closed-loop controller")
    n_sc = len(scenarios)
    keys = ("success", "collision", "waypoints", "settled")
    res = {k: np.zeros(n_sc, bool) for k in keys}
    res.update(
        landed=np.zeros(n_sc, bool),
        recovery_time_s=np.full(n_sc, np.nan),
        max_formation_error_m=np.full(n_sc, np.nan),
        reorganization_ms=np.full(n_sc, np.nan),
    )
    flown, chosen = [], ({} if survivors is None else survivors)
    for j, sc in enumerate(scenarios):
        f = sc.failure
        if f is None:
            flown.append(plan)
        elif method == "fixed" or not f.loses_agent:  # a dropout loses nobody: no reorganization
            flown.append(with_noop_switch(mission, plan, f))
        else:
            key = (f.agent, segment_at(plan.switch_times, detection_time(mission, f)))
            t0 = time.perf_counter()
            try:
                if key not in chosen:
                    chosen[key] = best_survivor_set(mission, plan, f)
                seg = min(segment_at(plan.switch_times, f.time), len(plan.leaders) - 1)
                Formation.create(mission.nominal, plan.leaders[seg].tolist(), plan.perms[seg].tolist()).reorganize(
                    lost=f.agent
                )
            except FormationError:
                res["landed"][j] = True
                flown.append(None)
                continue
            res["reorganization_ms"][j] = 1e3 * (time.perf_counter() - t0)
            flown.append(with_failure(mission, plan, f, chosen[key]))
    todo = [j for j in range(n_sc) if flown[j] is not None]
    if backend == "rollout":
        fn = evaluator(mission)
        for start in range(0, len(todo), batch):
            idx = todo[start : start + batch]
            gs = [scenario_gusts(mission, seed, scenarios[j], wind) for j in idx]
            out = run_failure_batch(
                fn,
                mission,
                [flown[j] for j in idx],
                [scenarios[j].failure for j in idx],
                np.stack([scenarios[j].initial_error for j in idx]),
                None if wind <= 0 else np.stack(gs),
                batch,
            )
            for k in (*keys, "recovery_time_s", "max_formation_error_m"):
                res[k][idx] = out[k]
    else:
        for j in todo:
            sc = scenarios[j]
            noise_seed = int(_rng(seed, mission, sc.kind, sc.index, _NOISE).integers(2**31))
            gusts_j = scenario_gusts(mission, seed, sc, wind)
            flight = dataclasses.replace(settings, steps=None)
            traj = fly(
                mission, flown[j], backend, Disturbance(noise=noise), noise_seed, sc.failure, flight,
                Draws(sc.initial_error, gusts_j),
            ).trajectory  # fmt: skip
            f = sc.failure
            alive = np.array([f is None or not f.loses_agent or i != f.agent for i in range(mission.n)], float)
            o = outcome(
                mission,
                plan,
                traj,
                jnp.asarray(alive),
                0.0 if f is None else f.time,
                0.0 if f is None else detection_time(mission, f),
            )
            for k, v in o.items():
                res[k][j] = np.asarray(v)
    return res


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score 95% interval of a success rate k/n."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, float(centre - half)), min(1.0, float(centre + half))


def summarize(res: dict, kind: str) -> dict:
    """Success rate with its Wilson interval, recovery, collisions and reorganization cost."""
    ok = res["success"]
    lo, hi = wilson_interval(int(ok.sum()), len(ok))
    settled = res["settled"] & ~res["landed"] & (kind != "none")
    rec = res["recovery_time_s"][settled]
    ms = res["reorganization_ms"][np.isfinite(res["reorganization_ms"])]
    fe = res["max_formation_error_m"][np.isfinite(res["max_formation_error_m"])]
    return {
        "success_rate": float(ok.mean()) if len(ok) else 0.0,
        "ci95": [lo, hi],
        "median_recovery_time_s": float(np.median(rec)) if rec.size else None,
        "collisions": int(res["collision"].sum()),
        "landed": int(res["landed"].sum()),
        "max_formation_error_m": float(fe.max()) if fe.size else None,
        "median_reorganization_ms": float(np.median(ms)) if ms.size else None,
        "recovery_times_s": rec.round(4).tolist(),
    }


#: Adam iterations of the fixed baseline fitted when :func:`montecarlo` gets no plan: only its
#: leg durations are free, a handful of variables.
TIMING_ITERATIONS = 30


def default_plan(mission: Mission) -> Plan:
    """The plan :func:`montecarlo` flies when given none: the fixed baseline with its timing fitted
    (the unfitted schedule may not even reach the route's end)."""
    return optimize(mission, "fixed", options=Options(fit=FitSettings(iterations=TIMING_ITERATIONS))).plan


def montecarlo(
    mission: Mission,
    plan: Plan | None = None,
    runs: int = 1000,
    kind: str = "leader",
    *,
    seed: int = 0,
    disturbance: Disturbance = MONTE_CARLO_DISTURBANCE,
    controller: str | None = None,
    settings: FlightSettings | None = None,
) -> Result:
    """Seeded Monte Carlo of single failures, with and without reorganization.

    ``plan`` None flies :func:`default_plan`. ``controller`` None flies the batched rollout; a
    controller name flies each run in closed loop (slower: tens of runs, or use a sweep).
    ``disturbance`` gives the wind, the initial error and (closed loop only) the position noise
    each run draws from its seed (default :data:`MONTE_CARLO_DISTURBANCE`); ``settings`` the
    MPC's horizon and the ``batch`` of scenarios flown at once.

    Returns a :class:`rhf_opt.Result`: the plan flown, its ``metrics`` one summary per response
    (``{"reorganize": STATS, "fixed": STATS}``, STATS from :func:`summarize`: success rate with
    its Wilson 95% interval, collisions, recovery times) and the run's ``stats`` (``runs``,
    ``failure``, ``controller``, ``runs_done``, ``interrupted_in``, ``wall_time_s``).

    The runs go in chunks of ``settings.batch`` scenarios, each flown both ways; SIGINT or SIGTERM stops
    after the chunk in flight, and the statistics are those of the runs done
    (``interrupted_in`` "scenarios", ``runs_done`` below ``runs``).
    """
    started = time.perf_counter()
    mission = as_mission(mission)
    check_kind(kind)
    runs = integer("runs", runs, 1)
    seed = integer("seed", seed, 0)
    if controller is not None:
        choice("controller", controller, CONTROLLERS)
    if not isinstance(disturbance, Disturbance):
        raise TypeError(f"disturbance: expected a Disturbance, got {type(disturbance).__name__}")
    settings = FlightSettings() if settings is None else settings
    if not isinstance(settings, FlightSettings):
        raise TypeError(f"settings: expected rhf_opt.flight.FlightSettings, got {type(settings).__name__}")
    with interrupts.stop_requests():
        plan = default_plan(mission) if plan is None else as_plan(plan, mission)
        scenarios = sample_scenarios(mission, plan, kind, seed, range(runs), disturbance.initial_error)
        size = min(settings.batch, runs)
        parts: dict[str, list[dict]] = {method: [] for method in RESPONSES}
        survivors: dict = {}
        done = 0
        for start in range(0, runs, size):
            if interrupts.requested():
                break
            chunk = scenarios[start : start + size]
            for method in RESPONSES:
                parts[method].append(
                    run_scenarios(
                        mission,
                        plan,
                        chunk,
                        method,
                        controller or "rollout",
                        seed=seed,
                        disturbance=disturbance,
                        settings=dataclasses.replace(settings, batch=size),
                        survivors=survivors,
                    )  # fmt: skip
                )
            done += len(chunk)
    measures = {}
    for method in RESPONSES:
        res = {k: np.concatenate([p[k] for p in parts[method]]) for k in parts[method][0]} if done else None
        measures[method] = summarize(res, kind) if res is not None else summarize(_empty(), kind)
    stats = {
        "runs": int(runs),
        "failure": kind,
        "controller": controller or "rollout",
        "runs_done": done,
        "interrupted_in": "scenarios" if done < runs else None,
        "wall_time_s": time.perf_counter() - started,
    }
    return Result(plan, None, measures, stats)


def _empty() -> dict:
    """:func:`run_scenarios`'s arrays for no scenario."""
    flags = {k: np.zeros(0, bool) for k in ("success", "collision", "waypoints", "settled", "landed")}
    return {**flags, **{k: np.zeros(0) for k in ("recovery_time_s", "max_formation_error_m", "reorganization_ms")}}
