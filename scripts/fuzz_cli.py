"""Throw seeded random mutations of the bundled missions, their plans and the CLI's numbers at
``rhf-opt``, and the ways a real user breaks a run: signals at random times, truncated, NaN and
missing files in run folders, two runs racing into one folder, misuse of the Python API, map
files of every format with lies and damage, exports of infeasible, edited and damaged run folders,
and the fly scripts' dry runs over damaged export folders (scripts/_fuzz_files.py).

Usage: ``python scripts/fuzz_cli.py [--cases 500] [--seed 0] [--jobs 2] [--timeout 120] [--kinds K ...]``
(running counts go to stderr every 50 cases).
Each case runs in its own process. It ends as a clean error (exit 2 with a one-line
``rhf-opt: error:`` or a usage message; for the API, a TypeError or MissionError naming the
argument), a success (exit 0, 3 for an infeasible or failed flight, 130 or 143 for a signal, with
whole files left behind), a traceback (Python printed one), a crash (killed by a signal, another
exit code, or a broken result: a half-written file, a lock or a worker left behind) or a hang
(still running at the timeout). Prints one JSON object last:
``{"cases", "clean_errors", "successes", "tracebacks", "crashes", "hangs", "by_kind", "examples"}``.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _fuzz_files import damaged_run, dry_run_case, export_case, map_case  # noqa: E402
from _fuzz_inputs import API_CALLS, API_CODE, ODD_ARGS, mutate_mission, mutate_plan, to_toml  # noqa: E402


def classify(proc: subprocess.CompletedProcess | None) -> str:
    if proc is None:
        return "hangs"
    if "Traceback (most recent call last)" in proc.stderr:
        return "tracebacks"
    if proc.returncode == 2 and ("rhf-opt: error:" in proc.stderr or "usage:" in proc.stderr):
        return "clean_errors"
    if proc.returncode in (0, 3, 130, 143):
        return "successes"
    return "crashes"


def _cli(argv):
    return [sys.executable, "-m", "rhf_opt.cli", *argv]


def _broken(out: Path) -> str | None:
    """What a stopped or finished run left broken in its folder: a temporary or lock file, a JSON
    file that does not parse."""
    if not out.is_dir():
        return None
    for f in out.rglob("*"):
        if f.name.endswith(".tmp") or f.name == ".rhf-opt.lock":
            return f"left {f.name}"
        if f.suffix == ".json":
            try:
                json.loads(f.read_text())
            except ValueError:
                return f"{f.name} is not whole"
    return None


def run_case(case: dict, timeout: float) -> tuple[str, str]:
    kind = case["kind"]
    if kind == "signal":
        return _signal_case(case, timeout)
    if kind == "race":
        return _race_case(case, timeout)
    argv = case.get("cmd") or (_cli(case["argv"]) if kind != "api" else [sys.executable, "-c", case["code"]])
    try:
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return "hangs", "timeout"
    last = (proc.stderr.strip().splitlines() or [""])[-1][:200]
    if kind == "api":
        verdict = proc.stdout.strip()
        return ("clean_errors", verdict) if verdict.startswith("clean:") else ("tracebacks", verdict or last)
    if kind == "dry_run":  # a fly script: one line "fly_<x>.py: error: ..." and exit 2, or a whole check
        if "Traceback (most recent call last)" in proc.stderr:
            return "tracebacks", last
        one_line = proc.stderr.count("\n") == 1 and ".py: error: " in proc.stderr
        return {0: "successes", 2: "clean_errors" if one_line else "crashes"}.get(proc.returncode, "crashes"), last
    return classify(proc), last


def _signal_case(case: dict, timeout: float) -> tuple[str, str]:
    """A long command, a signal at a random time (to the process or its group): it must exit with
    the signal's code (or have finished), within the timeout, leaving whole files and no child."""
    proc = subprocess.Popen(_cli(case["argv"]), stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                            stdin=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
    time.sleep(case["delay"])
    children = subprocess.run(["ps", "-o", "pid=", "--ppid", str(proc.pid)], capture_output=True, text=True).stdout
    try:
        (os.killpg(proc.pid, case["signal"]) if case["group"] else proc.send_signal(case["signal"]))
    except ProcessLookupError:
        pass
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return "hangs", f"still running {timeout:.0f} s after signal {case['signal']}"
    last = (err.strip().splitlines() or [""])[-1][:200]
    if "Traceback (most recent call last)" in err:
        return "tracebacks", last
    expected = {0, 3, 128 + case["signal"]}
    if proc.returncode not in expected:
        return "crashes", f"exit {proc.returncode} after signal {case['signal']}: {last}"
    time.sleep(1.0)
    left = [int(c) for c in children.split() if _running(int(c))]
    broken = _broken(Path(case["out"])) or (f"{len(left)} children left" if left else None)
    return ("crashes", broken) if broken else ("successes", f"exit {proc.returncode}")


def _running(pid: int) -> bool:
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _race_case(case: dict, timeout: float) -> tuple[str, str]:
    """Two runs into one --out: one writes, the other is refused (exit 2) or finds the results
    there; never two successes with one result lost."""
    procs = [subprocess.Popen(_cli(case["argv"]), stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                              stdin=subprocess.DEVNULL) for _ in range(2)]  # fmt: skip
    try:
        errs = [p.communicate(timeout=timeout)[1] for p in procs]
    except subprocess.TimeoutExpired:
        for p in procs:
            p.kill()
        return "hangs", "a racing run did not end"
    codes = sorted(p.returncode for p in procs)
    if any("Traceback" in e for e in errs):
        return "tracebacks", errs[0][-200:] + errs[1][-200:]
    if codes != [0, 2] or not any("in use by" in e or "already holds" in e for e in errs):
        return "crashes", f"racing runs exited {codes}"
    broken = _broken(Path(case["out"]))
    return ("crashes", broken) if broken else ("successes", "one wrote, one was refused")


#: Every kind of case, with its weight in a mixed run.
KINDS = {"mission": 5, "plan": 2, "args": 2, "bytes": 1, "signal": 2, "run_folder": 2, "race": 1, "api": 1, "map": 5,
         "export": 3, "dry_run": 3}  # fmt: skip


def make_cases(n: int, seed: int, tmp: Path, kinds=tuple(KINDS)) -> list[dict]:
    rng = random.Random(seed)
    missions = sorted((ROOT / "problems").glob("*.toml"))
    sources = {p: tomllib.loads(p.read_text()) for p in missions}
    cases = []
    files = {"map": map_case, "export": export_case, "dry_run": dry_run_case}
    for k in range(n):
        src = rng.choice(missions)
        kind = rng.choices(kinds, weights=[KINDS[k] for k in kinds])[0]
        out = str(tmp / f"out{k}")
        if kind in files:
            cases.append(files[kind](rng, tmp, k))
        elif kind == "mission":
            path = tmp / f"m{k}.toml"
            path.write_text(to_toml(mutate_mission(rng, sources[src])))
            cases.append({"kind": kind, "argv": ["check", str(path)]})
        elif kind == "bytes":
            raw = bytearray(src.read_bytes())
            for _ in range(rng.randint(1, 5)):
                raw[rng.randrange(len(raw))] = rng.randrange(256)
            path = tmp / f"b{k}.toml"
            path.write_bytes(bytes(raw))
            cases.append({"kind": kind, "argv": ["check", str(path)]})
        elif kind == "plan":
            plan = json.loads((tmp / "plans" / f"{src.stem}.json").read_text())
            path = tmp / f"p{k}.json"
            path.write_text(json.dumps(mutate_plan(rng, plan)))
            cases.append({"kind": kind, "argv": ["check", str(src), "--plan", str(path)]})
        elif kind == "signal":
            small = tmp / "small.toml"
            plan = str(tmp / "plans" / "small.json")
            argv = rng.choice([
                ["optimize", str(small), "--out", out, "--iterations", "2000", "--quiet"],
                ["compare", str(small), "--out", out, "--iterations", "2000", "--quiet"],
                ["simulate", str(small), "--plan", plan, "--out", out, "--controller", "casadi"],
                ["montecarlo", str(small), "--plan", plan, "--out", out, "--runs", "100000", "--batch", "200"],
                ["sweep", str(tmp / "spec.toml"), "--out", out, "--workers", "2", "--quiet"],
                ["export", str(tmp / "run"), "--out", out],
                ["animate", str(shutil.copytree(tmp / "run", tmp / f"r{k}")), "--frames", "2000"],
            ])  # fmt: skip
            if argv[0] == "animate":
                out = argv[1]
            cases.append({"kind": kind, "argv": argv, "out": out, "signal": rng.choice([signal.SIGINT, signal.SIGTERM]),
                          "group": rng.random() < 0.5, "delay": rng.uniform(0.5, 12.0)})  # fmt: skip
        elif kind == "run_folder":
            dst = tmp / f"r{k}"
            what = damaged_run(rng, tmp / "run", dst)
            cmd = rng.choice(["export", "plot", "animate", "validate"])
            argv = [cmd, str(dst)] + (["--out", out] if cmd in ("export", "validate") else ["--force"])
            cases.append({"kind": kind, "argv": argv, "what": what})
        elif kind == "race":
            argv = ["optimize", str(tmp / "small.toml"), "--out", out, "--method", "fixed", "--iterations", "20",
                    "--quiet", "--no-figures"]  # fmt: skip
            cases.append({"kind": kind, "argv": argv, "out": out})
        elif kind == "api":
            call = rng.choice(API_CALLS).format(mission=str(tmp / "small.toml"))
            cases.append({"kind": kind, "code": API_CODE.format(call=call), "call": call})
        else:
            flag, cmd = rng.choice(
                [
                    ("--horizon", "simulate"),
                    ("--wind", "simulate"),
                    ("--noise", "simulate"),
                    ("--initial-error", "simulate"),
                    ("--seed", "simulate"),
                    ("--runs", "montecarlo"),
                    ("--batch", "montecarlo"),
                    ("--iterations", "optimize"),
                    ("--frames", "animate"),
                    ("--pieces", "export"),
                    ("--tolerance", "export"),
                    ("--worlds", "validate"),
                ]
            )
            value = rng.choice(ODD_ARGS)
            plan = str(tmp / "plans" / f"{src.stem}.json")
            if cmd == "simulate":
                argv = ["simulate", str(src), "--plan", plan, "--out", out, "--controller", "pd", "--no-figures"]
            elif cmd == "montecarlo":
                argv = ["montecarlo", str(src), "--plan", plan, "--out", out, "--runs", "2"]
            elif cmd == "optimize":
                argv = ["optimize", str(src), "--out", out, "--method", "fixed", "--quiet", "--no-figures"]
            elif cmd in ("export", "validate"):
                argv = [cmd, str(tmp / "nonexistent_run"), "--out", out]
            else:
                argv = ["animate", str(tmp / "nonexistent_run")]
            cases.append({"kind": "args", "argv": argv + [flag, value]})
    return cases


SMALL = """name = "small"
[formation]
shape = "pentagon"
size = 1.2
rotate_deg = 90.0
leaders = 3
[time]
dt = 0.05
horizon = 14.0
[route]
waypoints = [[0.0, 0.0], [4.0, 0.0], [6.0, 3.0]]
speed = 1.0
[reorganization]
max = 2
"""


def _setup(tmp: Path, kinds) -> None:
    """The fuzz's fixtures: the bundled missions' fixed plans (for the kinds that mutate or fly
    them), a small mission with a run folder and a plan, a sweep spec."""
    from rhf_opt.mission import load_mission
    from rhf_opt.planning import fixed_plan

    (tmp / "plans").mkdir()
    (tmp / "small.toml").write_text(SMALL)
    bundled = sorted((ROOT / "problems").glob("*.toml")) if {"plan", "args"} & set(kinds) else []
    for p in [*bundled, tmp / "small.toml"]:
        m = load_mission(p)
        (tmp / "plans" / f"{p.stem}.json").write_text(json.dumps({"mission": m.name, **fixed_plan(m).to_dict()}))
    subprocess.run(_cli(["optimize", str(tmp / "small.toml"), "--out", str(tmp / "run"), "--method", "fixed",
                         "--iterations", "5", "--quiet"]), check=True, capture_output=True)  # fmt: skip
    # an infeasible run (a post across a slot's path) and exports of the feasible one, for the file cases
    post = '\n[[obstacles]]\ntype = "cylinder"\ncenter = [2.0, 0.55]\nradius = 0.2\n'
    (tmp / "infeasible.toml").write_text(SMALL.replace('name = "small"', 'name = "small_post"') + post)
    for args in (
        ["optimize", str(tmp / "infeasible.toml"), "--out", str(tmp / "infeasible"), "--method", "fixed"],
        ["export", str(tmp / "run"), "--out", str(tmp / "export_cs2"), "--pieces", "2", "--tolerance", "0.002"],
        ["export", str(tmp / "run"), "--format", "px4", "--out", str(tmp / "export_px4")],
    ):
        subprocess.run(_cli([*args, "--quiet"] if args[0] == "optimize" else args), capture_output=True)
    (tmp / "spec.toml").write_text(
        f'[sweep]\nmissions = ["{tmp / "small.toml"}"]\nplan = "fixed"\ncontrollers = ["rollout", "pd"]\n'
        'failures = ["none", "leader"]\nseeds = 4000\nchunk = 4\niterations = 5\n'
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--kinds", nargs="+", choices=list(KINDS), default=list(KINDS), help="only these kinds of case")
    args = ap.parse_args()
    from rhf_opt import runtime

    runtime.configure()
    counts = {"clean_errors": 0, "successes": 0, "tracebacks": 0, "crashes": 0, "hangs": 0}
    by_kind: dict[str, dict[str, int]] = {}
    examples: dict[str, list] = {k: [] for k in counts}
    with tempfile.TemporaryDirectory(prefix="rhf-fuzz-") as tmp:
        tmp = Path(tmp)
        _setup(tmp, args.kinds)
        cases = make_cases(args.cases, args.seed, tmp, tuple(args.kinds))
        with cf.ThreadPoolExecutor(args.jobs) as pool:
            for done, (case, (verdict, last)) in enumerate(
                zip(cases, pool.map(lambda c: run_case(c, args.timeout), cases))
            ):
                counts[verdict] += 1
                if (done + 1) % 50 == 0:  # running counts: a run cut short still says what it found
                    print(json.dumps({"done": done + 1, **counts}), file=sys.stderr, flush=True)
                by_kind.setdefault(case["kind"], dict.fromkeys(counts, 0))[verdict] += 1
                if verdict not in ("clean_errors", "successes") and len(examples[verdict]) < 5:
                    what = case.get("call") or [Path(a).name if "/" in a else a for a in case.get("argv", [])]
                    examples[verdict].append({"kind": case["kind"], "case": what, "detail": last})
    print(
        json.dumps(
            {"cases": len(cases), **counts, "by_kind": by_kind, "examples": {k: v for k, v in examples.items() if v}}
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
