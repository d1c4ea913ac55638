"""The commands that read a run folder or a sweep spec: sweep, export, validate, plot, animate."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..errors import MissionError
from ..flight import load_sweep, summary_table, sweep
from ..interop import animate_run, export_crazyswarm2, plot_run, read_plan, read_trajectories, validate
from ._planning import run_dir_mission


def cmd_sweep(args) -> int:
    spec = load_sweep(args.spec)
    executor, workers = None, args.workers
    if args.address:
        try:
            from distributed import Client
        except ImportError:
            raise MissionError("--address needs Dask: pip install -e '.[dask]'") from None
        try:
            client = Client(args.address, timeout="20s")
        except OSError as exc:
            raise MissionError(f"--address {args.address}: cannot reach the Dask scheduler ({exc})") from None
        executor, workers = client.get_executor(pure=False), sum(client.nthreads().values())
    try:
        res = sweep(
            spec, executor, out=args.out, workers=workers, resume=args.resume, force=args.force, progress=not args.quiet
        )
    except KeyboardInterrupt:
        print(
            f"rhf-opt: interrupted; the finished chunks are kept: rerun with --resume --out {args.out}", file=sys.stderr
        )
        return 130
    print(summary_table(res), end="")
    print(f"{res['runs']} runs in {res['wall_time_s']:.1f} s on {res['engine']}; wrote {Path(args.out) / 'sweep.json'}")
    return 0


def cmd_export(args) -> int:
    res = export_crazyswarm2(
        args.dir,
        args.out,
        pieces=args.pieces,
        tolerance=args.tolerance,
        altitude=args.altitude,
        yaw=args.yaw,
        force=args.force,
    )
    print(
        json.dumps(
            {k: res[k] for k in ("format", "max_position_error_m", "max_velocity_error_mps", "wall_time_s")}
            | {"pieces": [d["pieces"] for d in res["drones"]]}
        )
    )
    return 0


def cmd_validate(args) -> int:
    res = validate(
        args.dir,
        args.out,
        sim=args.sim,
        drone=args.drone,
        worlds=args.worlds,
        wind=args.wind,
        initial_error=args.initial_error,
        altitude=args.altitude,
        seed=args.seed,
        python=args.python,
        force=args.force,
    )
    print(json.dumps(res))
    if res["crashed"]:
        print(f"rhf-opt: {res['crashed_worlds']} of {res['worlds']} simulated worlds crashed", file=sys.stderr)
        return 3
    return 0


def cmd_plot(args) -> int:
    run = Path(args.dir)
    mission = run_dir_mission(run)
    plan = read_plan(run / "plan.json", mission)
    files = plot_run(read_trajectories(run / "trajectories.csv"), run, mission, np.asarray(plan.switch_times).tolist())
    print("\n".join(str(f) for f in files))
    return 0


def cmd_animate(args) -> int:
    run = Path(args.dir)
    print(animate_run(read_trajectories(run / "trajectories.csv"), run, run_dir_mission(run), args.frames))
    return 0
