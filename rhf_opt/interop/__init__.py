"""What leaves the house: run folders (plan.json, metrics.json, trajectories.csv), exports for
flight stacks, validation in an independent simulator (crazyflow), figures."""

from ._crazyflow import DRONES, SIMULATORS, SimulatorError, validate
from ._output import LOCK_NAME, Output, atomic_write_bytes, atomic_write_text, check_output, prepare_output, write_json
from ._plotting import animate_run, plot_run, plt, recovery_histogram, save_figure
from ._run_folder import (
    ANIMATION,
    CSV_COLUMNS,
    FIGURES,
    RUN_FILES,
    RunFolder,
    changed_inputs,
    clean_metrics,
    flight_samples,
    input_digests,
    map_files,
    read_metrics,
    read_plan,
    read_run,
    read_trajectories,
    write_run,
    write_trajectories,
)
from .export import ExportError, export_crazyswarm2, export_mcap, export_px4

__all__ = [
    "ANIMATION",
    "CSV_COLUMNS",
    "FIGURES",
    "LOCK_NAME",
    "Output",
    "RunFolder",
    "atomic_write_bytes",
    "read_metrics",
    "DRONES",
    "RUN_FILES",
    "map_files",
    "SIMULATORS",
    "ExportError",
    "SimulatorError",
    "animate_run",
    "atomic_write_text",
    "check_output",
    "changed_inputs",
    "clean_metrics",
    "input_digests",
    "export_crazyswarm2",
    "export_mcap",
    "export_px4",
    "flight_samples",
    "plot_run",
    "plt",
    "prepare_output",
    "read_plan",
    "read_run",
    "read_trajectories",
    "recovery_histogram",
    "save_figure",
    "validate",
    "write_json",
    "write_run",
    "write_trajectories",
]
