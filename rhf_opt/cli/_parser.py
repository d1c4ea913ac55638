"""The ``rhf-opt`` argument parser: every choice read from the module that owns it."""

from __future__ import annotations

import argparse

import numpy as np

from .. import __version__
from ..flight.control._make import CONTROLLERS
from ..geometry._shapes import SHAPES
from ..interop._crazyflow import DRONES, SIMULATORS
from ..interop.export import FORMATS
from ..interop.export._crazyswarm2 import PIECES_MAX
from ..interop.export._preflight import YAW_MODES
from ..mission._mission import FAILURE_KINDS
from ..planning._options import FitSettings
from ..planning._solve import METHODS
from . import _folders, _planning


def _count(minimum: int, maximum: int = 2**31 - 1):
    """argparse type: an integer in [minimum, maximum] (a clean usage error, exit 2, otherwise)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} must be at least {minimum}")
        if value > maximum:
            raise argparse.ArgumentTypeError(f"{value} is more than {maximum}")
        return value

    return parse


def _bounded(text: str, low: float, strict: bool) -> float:
    """argparse type's core: a finite number >= ``low`` (> ``low`` when ``strict``)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (np.isfinite(value) and (value > low if strict else value >= low)):
        raise argparse.ArgumentTypeError(f"{text} must be a finite number {'>' if strict else '>='} {low:g}")
    return value


def _amount(text: str) -> float:
    """argparse type: a finite number >= 0."""
    return _bounded(text, 0.0, strict=False)


def _positive(text: str) -> float:
    """argparse type: a finite number > 0 (one message for zero and negatives alike)."""
    return _bounded(text, 0.0, strict=True)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rhf-opt", description="Plan affine drone formations with hierarchical reorganization."
    )
    parser.add_argument("--version", action="version", version=f"rhf-opt {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("info", help="viable leader sets and role permutations of a bundled shape")
    p.add_argument("shape", help=f"a bundled shape: {', '.join(SHAPES)}")
    p.add_argument("--size", type=_positive, default=None, help="side length (default: the shape's own)")
    p.add_argument("--leaders", type=_count(1, 1000), default=None, help="leader-set size (default d+1)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_planning.cmd_info)

    p = sub.add_parser("check", help="validate a mission file (and a plan for it) without running anything")
    p.add_argument("mission", help="a mission TOML file")
    p.add_argument("--plan", default=None, help="a plan.json to check against the mission")
    p.set_defaults(func=_planning.cmd_check)
    p = sub.add_parser("scan", help="sample a mission's obstacles into a PLY point cloud, as a lidar would")
    p.add_argument("mission", help="a mission TOML file with analytic obstacles")
    p.add_argument("--out", required=True, help="the point cloud to write (*.ply)")
    p.add_argument("--spacing", type=_positive, default=0.05, help="distance between surface points (m)")
    p.add_argument("--noise", type=_amount, default=0.0, help="standard deviation of each point's noise (m)")
    p.add_argument("--seed", type=_count(0), default=0, help="seed of the noise")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.set_defaults(func=_planning.cmd_scan)

    def common(p):
        p.add_argument("mission", help="a mission TOML file (see problems/)")
        p.add_argument("--out", required=True, help="output folder")
        p.add_argument("--seed", type=_count(0), default=0)
        p.add_argument(
            "--iterations",
            type=_count(1, 100_000),
            default=FitSettings.iterations,
            help="Adam iterations per start (then an L-BFGS polish)",
        )
        p.add_argument(
            "--budget",
            type=_positive,
            default=None,
            metavar="SECONDS",
            help="wall-time budget from the start of planning: the search stops there with the best plan so far "
            "(default: its set generations, the same plan for the same seed). It cannot cut short what comes first, "
            "compiling the mission's programs and fitting the baselines (tens of seconds with an empty compilation "
            "cache, docs/runtime.md)",
        )
        p.add_argument("--force", action="store_true", help="overwrite results already in --out")
        p.add_argument("--quiet", action="store_true", help="no progress bar")
        p.add_argument("--no-figures", action="store_true", help="skip the PNG figures and report.html")

    p = sub.add_parser("optimize", help="plan a mission: plan.json, metrics.json, trajectories.csv, figures")
    common(p)
    p.add_argument("--method", choices=METHODS, default="optimized")
    p.set_defaults(func=_planning.cmd_optimize)
    p = sub.add_parser("compare", help="run fixed, heuristic and optimized: compare.json, compare.md")
    common(p)
    p.set_defaults(func=_planning.cmd_compare)
    p = sub.add_parser("simulate", help="fly a plan in closed loop with MPC or PD tracking")
    p.add_argument("mission")
    p.add_argument("--plan", required=True, help="a plan.json written by optimize")
    p.add_argument("--controller", choices=CONTROLLERS, default="osqp")
    p.add_argument("--out", required=True)
    p.add_argument("--horizon", type=_count(1, 1000), default=20, help="MPC horizon (steps)")
    p.add_argument("--wind", type=_amount, default=0.0, help="gust strength (m/s^2, seeded)")
    p.add_argument("--noise", type=_amount, default=0.0, help="position measurement noise (m)")
    p.add_argument("--initial-error", type=_amount, default=0.0, help="initial position error (m)")
    p.add_argument("--seed", type=_count(0), default=0)
    p.add_argument("--force", action="store_true")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures and report.html")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_planning.cmd_simulate)
    p = sub.add_parser("montecarlo", help="seeded failures with and without reorganization: montecarlo.json")
    p.add_argument("mission")
    p.add_argument("--runs", type=_count(1, 1_000_000), default=1000)
    p.add_argument(
        "--failure", choices=FAILURE_KINDS, default=None, help="default: the mission's [failure] kind, else leader"
    )
    p.add_argument("--out", required=True)
    p.add_argument("--plan", default=None, help="a plan.json (default: the fixed schedule)")
    p.add_argument(
        "--controller",
        choices=CONTROLLERS,
        default=None,
        help="fly each run in closed loop with this controller (slower)",
    )
    p.add_argument("--batch", type=_count(1, 100_000), default=250, help="scenarios per vmapped batch")
    p.add_argument("--seed", type=_count(0), default=0)
    p.add_argument("--json", action="store_true", help="print montecarlo.json to stdout")
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=_planning.cmd_montecarlo)
    p = sub.add_parser("sweep", help="missions x controllers x failures x seeds on a local pool or a Dask cluster")
    p.add_argument("spec", help="a sweep spec TOML (see the README)")
    p.add_argument("--out", required=True)
    p.add_argument("--workers", type=_count(1, 1024), default=None, help="local worker processes (default: the cores)")
    p.add_argument("--address", default=None, help="a Dask scheduler, e.g. tcp://HOST:8786 (needs '.[dask]')")
    p.add_argument("--resume", action="store_true", help="skip the chunks already written in --out")
    p.add_argument("--force", action="store_true", help="overwrite a finished sweep in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_folders.cmd_sweep)
    p = sub.add_parser("export", help="a run folder as Crazyswarm2 trajectories, PX4 setpoints or a ROS 2 MCAP log")
    p.add_argument("dir", help="a run folder written by optimize or simulate")
    p.add_argument("--format", choices=FORMATS, default="crazyswarm2")
    p.add_argument("--rate", type=_positive, default=None, help="px4: setpoints/s (50); mcap: poses and markers/s (10)")
    p.add_argument("--out", required=True)
    p.add_argument(
        "--pieces",
        type=_count(2, PIECES_MAX),
        default=PIECES_MAX,
        help=f"pieces of a one-load flight, 2 to {PIECES_MAX} (longer flights are chunked)",
    )
    p.add_argument(
        "--tolerance",
        type=_positive,
        default=None,
        help="crazyswarm2: largest position error allowed (m; default a fifth of the mission's safety margin)",
    )
    p.add_argument("--altitude", type=_positive, default=1.0, help="flight height of a 2D mission (m)")
    p.add_argument("--yaw", choices=YAW_MODES, default="zero", help="zero, or the direction of flight")
    p.add_argument(
        "--allow-infeasible",
        action="store_true",
        help="write even if the plan or the written curves (as the vehicle flies them) break a safety constraint",
    )
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=_folders.cmd_export)
    p = sub.add_parser("validate", help="fly a run folder in an independent quadrotor simulator (crazyflow)")
    p.add_argument("dir", help="a run folder written by optimize or simulate")
    p.add_argument("--sim", choices=SIMULATORS, default="crazyflow")
    p.add_argument("--out", required=True)
    p.add_argument("--drone", choices=DRONES, default="cf2x_L250")
    p.add_argument(
        "--worlds", type=_count(1, 4096), default=1, help="independent worlds (own noise and gusts) in one batch"
    )
    p.add_argument("--wind", type=_amount, default=0.0, help="gust strength (m/s^2, seeded)")
    p.add_argument("--initial-error", type=_amount, default=0.02, help="initial position error per axis (m)")
    p.add_argument("--altitude", type=_positive, default=1.0, help="flight height of a 2D mission (m)")
    p.add_argument("--seed", type=_count(0), default=0)
    p.add_argument("--python", default=None, help="an interpreter with crazyflow installed (default: this one)")
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=_folders.cmd_validate)
    p = sub.add_parser("plot", help="figures of a run folder (trajectories.png, speeds.png)")
    p.add_argument("dir", help="a run folder written by optimize, compare or simulate")
    p.add_argument("--force", action="store_true", help="overwrite the figures already there")
    p.set_defaults(func=_folders.cmd_plot)
    p = sub.add_parser("report", help="one self-contained HTML page of a run or compare folder (report.html)")
    p.add_argument("dir", help="a run folder written by optimize or simulate, or a compare folder")
    p.add_argument("--out", default=None, help="the page to write (default: DIR/report.html)")
    p.add_argument("--force", action="store_true", help="overwrite an existing report")
    p.set_defaults(func=_folders.cmd_report)
    p = sub.add_parser("animate", help="animation.gif of a run folder")
    p.add_argument("dir", help="a run folder written by optimize, compare or simulate")
    p.add_argument("--frames", type=_count(2, 10_000), default=80)
    p.add_argument("--force", action="store_true", help="overwrite the animation already there")
    p.set_defaults(func=_folders.cmd_animate)
    return parser
