"""The generated inputs of fuzz_cli.py: odd values, mutated missions and plans, and Python API calls
with arguments of the wrong kind or value."""

from __future__ import annotations

import copy
import json
import math
import random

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


#: Python API calls with arguments of the wrong kind or value; each must raise a TypeError or a
#: MissionError/FormationError (a ValueError) that names what is wrong.
API_CALLS = [
    "rh.optimize({mission!r})",
    "rh.optimize(42)",
    "rh.optimize({mission!r}, 'best')",
    "rh.optimize({mission!r}, options=rh.Options(fit=rh.FitSettings(iterations=0)))",
    "rh.optimize({mission!r}, options='fast')",
    "rh.rollout({mission!r}, None)",
    "rh.rollout({mission!r}, {{'segments': 1}})",
    "rh.sweep({{'sweep': {{'missions': 3}}}})",
    "rh.sweep(7)",
    "rh.random_mission(-1)",
    "rh.random_mission(1.5)",
    "rh.montecarlo({mission!r}, runs=-3)",
    "rh.montecarlo({mission!r}, kind='meteor')",
    "rh.simulate({mission!r}, rh.initial_plan({mission!r}), controller='lqr')",
    "rh.simulate({mission!r}, rh.initial_plan({mission!r}), settings=rh.flight.FlightSettings(horizon=0))",
    "rh.evaluate_batch({mission!r}, [])",
    "rh.initial_plan([1, 2, 3])",
    "rh.FitSettings(learning_rate=float('nan'))",
    "rh.export_crazyswarm2('/nonexistent', '/tmp/x')",
    "rh.Formation.create([[0, 0], [1, 0]], [0, 1])",
]
API_CODE = """
import sys
from rhf_opt import runtime
runtime.configure()
import rhf_opt as rh
try:
    {call}
except TypeError as exc:
    print("clean: TypeError:", exc)
except ValueError as exc:  # MissionError and FormationError
    print("clean:", type(exc).__name__, exc)
else:
    print("clean: accepted")
"""
