"""Throw seeded random mutations of the bundled missions, their plans and the CLI's numbers at
``rhf-opt`` and count how each case ends.

Usage: ``python scripts/fuzz_cli.py [--cases 500] [--seed 0] [--jobs 2] [--timeout 120]``.
Each case runs ``rhf-opt`` in its own process. It ends as a clean error (exit 2 with a one-line
``rhf-opt: error:`` or a usage message), a success (exit 0, or 3 for an infeasible or failed
flight, or 130), a traceback (Python printed one), a crash (killed by a signal, or another
exit code) or a hang (still running at the timeout). Prints one JSON object last:
``{"cases", "clean_errors", "successes", "tracebacks", "crashes", "hangs", "examples"}``.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import copy
import json
import math
import random
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ODD_VALUES = [
    0,
    -1,
    1e308,
    -1e308,
    float("nan"),
    float("inf"),
    1e-12,
    2**40,
    "x",
    "",
    True,
    [],
    [1, 2],
    {},
    [[1, 2]],
    {"a": 1},
    3.5,
    [0.0, 0.0],
    [[0.0, 0.0], [0.0, 0.0]],
]
ODD_ARGS = ["0", "-1", "1e308", "nan", "inf", "-inf", "x", "", "2.5", "99999999999"]


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        if isinstance(v, float) and math.isnan(v):
            return "nan"
        if isinstance(v, float) and math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def to_toml(data: dict) -> str:
    """A TOML document of a mission-shaped dict (tables one level deep, arrays of tables inline)."""
    lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{json.dumps(k)}]")
            lines += [f"{json.dumps(kk)} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _paths(data, prefix=()):
    for k, v in data.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))


def mutate_mission(rng: random.Random, data: dict) -> dict:
    data = copy.deepcopy(data)
    path = rng.choice(list(_paths(data)))
    node = data
    for k in path[:-1]:
        node = node[k]
    how = rng.choice(["delete", "replace", "replace", "scale", "unknown", "list"])
    key = path[-1]
    if how == "delete":
        del node[key]
    elif how == "replace":
        node[key] = rng.choice(ODD_VALUES)
    elif how == "scale" and isinstance(node[key], (int, float)) and not isinstance(node[key], bool):
        node[key] = node[key] * rng.choice([-1, 0, 1e-9, 1e9, 3])
    elif how == "unknown":
        node[key + "_x"] = 1
    elif isinstance(node[key], list) and node[key]:
        lst = node[key]
        i = rng.randrange(len(lst))
        lst[i] = rng.choice(ODD_VALUES) if rng.random() < 0.5 else lst[i]
        if rng.random() < 0.5:
            del lst[i]
    else:
        node[key] = rng.choice(ODD_VALUES)
    return data


def mutate_plan(rng: random.Random, plan: dict) -> dict:
    plan = copy.deepcopy(plan)
    seg = rng.choice(plan["segments"])
    key = rng.choice(["leaders", "permutation", "start_time", "transition", "waypoint_times", "keyframes", "mission"])
    if key in ("leaders", "permutation"):
        vals = seg[key]
        vals[rng.randrange(len(vals))] = rng.choice([-1, 2**40, 0.5, "1", None, vals[0], 99])
    elif key in ("start_time", "transition"):
        seg[key] = rng.choice(ODD_VALUES)
    elif key == "waypoint_times":
        wt = plan["waypoint_times"]
        wt[rng.randrange(len(wt))] = rng.choice(ODD_VALUES)
    elif key == "keyframes":
        plan["keyframes"] = rng.choice([[], "x", [{"t": 0.0}], [{"t": 0.0, "A": [[0, 0], [0, 0]]}]])
    else:
        plan["mission"] = "another"
    return plan


def classify(proc: subprocess.CompletedProcess | None) -> str:
    if proc is None:
        return "hangs"
    if "Traceback (most recent call last)" in proc.stderr:
        return "tracebacks"
    if proc.returncode == 2 and ("rhf-opt: error:" in proc.stderr or "usage:" in proc.stderr):
        return "clean_errors"
    if proc.returncode in (0, 3, 130):
        return "successes"
    return "crashes"


def run_case(argv: list[str], timeout: float) -> tuple[str, str]:
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "rhf_opt.cli", *argv],
            capture_output=True,
            text=True,
            timeout=timeout,
            stdin=subprocess.DEVNULL,
        )
    except subprocess.TimeoutExpired:
        return "hangs", "timeout"
    last = (proc.stderr.strip().splitlines() or [""])[-1][:200]
    return classify(proc), last


def make_cases(n: int, seed: int, tmp: Path) -> list[list[str]]:
    rng = random.Random(seed)
    missions = sorted((ROOT / "problems").glob("*.toml"))
    sources = {p: tomllib.loads(p.read_text()) for p in missions}
    cases = []
    for k in range(n):
        src = rng.choice(missions)
        kind = rng.choices(["mission", "plan", "args", "bytes"], weights=[5, 2, 2, 1])[0]
        out = str(tmp / f"out{k}")
        if kind == "mission":
            path = tmp / f"m{k}.toml"
            path.write_text(to_toml(mutate_mission(rng, sources[src])))
            cases.append(["check", str(path)])
        elif kind == "bytes":
            raw = bytearray(src.read_bytes())
            for _ in range(rng.randint(1, 5)):
                raw[rng.randrange(len(raw))] = rng.randrange(256)
            path = tmp / f"b{k}.toml"
            path.write_bytes(bytes(raw))
            cases.append(["check", str(path)])
        elif kind == "plan":
            plan = json.loads((tmp / "plans" / f"{src.stem}.json").read_text())
            path = tmp / f"p{k}.json"
            path.write_text(json.dumps(mutate_plan(rng, plan)))
            cases.append(["check", str(src), "--plan", str(path)])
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
            cases.append(argv + [flag, value])
    return cases


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=120.0)
    args = ap.parse_args()
    from rhf_opt import runtime

    runtime.configure()
    from rhf_opt.mission import load_mission
    from rhf_opt.planning import fixed_plan

    counts = {"clean_errors": 0, "successes": 0, "tracebacks": 0, "crashes": 0, "hangs": 0}
    examples: dict[str, list] = {k: [] for k in counts}
    with tempfile.TemporaryDirectory(prefix="rhf-fuzz-") as tmp:
        tmp = Path(tmp)
        (tmp / "plans").mkdir()
        for p in sorted((ROOT / "problems").glob("*.toml")):
            m = load_mission(p)
            (tmp / "plans" / f"{p.stem}.json").write_text(json.dumps({"mission": m.name, **fixed_plan(m).to_dict()}))
        cases = make_cases(args.cases, args.seed, tmp)
        with cf.ThreadPoolExecutor(args.jobs) as pool:
            for argv, (kind, last) in zip(cases, pool.map(lambda a: run_case(a, args.timeout), cases)):
                counts[kind] += 1
                if kind != "clean_errors" and len(examples[kind]) < 5:
                    examples[kind].append({"argv": [Path(a).name if "/" in a else a for a in argv], "stderr": last})
    print(json.dumps({"cases": len(cases), **counts, "examples": {k: v for k, v in examples.items() if v}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
