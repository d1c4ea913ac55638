"""The tasks of a sweep as a worker process runs them (plain functions of plain data, picklable
for process pools and Dask).

Importing this module loads nothing heavy, so a fresh worker sets its process up
(:func:`rhf_opt.runtime.configure`: float64, XLA's options and log level, the compilation cache,
through which a worker loads what another compiled before it) before anything imports JAX. On a
cluster, each machine's cache folder is its own (``RHF_OPT_COMPILATION_CACHE`` on each worker):
an executable compiled for one CPU's instructions crashes on another's.
"""

from __future__ import annotations

import ctypes
import functools
import math
import signal
import sys
import threading


@functools.cache
def setup() -> None:
    """Process set-up of a worker (once): the runtime, and its signals. A terminal's Ctrl-C reaches
    the whole process group; the parent decides (it stops the pool and keeps the finished chunks),
    so a worker ignores SIGINT. On Linux a worker also dies with its parent, however the parent
    ends (prctl PR_SET_PDEATHSIG), so no worker is left running."""
    if threading.current_thread() is threading.main_thread():  # a pool's process (a Dask task runs in a thread)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if sys.platform.startswith("linux"):
            ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG
    from . import runtime

    runtime.configure()


@functools.lru_cache(maxsize=16)
def cached_mission(path: str):
    """The mission of a file, loaded once per process."""
    from .mission._load import load_mission

    return load_mission(path)


def plan_task(path: str, method: str, iterations: int, seed: int) -> dict:
    """Plan one mission; returns ``plan.json``'s content."""
    setup()
    from .planning._options import FitSettings, Options
    from .planning._solve import optimize

    mission = cached_mission(path)
    res = optimize(mission, method, seed=seed, options=Options(fit=FitSettings(iterations=iterations)))
    return {"mission": mission.name, **res.plan.to_dict()}


def chunk_task(path: str, plan: dict, controller: str, kind: str, start: int, stop: int, spec: dict) -> list[dict]:
    """Fly scenarios ``start:stop`` of one cell; one row per scenario."""
    setup()
    from .flight._montecarlo import run_scenarios, sample_scenarios
    from .flight._settings import FlightSettings
    from .mission._disturbance import Disturbance
    from .plan._plan import Plan

    mission = cached_mission(path)
    p = Plan.from_dict(plan, mission.transition)
    scenarios = sample_scenarios(mission, p, kind, spec["seed"], range(start, stop), spec["initial_error"])
    res = run_scenarios(
        mission, p, scenarios, "reorganize", controller, seed=spec["seed"],
        disturbance=Disturbance(wind=spec["wind"], noise=spec["noise"]),
        settings=FlightSettings(batch=spec["chunk"], horizon=spec["horizon"]),
    )  # fmt: skip
    rows = []
    for j, sc in enumerate(scenarios):
        f = sc.failure
        rows.append(
            {
                "scenario": sc.index,
                "agent": None if f is None else f.agent,
                "failure_time_s": None if f is None else round(f.time, 6),
                **{k: bool(res[k][j]) for k in ("success", "collision", "waypoints", "settled", "landed")},
                "recovery_time_s": _num(res["recovery_time_s"][j]) if kind != "none" else None,
                "max_formation_error_m": _num(res["max_formation_error_m"][j]),
                "error": None,
            }
        )
    return rows


def _num(x) -> float | None:
    return round(float(x), 9) if math.isfinite(x) else None
