"""The mission schema is the one place each key, default and bound is written: the loader, the
dataclasses and docs/missions.md's tables agree with it."""

from __future__ import annotations

import dataclasses
import re

import pytest
from conftest import ROOT

from rhf_opt.errors import MissionError
from rhf_opt.mission import Failure, Gains, Vehicle, mission_from_dict
from rhf_opt.mission._schema import DEFAULT_WEIGHTS, TABLES, default, docs_table

MINIMAL = {
    "formation": {"shape": "square"},
    "time": {"horizon": 20.0},
    "route": {"waypoints": [[0.0, 0.0], [6.0, 0.0]]},
}


def _docs_tables() -> dict[str, list[str]]:
    """Each section's first Markdown table in docs/missions.md, by table name ("" at the top level)."""
    out, cur = {}, None
    for line in (ROOT / "docs" / "missions.md").read_text().splitlines():
        if line.startswith("## "):
            m = re.match(r"## (?:`\[\[?(\w+)\]?\]`|(Top level))", line)
            cur = (m.group(1) or "") if m else None
        elif cur is not None and line.startswith("|"):
            out.setdefault(cur, []).append(line)
        elif cur in out and not line.startswith("|"):
            cur = None  # the first table only
    return out


@pytest.mark.parametrize("table", list(TABLES))
def test_the_docs_table_is_the_schema(table):
    assert _docs_tables().get(table) == docs_table(table)


def test_the_loader_and_the_dataclasses_take_the_schema_defaults():
    m = mission_from_dict(MINIMAL | {"failure": {"kind": "dropout", "time": 5.0}})
    assert dataclasses.asdict(m.vehicle) == {k: default("vehicle", k) for k in TABLES["vehicle"]}
    assert dataclasses.asdict(m.gains) == {k: default("control", k) for k in TABLES["control"]}
    assert dataclasses.asdict(Vehicle()) == dataclasses.asdict(m.vehicle) and Gains() == m.gains
    assert (m.dt, m.waypoint_tolerance, m.transition, m.maneuver) == (
        default("time", "dt"), default("route", "tolerance"), default("maneuver", "transition"), "heading"
    )  # fmt: skip
    assert m.scale == default("maneuver", "scale") and m.max_reorganizations == default("reorganization", "max")
    for k in ("comm_range", "formation_error_threshold", "heartbeat_timeout"):
        assert getattr(m, k) == default("reorganization", k)
    assert dict(m.weights) == dict(DEFAULT_WEIGHTS) == {k: key.default for k, key in TABLES["objective"].items()}
    assert (m.failure.agent, m.failure.duration) == (default("failure", "agent"), default("failure", "duration"))
    assert Failure("dropout", 0, 5.0).duration == m.failure.duration


@pytest.mark.parametrize("table", [t for t in TABLES if t not in ("", "forest", "failure", "events")])
def test_a_key_the_schema_does_not_list_is_refused_by_name(table):
    doc = {**MINIMAL, table: {**MINIMAL.get(table, {}), "colour": 1}}
    with pytest.raises(MissionError, match=rf"{table}\.colour"):
        mission_from_dict(doc)


def test_an_events_key_the_schema_does_not_list_is_refused_by_name():
    doc = {**MINIMAL, "events": [{"kind": "loss", "agent": 0, "time": 1.0, "colour": 1}]}
    with pytest.raises(MissionError, match=r"events\[0\]\.colour"):
        mission_from_dict(doc)


def test_vehicle_bounds_are_the_schema_bounds():
    for key, spec in TABLES["vehicle"].items():
        lo, hi = spec.bounds
        with pytest.raises(MissionError, match=rf"vehicle\.{key}: = {hi * 2} is not a physical value"):
            mission_from_dict(MINIMAL | {"vehicle": {key: hi * 2}})
