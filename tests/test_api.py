"""The public API checks its arguments as the command line does: a path or a document where a
Mission is expected is loaded, anything else is a TypeError naming the argument."""

import tomllib

import pytest
from conftest import ROOT

import rhf_opt as rh
from rhf_opt.errors import MissionError

HOOP = ROOT / "problems" / "hoop.toml"


def test_importing_rhf_opt_loads_nothing_heavy_and_changes_no_environment():
    import subprocess
    import sys

    code = "import os, sys; e = dict(os.environ); import rhf_opt; print('jax' in sys.modules, dict(os.environ) == e)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "True"]


def test_a_mission_may_be_given_as_a_path_or_a_document():
    doc = tomllib.loads(HOOP.read_text())
    for given in (HOOP, str(HOOP), doc):
        plan = rh.initial_plan(given)
        assert plan.n_segments == 1 and len(plan.waypoint_times) == len(doc["route"]["waypoints"])


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: rh.optimize(42), "mission: expected a Mission, a mission file's path or a mission dict, got int"),
        (lambda: rh.rollout(HOOP, 5), "plan: expected a Plan"),
        (lambda: rh.sweep(3), "spec: expected a SweepSpec, a spec file's path or a spec dict, got int"),
        (lambda: rh.simulate(HOOP, rh.initial_plan(HOOP), disturbance=1.0), "disturbance: expected a Disturbance"),
    ],
)
def test_arguments_of_the_wrong_kind_are_type_errors_naming_them(call, message):
    with pytest.raises(TypeError, match=message):
        call()


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: rh.random_mission(-1), "seed = -1 must be at least 0"),
        (lambda: rh.optimize(HOOP, "best"), "method = 'best': expected one of fixed, heuristic, optimized"),
        (lambda: rh.montecarlo(HOOP, runs=0), "runs = 0 must be at least 1"),
        (lambda: rh.simulate(HOOP, rh.initial_plan(HOOP), controller="lqr"), "controller = 'lqr': expected one of"),
        (lambda: rh.Options(fit=rh.FitSettings(iterations=0)), "options.fit.iterations = 0 must be positive"),
    ],
)
def test_bad_values_are_mission_errors_naming_them(call, message):
    with pytest.raises(MissionError, match=message):
        call()


def test_the_top_level_names_are_one_list():
    """__all__ comes from _EXPORTS; the TYPE_CHECKING imports name the same names from the same
    subpackages; every name resolves to the object its subpackage exports."""
    import ast
    import importlib

    from conftest import ROOT

    tree = ast.parse((ROOT / "rhf_opt" / "__init__.py").read_text(encoding="utf-8"))
    block = next(n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING")
    typed = {(imp.module, a.name) for imp in block.body for a in imp.names}
    listed = {(package, name) for package, names in rh._EXPORTS.items() for name in names}
    assert typed == listed
    assert sorted(rh.__all__) == sorted(["FormationError", "MissionError", "__version__", *rh._HOME])
    for package, name in listed:
        assert getattr(rh, name) is getattr(importlib.import_module(f"rhf_opt.{package}"), name), name


def test_library_edge_cases_are_clean_errors():
    from rhf_opt import Formation, FormationError, named_shape, rollout
    from rhf_opt.mission import load_mission, mission_from_dict

    f = Formation.create(named_shape("pentagon"), [0, 1, 4])
    with pytest.raises(FormationError, match="one loss at a time"):
        f.reorganize(lost=[0, 1])
    with pytest.raises(TypeError, match="expected a Plan"):
        rollout(load_mission(ROOT / "problems" / "exp4_pentagon.toml"), None)
    dense = {
        "name": "t",
        "formation": {"shape": "pentagon", "size": 1.2, "leaders": 3},
        "time": {"dt": 0.05, "horizon": 20.0},
        "route": {"waypoints": [[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]], "speed": 1.0},
        "forest": {"seed": 1, "count": 12, "region": [[1, -3], [4, 3]], "radius": [0.1, 0.2]},
    }
    with pytest.raises(MissionError) as exc:
        mission_from_dict(dense, "f.toml")
    assert str(exc.value).startswith("f.toml: forest.count:") and "\n" not in str(exc.value)


def test_each_subpackage_exposes_exactly_the_names_its_docs_list():
    import importlib
    import re

    text = (ROOT / "docs" / "design.md").read_text(encoding="utf-8")
    section = text.split("### Public names", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `(rhf_opt\.[\w.]+)` \| (.*) \|$", section, flags=re.M)
    assert len(rows) == 12
    for package, names in rows:
        module = importlib.import_module(package)
        listed = set(re.findall(r"`(\w+)`", names))
        assert set(module.__all__) == listed, package
        exposed = {}
        exec(f"from {package} import *", exposed)  # noqa: S102
        assert set(exposed) - {"__builtins__"} == listed, package
