"""The commands that read a run folder or a sweep spec: sweep, export, validate, plot, report, animate."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..errors import MissionError, UnsafeExport
from ..interop._crazyflow import ValidationSettings, validate
from ..interop._output import Output
from ..interop._plotting import animate_run, plot_run
from ..interop._run_folder import ANIMATION, FIGURES, read_run
from ..interop.export._crazyswarm2 import export_crazyswarm2
from ..interop.export._mcap import export_mcap
from ..interop.export._px4 import export_px4
from ..interop.report._page import report
from ..score._safety import describe
from ..sweeps._report import summary_table
from ..sweeps._spec import load_sweep
from ..sweeps._sweep import sweep
from ._planning import interrupted_exit


def _executor(address: str):
    """A Dask cluster's executor and its thread count, or a clear error."""
    try:
        from distributed import Client
    except ImportError:
        raise MissionError("--address needs Dask: pip install -e '.[dask]'") from None
    try:
        client = Client(address, timeout="20s")
    except (OSError, ValueError, TypeError) as exc:  # unreachable, or not an address (a bad port, a bad IPv6)
        raise MissionError(f"--address {address}: cannot reach a Dask scheduler there ({exc})") from None
    return client.get_executor(pure=False), sum(client.nthreads().values())


def cmd_sweep(args) -> int:
    spec = load_sweep(args.spec)
    executor, workers = _executor(args.address) if args.address else (None, args.workers)
    try:
        res = sweep(spec, executor, out=args.out, workers=workers, resume=args.resume, force=args.force,
                    progress=not args.quiet)  # fmt: skip
    except KeyboardInterrupt:
        print(f"rhf-opt: interrupted; the finished chunks are kept: rerun with --resume --out {args.out}",
              file=sys.stderr)  # fmt: skip
        return interrupted_exit()
    print(summary_table(res), end="")
    runs, wall, engine = res.metrics["runs"], res.stats["wall_time_s"], res.stats["engine"]
    print(f"{runs} runs in {wall:.1f} s on {engine}; wrote {Path(args.out) / 'sweep.json'}")
    return 0


def cmd_export(args) -> int:
    if args.format == "crazyswarm2" and args.rate is not None:
        raise MissionError("--rate: Crazyswarm2 flies polynomials, not setpoints (--rate is for px4 and mcap)")
    if args.format != "crazyswarm2" and args.tolerance is not None:
        raise MissionError(f"--tolerance: only crazyswarm2 fits curves; {args.format} writes the plan's samples")
    common = {"altitude": args.altitude, "allow_infeasible": args.allow_infeasible, "force": args.force}
    try:
        if args.format == "px4":
            res = export_px4(args.dir, args.out, rate=args.rate or 50.0, yaw=args.yaw, **common)
            keys = ("format", "rate_hz", "max_position_error_m", "feasible", "wall_time_s")
            print(json.dumps({k: res[k] for k in keys} | {"setpoints": [d["setpoints"] for d in res["drones"]]}))
        elif args.format == "mcap":
            res = export_mcap(args.dir, args.out, rate=args.rate or 10.0, **common)
            print(json.dumps({k: res[k] for k in ("format", "file", "rate_hz", "bytes", "feasible", "wall_time_s")}))
        else:
            res = export_crazyswarm2(args.dir, args.out, pieces=args.pieces, tolerance=args.tolerance, yaw=args.yaw,
                                     **common)  # fmt: skip
            keys = (
                "format",
                "tolerance_m",
                "max_position_error_m",
                "max_velocity_error_mps",
                "feasible",
                "wall_time_s",
            )
            print(json.dumps({k: res[k] for k in keys} | {"pieces": [d["pieces"] for d in res["drones"]]}))
    except UnsafeExport as exc:
        print(f"rhf-opt: {exc}", file=sys.stderr)
        return 3
    if not res["feasible"]:
        worst = describe(res["violations"][0])
        print(f"rhf-opt: warning: wrote an infeasible export (--allow-infeasible): {len(res['violations'])} "
              f"violations listed in export.json, the worst: {worst}", file=sys.stderr)  # fmt: skip
    return 0


def cmd_validate(args) -> int:
    settings = ValidationSettings(sim=args.sim, drone=args.drone, worlds=args.worlds, wind=args.wind,
                                  initial_error=args.initial_error, altitude=args.altitude, seed=args.seed,
                                  python=args.python)  # fmt: skip
    res = validate(args.dir, args.out, settings=settings, force=args.force)
    print(json.dumps(res))
    if res["crashed"]:
        print(f"rhf-opt: {res['crashed_worlds']} of {res['worlds']} simulated worlds crashed", file=sys.stderr)
        return 3
    if res["collisions"]:
        print(f"rhf-opt: {res['collisions']} collisions in the flight (bodies touching each other or an obstacle)",
              file=sys.stderr)  # fmt: skip
        return 3
    for key, what in (("min_clearance_m", "obstacles"), ("min_separation_m", "drones")):
        if res[key] is not None and res[key] < res["safety_margin_m"]:
            print(f"rhf-opt: warning: the flight came within {res[key]:.3f} m of {what}, inside the "
                  f"{res['safety_margin_m']} m safety margin", file=sys.stderr)  # fmt: skip
    return 0


def cmd_plot(args) -> int:
    run = read_run(args.dir)
    with Output(run.path, FIGURES, force=args.force, command="rhf-opt plot") as out:
        files = plot_run(run.trajectories, out, run.mission, np.asarray(run.plan.switch_times).tolist())
    print("\n".join(str(f) for f in files))
    return 0


def cmd_report(args) -> int:
    print(json.dumps(report(args.dir, args.out, force=args.force)))
    return 0


def cmd_animate(args) -> int:
    run = read_run(args.dir)
    with Output(run.path, (ANIMATION,), force=args.force, command="rhf-opt animate") as out:
        print(animate_run(run.trajectories, out, run.mission, args.frames))
    return 0
