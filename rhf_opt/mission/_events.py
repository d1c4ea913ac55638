"""The ``[[events]]`` of a mission file: what happens in flight (a drone lost, a link down, an
obstacle found late, a goal moved), each at its time.

The plan is made without what an event reveals: an obstacle event's obstacle was there all along
but is known only from its time (as a sensor would find it), a waypoint event's new position only
from its time. :meth:`rhf_opt.Mission.known_at` is the mission as known at a time; the flight is
judged against :attr:`rhf_opt.Mission.truth`, everything revealed.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ._environment import obstacle_distances
from ._schema import EVENT_KEYS, MAX_COORDINATE, default
from ._tables import TableReader

#: The kinds of event.
EVENT_KINDS = tuple(EVENT_KEYS)


@dataclasses.dataclass(frozen=True)
class Event:
    """One event: ``kind`` (:data:`EVENT_KINDS`) at ``time`` (s); ``agent`` (``loss``,
    ``dropout``), ``duration`` (``dropout``), ``obstacle`` (the found obstacle's report name),
    ``index`` and ``position`` (``waypoint``: where route waypoint ``index`` moves)."""

    kind: str
    time: float
    agent: int | None = None
    duration: float | None = None
    obstacle: str | None = None
    index: int | None = None
    position: tuple[float, ...] | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the kind, the time and the kind's own keys."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclasses.dataclass(frozen=True)
class Revealed:
    """The obstacles known from ``time`` on: the environment, its report names, the gates' and
    hoops' centres and the maps, with every obstacle event up to ``time`` (cumulative)."""

    time: float
    environment: Any
    obstacle_names: tuple[str, ...]
    gates: tuple
    maps: tuple


def read_events(rd: TableReader, n: int, d: int, horizon: float, waypoints: np.ndarray) -> tuple[list, list]:
    """The ``[[events]]`` tables, validated: their :class:`Event` (obstacle names filled in by the
    caller) and, for each obstacle event, ``(time, reader, label, event index)`` for the obstacle
    reader. Errors name the file, the key and the value."""
    events, hidden = [], []
    for i, ev in enumerate(rd.tables("events", "[[events]]")):
        kind = ev.get("kind")
        if kind not in EVENT_KINDS:
            raise ev.fail("kind", f"= {kind!r}: expected one of {', '.join(EVENT_KINDS)}")
        ev.check_unknown({"kind", "time", *EVENT_KEYS[kind]})
        t = ev.number("time", positive=True)
        if t >= horizon:
            raise ev.fail("time", f"= {t} s is not before the horizon {horizon} s")
        if kind in ("loss", "dropout"):
            agent = ev.number("agent", integer=True)
            if not 0 <= agent < n:
                raise ev.fail("agent", f"= {agent}: expected an agent index in 0..{n - 1}")
            duration = (
                ev.number("duration", default("events", "duration"), positive=True) if kind == "dropout" else None
            )
            events.append(Event(kind, t, agent=agent, duration=duration))
        elif kind == "obstacle":
            if ev.get("obstacle") is None:
                raise ev.fail("obstacle", "is required (an obstacle table as in [[obstacles]])")
            hidden.append((t, ev.table("obstacle"), f"events[{i}] ", i))
            events.append(Event(kind, t))
        else:
            w = len(waypoints)
            index = ev.number("index", integer=True)
            if not 1 <= index < w:
                raise ev.fail("index", f"= {index}: expected a route waypoint 1..{w - 1} (the start cannot move)")
            position = ev.array("position", f"{d} numbers", ndim=1)
            if position is None or position.shape != (d,):
                raise ev.fail("position", f"expected {d} numbers, got {ev.get('position')!r}")
            events.append(Event(kind, t, index=index, position=tuple(float(x) for x in position)))
    losses = [e for e in events if e.kind in ("loss", "dropout")]
    if len(losses) > 1 or (losses and "failure" in rd.data):
        raise rd.fail("events", "a flight holds one loss or dropout (an event or [failure]), not several")
    return events, hidden


def check_moved_waypoints(rd: TableReader, events, last, env, maps, radius: float) -> None:
    """A waypoint event's position must leave a body room: outside every obstacle (those found
    later included) and within the bounds."""
    env, maps = (env, maps) if last is None else (last.environment, last.maps)
    for i, e in enumerate(events):
        if e.kind != "waypoint":
            continue
        p = np.asarray(e.position)[None]
        if np.any(np.abs(p) > MAX_COORDINATE):
            raise rd.fail(f"events[{i}].position", f"= {list(e.position)}: beyond {MAX_COORDINATE:g} m")
        near = min([float(np.asarray(obstacle_distances(env, p)).min())] + [float(m.distance(p)[0]) for m in maps])
        if near < radius:
            raise rd.fail(
                f"events[{i}].position",
                f"= {list(e.position)} is {max(near, 0.0):.3f} m from an obstacle or a bound (a body needs {radius} m)",
            )
