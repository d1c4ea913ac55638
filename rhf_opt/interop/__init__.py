"""What leaves the house: run folders (plan.json, metrics.json, trajectories.csv), exports for
flight stacks, validation in an independent simulator (crazyflow), figures."""

from ._crazyflow import DRONES, SIMULATORS, SimulatorError, validate
from ._files import (
    CSV_COLUMNS,
    RUN_FILES,
    atomic_write_text,
    check_output,
    clean_metrics,
    flight_samples,
    prepare_output,
    read_plan,
    read_run,
    read_trajectories,
    write_json,
    write_run,
    write_trajectories,
)
from ._plotting import animate_run, plot_run, plt, recovery_histogram
from .export import ExportError, export_crazyswarm2

__all__ = [
    "CSV_COLUMNS",
    "DRONES",
    "RUN_FILES",
    "SIMULATORS",
    "ExportError",
    "SimulatorError",
    "animate_run",
    "atomic_write_text",
    "check_output",
    "clean_metrics",
    "export_crazyswarm2",
    "flight_samples",
    "plot_run",
    "plt",
    "prepare_output",
    "read_plan",
    "read_run",
    "read_trajectories",
    "recovery_histogram",
    "validate",
    "write_json",
    "write_run",
    "write_trajectories",
]
