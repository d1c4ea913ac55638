"""Flying a plan: the closed loop with MPC or PD tracking, failures and the survivors'
reorganization, and Monte Carlo of failure scenarios.
"""

from ._closed_loop import DIVERGENCE_M, FALLBACK, FINAL_M, follower_references, observe_gust, simulate
from ._failures import (
    N_CANDIDATES,
    best_survivor_set,
    detection_time,
    evaluator,
    events_for,
    outcome,
    run_failure_batch,
    survivor_leader_sets,
    with_failure,
    with_noop_switch,
)
from ._montecarlo import (
    BACKENDS,
    RESPONSES,
    SCENARIO_KINDS,
    TIMING_ITERATIONS,
    Scenario,
    default_plan,
    montecarlo,
    run_scenarios,
    sample_scenarios,
    summarize,
    wilson_interval,
)
from .control import CONTROLLERS, Controller, make_controller

__all__ = [
    "BACKENDS",
    "CONTROLLERS",
    "DIVERGENCE_M",
    "FALLBACK",
    "FINAL_M",
    "N_CANDIDATES",
    "RESPONSES",
    "SCENARIO_KINDS",
    "Controller",
    "TIMING_ITERATIONS",
    "Scenario",
    "best_survivor_set",
    "default_plan",
    "detection_time",
    "events_for",
    "evaluator",
    "follower_references",
    "make_controller",
    "montecarlo",
    "observe_gust",
    "outcome",
    "run_failure_batch",
    "run_scenarios",
    "sample_scenarios",
    "simulate",
    "summarize",
    "survivor_leader_sets",
    "wilson_interval",
    "with_failure",
    "with_noop_switch",
]
