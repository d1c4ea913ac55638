"""Flying a plan: the closed loop with MPC or PD tracking, failures and the survivors'
reorganization, and Monte Carlo of failure scenarios.
"""

from ._closed_loop import simulate as simulate
from ._failures import best_survivor_set as best_survivor_set
from ._montecarlo import BACKENDS as BACKENDS
from ._montecarlo import SCENARIO_KINDS as SCENARIO_KINDS
from ._montecarlo import Scenario as Scenario
from ._montecarlo import montecarlo as montecarlo
from ._montecarlo import run_scenarios as run_scenarios
from ._montecarlo import sample_scenarios as sample_scenarios
from ._settings import Draws as Draws
from ._settings import FlightSettings as FlightSettings
from .control import CONTROLLERS as CONTROLLERS
from .control import Controller as Controller
from .control import make_controller as make_controller

__all__ = [
    "BACKENDS",
    "CONTROLLERS",
    "Controller",
    "Draws",
    "FlightSettings",
    "SCENARIO_KINDS",
    "Scenario",
    "best_survivor_set",
    "make_controller",
    "montecarlo",
    "run_scenarios",
    "sample_scenarios",
    "simulate",
]
