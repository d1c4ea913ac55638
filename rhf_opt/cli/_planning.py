"""The commands that plan and fly a mission: info, check, scan, optimize, compare, simulate, montecarlo."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from math import comb
from pathlib import Path

import numpy as np

from .. import __version__, interrupts
from ..errors import MissionError
from ..flight._closed_loop import simulate
from ..flight._montecarlo import RESPONSES, default_plan, montecarlo
from ..flight._settings import FlightSettings
from ..geometry._shapes import SHAPES, named_shape
from ..geometry._topology import viable_leader_sets, viable_role_permutations
from ..interop._output import Output, atomic_write_text, write_json
from ..interop._plotting import plot_run, recovery_histogram
from ..interop._run_folder import (
    ANIMATION,
    FIGURES,
    RUN_FILES,
    RunFolder,
    changed_inputs,
    clean_metrics,
    map_files,
    read_plan,
    read_trajectories,
    write_run,
)
from ..interop.report._page import REPORT, write_report
from ..mission._disturbance import Disturbance
from ..mission._load import load_mission
from ..mission._route_checks import crossing_legs
from ..mission._scan import scan_points, write_cloud
from ..planning._options import FitSettings, Options
from ..planning._result import evaluate
from ..planning._solve import METHODS, optimize, solve
from ..score._report import compare_table, report_violations


def cmd_info(args) -> int:
    r = named_shape(args.shape, args.size)
    n, d = r.shape
    n_l = d + 1 if args.leaders is None else args.leaders
    sets = viable_leader_sets(r, n_l)
    perms = viable_role_permutations(r)
    info = {
        "shape": args.shape,
        "description": SHAPES[args.shape][2],
        "agents": n,
        "dimension": d,
        "nominal": r.round(6).tolist(),
        "n_leaders": n_l,
        "viable_leader_sets": [list(s) for s in sets],
        "role_permutations": [list(p) for p in perms],
    }
    if args.json:
        print(json.dumps(info))
        return 0
    print(f"rhf-opt {__version__}")
    print(f"shape {args.shape}: {info['description']}; {n} agents in R^{d}")
    for i, row in enumerate(info["nominal"]):
        print(f"  slot {i}: {row}")
    print(f"viable leader sets of {n_l} (Theorem 1): {len(sets)} of {comb(n, n_l)}")
    for s in sets:
        print(f"  {list(s)}")
    print(f"viable role permutations (Theorem 2, affine symmetries): {len(perms)}")
    for p in perms:
        print(f"  {list(p)}")
    return 0


def _warn_crossings(mission) -> list[str]:
    found = crossing_legs(mission)
    for w in found:
        print(f"rhf-opt: warning: {w}", file=sys.stderr)
    return found


def cmd_check(args) -> int:
    mission = load_mission(args.mission)
    info = {
        "mission": mission.name,
        "file": str(args.mission),
        "agents": mission.n,
        "dimension": mission.d,
        "leaders": mission.n_leaders,
        "waypoints": len(mission.waypoints),
        "steps": mission.steps,
        "obstacles": mission.environment.n_obstacles,
    }
    if mission.maps:
        env = mission.environment
        info["maps"] = [
            {"name": m.name, "kind": m.kind, "points": len(m.points), "extent": m.extent.round(3).tolist()}
            for m in mission.maps
        ]
        info["grid"] = {
            "shape": list(env.grid.shape),
            "resolution_m": float(env.grid_step),
            "origin": np.round(env.grid_origin, 3).tolist(),
            "mb": round(env.grid.nbytes / 2**20, 2),
        }
    warnings = _warn_crossings(mission)
    if warnings:
        info["warnings"] = warnings
    if args.plan:
        plan = read_plan(args.plan, mission)
        for path in changed_inputs(mission, args.plan):
            print(f"rhf-opt: warning: {path} is not the file {args.plan} was made with (SHA-256 differs)",
                  file=sys.stderr)  # fmt: skip
            info.setdefault("changed_inputs", []).append(path)
        info["plan"] = {
            "file": str(args.plan),
            "segments": plan.n_segments,
            "switch_times_s": np.asarray(plan.switch_times).round(4).tolist(),
        }
    print(json.dumps(info))
    return 0


def cmd_scan(args) -> int:
    mission = load_mission(args.mission)
    out = Path(args.out)
    if out.suffix.lower() != ".ply":
        raise MissionError(f"--out {out}: the scan is written as a PLY point cloud; name it *.ply")
    if out.exists() and not args.force:
        raise MissionError(f"--out {out} exists; pass --force to overwrite it")
    points = scan_points(mission, args.spacing, args.noise, args.seed)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_cloud(out, points)
    print(json.dumps({"mission": mission.name, "file": str(out), "points": len(points), "bytes": out.stat().st_size}))
    return 0


def interrupted_exit() -> int:
    """The exit code of a command stopped by the signal received (130 for SIGINT, 143 for SIGTERM)."""
    return interrupts.EXIT_CODES.get(interrupts.received(), 130)


def run_folder(args, command: str, mission, report: bool = True) -> Output:
    """The hold on a run-writing command's ``--out``: every file of a run folder (the mission's
    map files included) is checked (and with ``--force`` the ones this run will not write, the
    figures and report of ``--no-figures``, a compare method's report, a stale animation, are
    removed)."""
    files = (*RUN_FILES, *map_files(mission), REPORT)
    skipped = (*FIGURES, REPORT) if args.no_figures else () if report else (REPORT,)
    writes = tuple(f for f in files if f not in skipped)
    return Output(args.out, (*files, ANIMATION), force=args.force, writes=writes, command=command)


def _write_outputs(out: Path, mission, plan, traj, met, figures: bool = True, report: bool = True) -> RunFolder:
    """The run folder's files (and its figures and report.html with ``figures``); returns the run
    as :func:`rhf_opt.interop.read_run` would read it back."""
    write_run(out, mission, plan, traj, met)
    run = RunFolder(out, mission, plan, read_trajectories(out / "trajectories.csv", mission), clean_metrics(met))
    if figures:
        plot_run(run.trajectories, out, mission, np.asarray(plan.switch_times).tolist())
        if report:
            label = str(met.get("method") or met.get("controller"))
            write_report(out / REPORT, f"{mission.name}: {label}", mission.description, [(label, run)], force=True)
    return run


def _summary(met: dict) -> str:
    keys = ["method", "objective", "path_length_spread_m", "mean_speed_spread_mps", "mission_time_s",
            "min_clearance_m", "min_separation_m", "collisions", "n_reorganizations", "reached_all_waypoints",
            "feasible", "n_violations", "wall_time_s"]  # fmt: skip
    return json.dumps({k: met.get(k) for k in keys if k in met})


def cmd_optimize(args) -> int:
    mission = load_mission(args.mission)
    _warn_crossings(mission)
    with run_folder(args, "rhf-opt optimize", mission) as out:
        res = optimize(
            mission,
            args.method,
            seed=args.seed,
            options=Options(fit=FitSettings(iterations=args.iterations)),
            progress=not args.quiet,
            budget=args.budget,
        )
        # a signal now is recorded, not acted on: the best plan is written whole
        _write_outputs(out, mission, res.plan, res.trajectory, res.record(), not args.no_figures)
    print(_summary(res.record()))
    if res.interrupted or interrupts.requested():
        what = "the fixed baseline" if res.interrupted_in == "search" else "the best plan found so far"
        print(f"rhf-opt: interrupted; wrote {what} to {out}", file=sys.stderr)
        return interrupted_exit()
    if not res.feasible:
        report_violations(f"{mission.name} [{args.method}]", res.metrics)
        print(f"rhf-opt: wrote the best plan found, marked infeasible, to {out}", file=sys.stderr)
        return 3
    return 0


def cmd_compare(args) -> int:
    mission = load_mission(args.mission)
    _warn_crossings(mission)
    root = Path(args.out)
    with contextlib.ExitStack() as stack:
        # every folder is checked, and held, before the first optimization
        files = ("compare.json", "compare.md", REPORT)
        writes = files[:2] if args.no_figures else files
        out = stack.enter_context(Output(root, files, force=args.force, writes=writes, command="rhf-opt compare"))
        subs = {}
        for m in METHODS:
            sub = argparse.Namespace(**{**vars(args), "out": root / m})
            subs[m] = stack.enter_context(run_folder(sub, "rhf-opt compare", mission, report=False))
        solved = solve(
            mission,
            METHODS,
            seed=args.seed,
            options=Options(fit=FitSettings(iterations=args.iterations)),
            progress=not args.quiet,
            budget=args.budget,
        )
        results, runs, stopped = {}, [], False
        for method, res in solved.items():
            run = _write_outputs(subs[method], mission, res.plan, res.trajectory, res.record(), not args.no_figures,
                                 report=False)  # fmt: skip
            runs.append((method, run))
            results[method] = run.metrics
            print(_summary(res.record()))
            stopped = stopped or res.interrupted
        write_json(out / "compare.json", {"mission": mission.name, "methods": results, "interrupted": stopped})
        table = compare_table(results)
        atomic_write_text(out / "compare.md", f"# {mission.name}: fixed vs heuristic vs optimized\n\n{table}")
        if not args.no_figures:
            title = f"{mission.name}: {', '.join(METHODS)}"
            write_report(out / REPORT, title, mission.description, runs, force=True)
    if stopped or interrupts.requested():
        print("rhf-opt: interrupted; the results are the best found so far", file=sys.stderr)
        return interrupted_exit()
    if not solved["optimized"].feasible:
        report_violations(f"{mission.name} [optimized]", solved["optimized"].metrics)
        return 3
    return 0


def cmd_simulate(args) -> int:
    mission = load_mission(args.mission)
    plan = read_plan(args.plan, mission)
    dist = Disturbance(wind=args.wind, noise=args.noise, initial_error=args.initial_error)
    with run_folder(args, "rhf-opt simulate", mission) as out:
        settings = FlightSettings(horizon=args.horizon)
        res = simulate(mission, plan, args.controller, dist, seed=args.seed, settings=settings, progress=not args.quiet)
        met = res.record()
        _write_outputs(out, mission, plan, res.trajectory, met, not args.no_figures)
    keys = (
        "controller",
        "tracking_err_mean_m",
        "tracking_err_max_m",
        "formation_err_mean_m",
        "solver_ms_per_drone_median",
        "solver_failures",
        "diverged",
        "fallbacks",
        "collisions",
        "interrupted",
    )
    print(json.dumps({k: met[k] for k in keys}))  # fmt: skip
    if met["diverged"]:
        when = "" if met["left_plan_at_s"] is None else f" at t = {met['left_plan_at_s']:.2f} s"
        end = "still off it at the end" if met["ended_off_plan"] else "back on it at the end"
        print(
            f"rhf-opt: the closed loop left its plan{when} ({met['divergences']} divergences, fallbacks "
            f"{[f['to'] for f in met['fallbacks']]}, {end}); wrote the flight to {out}",
            file=sys.stderr,
        )
        return 3
    if met["interrupted"] or interrupts.requested():
        print(
            f"rhf-opt: interrupted; wrote the flight so far ({met['mission_time_s']:.1f} s) to {out}", file=sys.stderr
        )
        return interrupted_exit()
    if met["collisions"]:  # bodies touched: a failed flight, whatever the controllers said
        report_violations(f"{mission.name} [{met['controller']}]", met)
        print(f"rhf-opt: {met['collisions']} collisions in flight; wrote the flight to {out}", file=sys.stderr)
        return 3
    return 0


def cmd_montecarlo(args) -> int:
    mission = load_mission(args.mission)
    kind = args.failure or (mission.failure.kind if mission.failure else "leader")
    plan = read_plan(args.plan, mission) if args.plan else None
    files = ("montecarlo.json", "recovery_times.png")
    with Output(args.out, files, force=args.force, command="rhf-opt montecarlo") as out:
        if plan is None:
            print("rhf-opt: no --plan given: fitting the fixed baseline's timing first "
                  "(pass a plan.json from `rhf-opt optimize` to study that plan)", file=sys.stderr)  # fmt: skip
            plan = default_plan(mission)
        _, _, nominal = evaluate(mission, plan)
        missed = [w for w, ok in enumerate(nominal["waypoints_reached"]) if not ok]
        if missed:
            print(f"rhf-opt: warning: without any failure the plan misses waypoint{'s' * (len(missed) > 1)} "
                  f"{', '.join(map(str, missed))}: every run will count as a failure", file=sys.stderr)  # fmt: skip
        done = montecarlo(mission, plan, args.runs, kind, seed=args.seed, controller=args.controller,
                          settings=FlightSettings(batch=args.batch))  # fmt: skip
        hist = {m: done.metrics[m]["recovery_times_s"] for m in RESPONSES}
        res = done.record()
        for m in RESPONSES:  # the histogram's data is a figure, not a number of montecarlo.json
            res[m] = {k: v for k, v in res[m].items() if k != "recovery_times_s"}
        write_json(out / "montecarlo.json", res)
        recovery_histogram(hist, out / "recovery_times.png", kind)
    if args.json:
        print(json.dumps(res))
    else:
        for m in RESPONSES:
            s = res[m]
            print(f"{m:10s} success {100 * s['success_rate']:.1f}% (95% CI {100 * s['ci95'][0]:.1f}-"
                  f"{100 * s['ci95'][1]:.1f}%), collisions {s['collisions']}, median recovery "
                  f"{s['median_recovery_time_s']} s")  # fmt: skip
    if res["interrupted"] or interrupts.requested():
        print(
            f"rhf-opt: interrupted after {res['runs_done']} of {res['runs']} runs; wrote them to {out}", file=sys.stderr
        )
        return interrupted_exit()
    return 0
