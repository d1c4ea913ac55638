"""The ``rhf-opt`` command line: parse, call the Python API, print or write files."""

from __future__ import annotations

import argparse
import json
import sys
from math import comb
from pathlib import Path

import numpy as np

from . import __version__, runtime
from .errors import FormationError, MissionError
from .export import PIECES_MAX, YAW_MODES, export_crazyswarm2
from .io import atomic_write_text, check_output, clean_metrics, prepare_output, read_plan, read_trajectories, write_json, write_run
from .mission import load_mission
from .optimizer import DEFAULT_ITERATIONS, METHODS, evaluate, optimize, solve
from .report import compare_table, report_violations
from .plotting import animate_run, plot_run, recovery_histogram
from .monte_carlo import montecarlo
from .shapes import SHAPES, named_shape
from .disturbance import Disturbance
from .closed_loop import simulate
from .sweeps import load_sweep, summary_table, sweep
from .topology import viable_leader_sets, viable_role_permutations
from .flight_validation import DRONES, SIMULATORS, validate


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


def _amount(text: str) -> float:
    """argparse type: a finite number >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (np.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"{text} must be a finite number >= 0")
    return value


def _positive(text: str) -> float:
    value = _amount(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text} must be positive")
    return value


def _cmd_info(args) -> int:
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


def _cmd_check(args) -> int:
    mission = load_mission(args.mission)
    info = {"mission": mission.name, "file": str(args.mission), "agents": mission.n, "dimension": mission.d,
            "leaders": mission.n_leaders, "waypoints": len(mission.waypoints), "steps": mission.steps,
            "obstacles": int(sum(len(x) for x in (mission.environment.spheres, mission.environment.cylinders,
                                                   mission.environment.boxes, mission.environment.hoops)))}
    if args.plan:
        plan = read_plan(args.plan, mission)
        info["plan"] = {"file": str(args.plan), "segments": plan.n_segments,
                        "switch_times_s": np.asarray(plan.switch_times).round(4).tolist()}
    print(json.dumps(info))
    return 0


def _run_dir_mission(run_dir: Path):
    """The mission a run folder was made from (its copy of the TOML), or None."""
    path = run_dir / "mission.toml"
    return load_mission(path) if path.is_file() else None


def _write_outputs(out: Path, mission, plan, traj, met, figures: bool = True) -> None:
    write_run(out, mission, plan, traj, met)
    if figures:
        plot_run(read_trajectories(out / "trajectories.csv"), out, mission, np.asarray(plan.switch_times).tolist())


def _summary(met: dict) -> str:
    keys = ["method", "objective", "path_length_spread_m", "mean_speed_spread_mps", "mission_time_s",
            "min_clearance_m", "min_separation_m", "collisions", "n_reorganizations", "reached_all_waypoints",
            "feasible", "n_violations", "wall_time_s"]
    return json.dumps({k: met.get(k) for k in keys if k in met})


def _cmd_optimize(args) -> int:
    mission = load_mission(args.mission)
    out = prepare_output(args.out, args.force)
    res = optimize(mission, args.method, seed=args.seed, iterations=args.iterations, progress=not args.quiet)
    with runtime.deferred_interrupts() as held:  # the best plan is written whole, whatever the keyboard does
        _write_outputs(out, mission, res.plan, res.trajectory, res.metrics, not args.no_figures)
    print(_summary(res.metrics))
    if res.interrupted or held:
        what = "the fixed baseline" if res.interrupted_in == "search" else "the best plan found so far"
        print(f"rhf-opt: interrupted; wrote {what} to {out}", file=sys.stderr)
        return 130
    if not res.feasible:
        report_violations(f"{mission.name} [{args.method}]", res.metrics)
        print(f"rhf-opt: wrote the best plan found, marked infeasible, to {out}", file=sys.stderr)
        return 3
    return 0


def _cmd_compare(args) -> int:
    mission = load_mission(args.mission)
    for method in METHODS:  # every folder is checked before the first optimization
        check_output(Path(args.out) / method, args.force)
    out = prepare_output(args.out, args.force, files=("compare.json", "compare.md"))
    solved = solve(mission, METHODS, seed=args.seed, iterations=args.iterations, progress=not args.quiet)
    results, stopped = {}, False
    with runtime.deferred_interrupts() as held:
        for method, res in solved.items():
            sub = prepare_output(out / method, args.force)
            _write_outputs(sub, mission, res.plan, res.trajectory, res.metrics, not args.no_figures)
            results[method] = clean_metrics(res.metrics)
            print(_summary(res.metrics))
            stopped = stopped or res.interrupted
        write_json(out / "compare.json", {"mission": mission.name, "methods": results, "interrupted": stopped})
        atomic_write_text(out / "compare.md", f"# {mission.name}: fixed vs heuristic vs optimized\n\n{compare_table(results)}")
    if stopped or held:
        print("rhf-opt: interrupted; the results are the best found so far", file=sys.stderr)
        return 130
    if not solved["optimized"].feasible:
        report_violations(f"{mission.name} [optimized]", solved["optimized"].metrics)
        return 3
    return 0


def _cmd_simulate(args) -> int:
    mission = load_mission(args.mission)
    plan = read_plan(args.plan, mission)
    out = prepare_output(args.out, args.force)
    dist = Disturbance(wind=args.wind, noise=args.noise, initial_error=args.initial_error)
    traj, met = simulate(mission, plan, args.controller, dist, seed=args.seed, horizon=args.horizon)
    with runtime.deferred_interrupts() as held:
        _write_outputs(out, mission, plan, traj, met, not args.no_figures)
    print(json.dumps({k: met[k] for k in ("controller", "tracking_err_mean_m", "tracking_err_max_m",
                                          "formation_err_mean_m", "solver_ms_per_drone_median",
                                          "solver_failures", "diverged", "fallbacks", "collisions", "interrupted")}))
    if met["diverged"]:
        when = "" if met["left_plan_at_s"] is None else f" at t = {met['left_plan_at_s']:.2f} s"
        end = "still off it at the end" if met["ended_off_plan"] else "back on it at the end"
        print(f"rhf-opt: the closed loop left its plan{when} ({met['divergences']} divergences, fallbacks "
              f"{[f['to'] for f in met['fallbacks']]}, {end}); wrote the flight to {out}", file=sys.stderr)
        return 3
    if met["interrupted"] or held:
        print(f"rhf-opt: interrupted; wrote the flight so far ({met['mission_time_s']:.1f} s) to {out}", file=sys.stderr)
        return 130
    return 0


#: Adam iterations of the fixed baseline fitted when montecarlo gets no plan: only its leg
#: durations are free, a handful of variables.
TIMING_ITERATIONS = 30


def _cmd_montecarlo(args) -> int:
    mission = load_mission(args.mission)
    kind = args.failure or (mission.failure.kind if mission.failure else "leader")
    out = prepare_output(args.out, args.force, files=("montecarlo.json", "recovery_times.png"))
    if args.plan:
        plan = read_plan(args.plan, mission)
    else:  # the unfitted schedule may not even reach the route's end: plan first
        print("rhf-opt: no --plan given: fitting the fixed baseline's timing first "
              "(pass a plan.json from `rhf-opt optimize` to study that plan)", file=sys.stderr)
        plan = optimize(mission, "fixed", iterations=TIMING_ITERATIONS).plan
    _, _, nominal = evaluate(mission, plan)
    missed = [w for w, ok in enumerate(nominal["waypoints_reached"]) if not ok]
    if missed:
        print(f"rhf-opt: warning: without any failure the plan misses waypoint{'s' * (len(missed) > 1)} "
              f"{', '.join(map(str, missed))}: every run will count as a failure", file=sys.stderr)
    res = montecarlo(mission, plan, args.runs, kind, seed=args.seed, batch=args.batch, controller=args.controller)
    hist = {m: res[m].pop("recovery_times_s") for m in ("reorganize", "fixed")}
    write_json(out / "montecarlo.json", res)
    recovery_histogram(hist, out / "recovery_times.png", kind)
    if args.json:
        print(json.dumps(res))
    else:
        for m in ("reorganize", "fixed"):
            s = res[m]
            print(f"{m:10s} success {100 * s['success_rate']:.1f}% (95% CI {100 * s['ci95'][0]:.1f}-"
                  f"{100 * s['ci95'][1]:.1f}%), collisions {s['collisions']}, median recovery "
                  f"{s['median_recovery_time_s']} s")
    return 0


def _cmd_sweep(args) -> int:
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
        res = sweep(spec, executor, out=args.out, workers=workers, resume=args.resume, force=args.force,
                    progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"rhf-opt: interrupted; the finished chunks are kept: rerun with --resume --out {args.out}",
              file=sys.stderr)
        return 130
    print(summary_table(res), end="")
    print(f"{res['runs']} runs in {res['wall_time_s']:.1f} s on {res['engine']}; wrote {Path(args.out) / 'sweep.json'}")
    return 0


def _cmd_export(args) -> int:
    res = export_crazyswarm2(args.dir, args.out, pieces=args.pieces, tolerance=args.tolerance,
                             altitude=args.altitude, yaw=args.yaw, force=args.force)
    print(json.dumps({k: res[k] for k in ("format", "max_position_error_m", "max_velocity_error_mps", "wall_time_s")}
                     | {"pieces": [d["pieces"] for d in res["drones"]]}))
    return 0


def _cmd_validate(args) -> int:
    res = validate(args.dir, args.out, sim=args.sim, drone=args.drone, worlds=args.worlds, wind=args.wind,
                   initial_error=args.initial_error, altitude=args.altitude, seed=args.seed,
                   python=args.python, force=args.force)
    print(json.dumps(res))
    if res["crashed"]:
        print(f"rhf-opt: {res['crashed_worlds']} of {res['worlds']} simulated worlds crashed", file=sys.stderr)
        return 3
    return 0


def _cmd_plot(args) -> int:
    run = Path(args.dir)
    mission = _run_dir_mission(run)
    plan = read_plan(run / "plan.json", mission)
    files = plot_run(read_trajectories(run / "trajectories.csv"), run, mission,
                     np.asarray(plan.switch_times).tolist())
    print("\n".join(str(f) for f in files))
    return 0


def _cmd_animate(args) -> int:
    run = Path(args.dir)
    print(animate_run(read_trajectories(run / "trajectories.csv"), run, _run_dir_mission(run), args.frames))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rhf-opt", description="Plan affine drone formations with hierarchical reorganization."
    )
    parser.add_argument("--version", action="version", version=f"rhf-opt {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("info", help="viable leader sets and role permutations of a bundled shape")
    p.add_argument("shape", help="a bundled shape: triangle, square, pentagon, hexagon, zhao7, pyramid")
    p.add_argument("--size", type=_positive, default=None, help="side length (default: the shape's own)")
    p.add_argument("--leaders", type=_count(1, 1000), default=None, help="leader-set size (default d+1)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("check", help="validate a mission file (and a plan for it) without running anything")
    p.add_argument("mission", help="a mission TOML file")
    p.add_argument("--plan", default=None, help="a plan.json to check against the mission")
    p.set_defaults(func=_cmd_check)

    def common(p):
        p.add_argument("mission", help="a mission TOML file (see problems/)")
        p.add_argument("--out", required=True, help="output folder")
        p.add_argument("--seed", type=_count(0), default=0)
        p.add_argument("--iterations", type=_count(1, 100_000), default=DEFAULT_ITERATIONS,
                       help="Adam iterations per start (then an L-BFGS polish)")
        p.add_argument("--force", action="store_true", help="overwrite results already in --out")
        p.add_argument("--quiet", action="store_true", help="no progress bar")
        p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")

    p = sub.add_parser("optimize", help="plan a mission: plan.json, metrics.json, trajectories.csv, figures")
    common(p)
    p.add_argument("--method", choices=["optimized", "heuristic", "fixed"], default="optimized")
    p.set_defaults(func=_cmd_optimize)
    p = sub.add_parser("compare", help="run fixed, heuristic and optimized: compare.json, compare.md")
    common(p)
    p.set_defaults(func=_cmd_compare)
    p = sub.add_parser("simulate", help="fly a plan in closed loop with MPC or PD tracking")
    p.add_argument("mission")
    p.add_argument("--plan", required=True, help="a plan.json written by optimize")
    p.add_argument("--controller", choices=["osqp", "casadi", "casadi_rti", "pd"], default="osqp")
    p.add_argument("--out", required=True)
    p.add_argument("--horizon", type=_count(1, 1000), default=20, help="MPC horizon (steps)")
    p.add_argument("--wind", type=_amount, default=0.0, help="gust strength (m/s^2, seeded)")
    p.add_argument("--noise", type=_amount, default=0.0, help="position measurement noise (m)")
    p.add_argument("--initial-error", type=_amount, default=0.0, help="initial position error (m)")
    p.add_argument("--seed", type=_count(0), default=0)
    p.add_argument("--force", action="store_true")
    p.add_argument("--no-figures", action="store_true")
    p.set_defaults(func=_cmd_simulate)
    p = sub.add_parser("montecarlo", help="seeded failures with and without reorganization: montecarlo.json")
    p.add_argument("mission")
    p.add_argument("--runs", type=_count(1, 1_000_000), default=1000)
    p.add_argument("--failure", choices=["leader", "follower", "dropout"], default=None,
                   help="default: the mission's [failure] kind, else leader")
    p.add_argument("--out", required=True)
    p.add_argument("--plan", default=None, help="a plan.json (default: the fixed schedule)")
    p.add_argument("--controller", choices=["osqp", "casadi", "casadi_rti", "pd"], default=None,
                   help="fly each run in closed loop with this controller (slower)")
    p.add_argument("--batch", type=_count(1, 100_000), default=250, help="scenarios per vmapped batch")
    p.add_argument("--seed", type=_count(0), default=0)
    p.add_argument("--json", action="store_true", help="print montecarlo.json to stdout")
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=_cmd_montecarlo)
    p = sub.add_parser("sweep", help="missions x controllers x failures x seeds on a local pool or a Dask cluster")
    p.add_argument("spec", help="a sweep spec TOML (see the README)")
    p.add_argument("--out", required=True)
    p.add_argument("--workers", type=_count(1, 1024), default=None, help="local worker processes (default: the cores)")
    p.add_argument("--address", default=None, help="a Dask scheduler, e.g. tcp://HOST:8786 (needs '.[dask]')")
    p.add_argument("--resume", action="store_true", help="skip the chunks already written in --out")
    p.add_argument("--force", action="store_true", help="overwrite a finished sweep in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)
    p = sub.add_parser("export", help="Crazyswarm2 piecewise-polynomial trajectories of a run folder")
    p.add_argument("dir", help="a run folder written by optimize or simulate")
    p.add_argument("--format", choices=["crazyswarm2"], default="crazyswarm2")
    p.add_argument("--out", required=True)
    p.add_argument("--pieces", type=_count(2, PIECES_MAX), default=PIECES_MAX, help=f"pieces per drone, 2 to {PIECES_MAX}")
    p.add_argument("--tolerance", type=_positive, default=0.03, help="largest position error allowed (m)")
    p.add_argument("--altitude", type=_positive, default=1.0, help="flight height of a 2D mission (m)")
    p.add_argument("--yaw", choices=YAW_MODES, default="zero", help="zero, or the direction of flight")
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=_cmd_export)
    p = sub.add_parser("validate", help="fly a run folder in an independent quadrotor simulator (crazyflow)")
    p.add_argument("dir", help="a run folder written by optimize or simulate")
    p.add_argument("--sim", choices=SIMULATORS, default="crazyflow")
    p.add_argument("--out", required=True)
    p.add_argument("--drone", choices=DRONES, default="cf2x_L250")
    p.add_argument("--worlds", type=_count(1, 4096), default=1, help="independent worlds (own noise and gusts) in one batch")
    p.add_argument("--wind", type=_amount, default=0.0, help="gust strength (m/s^2, seeded)")
    p.add_argument("--initial-error", type=_amount, default=0.02, help="initial position error per axis (m)")
    p.add_argument("--altitude", type=_positive, default=1.0, help="flight height of a 2D mission (m)")
    p.add_argument("--seed", type=_count(0), default=0)
    p.add_argument("--python", default=None, help="an interpreter with crazyflow installed (default: this one)")
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=_cmd_validate)
    p = sub.add_parser("plot", help="figures of a run folder (trajectories.png, speeds.png)")
    p.add_argument("dir")
    p.set_defaults(func=_cmd_plot)
    p = sub.add_parser("animate", help="animation.gif of a run folder")
    p.add_argument("dir")
    p.add_argument("--frames", type=_count(2, 10_000), default=80)
    p.set_defaults(func=_cmd_animate)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    runtime.configure()
    try:
        return args.func(args)
    except (FormationError, MissionError) as exc:
        print(f"rhf-opt: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rhf-opt: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`: stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
