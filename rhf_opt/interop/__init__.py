"""What leaves the house: run folders (plan.json, metrics.json, trajectories.csv), exports for
flight stacks, validation in an independent simulator (crazyflow), figures."""

from ._crazyflow import DRONES as DRONES
from ._crazyflow import SIMULATORS as SIMULATORS
from ._crazyflow import SimulatorError as SimulatorError
from ._crazyflow import ValidationSettings as ValidationSettings
from ._crazyflow import validate as validate
from ._plotting import animate_run as animate_run
from ._plotting import plot_run as plot_run
from ._run_folder import FIGURES as FIGURES
from ._run_folder import RunFolder as RunFolder
from ._run_folder import read_metrics as read_metrics
from ._run_folder import read_plan as read_plan
from ._run_folder import read_run as read_run
from ._run_folder import read_trajectories as read_trajectories
from ._run_folder import write_run as write_run
from .export import ExportError as ExportError
from .export import export_crazyswarm2 as export_crazyswarm2
from .export import export_mcap as export_mcap
from .export import export_px4 as export_px4

__all__ = [
    "DRONES",
    "ExportError",
    "FIGURES",
    "RunFolder",
    "SIMULATORS",
    "SimulatorError",
    "ValidationSettings",
    "animate_run",
    "export_crazyswarm2",
    "export_mcap",
    "export_px4",
    "plot_run",
    "read_metrics",
    "read_plan",
    "read_run",
    "read_trajectories",
    "validate",
    "write_run",
]
