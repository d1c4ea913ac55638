"""The mission file's keys, written once: each table's keys with their defaults, bounds and help.

The loader reads its defaults and bounds here and refuses any key not listed; the dataclasses of
:mod:`rhf_opt.mission._mission` take their defaults from here; docs/missions.md's key tables are
:func:`docs_table` of each (a test compares them). ``[[obstacles]]`` keys differ per type and are
listed with their readers (:data:`rhf_opt.mission._obstacles.KINDS`).
"""

from __future__ import annotations

import dataclasses
from types import MappingProxyType
from typing import Any


@dataclasses.dataclass(frozen=True)
class Key:
    """One key of a table.

    Arguments:
        default: the value when the key is absent; None where the key is required or its default
            depends on other keys (``shown`` then says which).
        help: what it means (Markdown, as the docs show it).
        shown: the default as the docs show it (default: the value itself).
        bounds: the closed range a number must lie in, where the loader checks only that.
    """

    default: Any
    help: str
    shown: str | None = None
    bounds: tuple[float, float] | None = None

    @property
    def docs_default(self) -> str:
        if self.shown is not None:
            return self.shown
        if isinstance(self.default, bool):
            return str(self.default).lower()
        if isinstance(self.default, str):
            return f'`"{self.default}"`'
        if isinstance(self.default, (list, tuple)):
            return "[" + ", ".join(f"{v:g}" for v in self.default) + "]"
        return f"{self.default:g}"


_REQUIRED = "-"

#: Largest coordinate (m) a mission may use: far beyond any flying field, well inside float range.
MAX_COORDINATE = 1e6

TABLES: dict[str, dict[str, Key]] = {
    "": {
        "name": Key(None, "names the results (`plan.json` records it; a plan for another mission is refused)",
                    "the file's stem"),
        "description": Key("", "free text", '`""`'),
    },
    "formation": {
        "shape": Key(None, "a bundled shape: `triangle`, `square`, `pentagon`, `hexagon`, `zhao7`, `pyramid`, "
                     "`bipyramid` (`rhf-opt info SHAPE` lists its leader sets and symmetries)", _REQUIRED),
        "size": Key(None, "side length (m) of a bundled shape", "the shape's own"),
        "nominal": Key(None, "instead of `shape`: the slots `[[x, y], ...]` or `[[x, y, z], ...]`; they must "
                       "affinely span the plane (space), no two may coincide", _REQUIRED),
        "rotate_deg": Key(0.0, "turn the shape about the vertical axis (the nominal forward axis is +x)"),
        "leaders": Key(None, "leader-set size `n_l`, `d + 1 <= n_l <= n`", "d + 1"),
        "initial_leaders": Key(None, "the first segment's leaders (`n_l` distinct agents whose slots affinely span)",
                               "the front of the shape"),
    },
    "vehicle": {
        "max_speed": Key(1.9, "m/s (0.01 to 100)", bounds=(0.01, 100.0)),
        "max_accel": Key(4.0, "m/s^2 (0.01 to 100)", bounds=(0.01, 100.0)),
        "radius": Key(0.12, "body radius (m, 0.005 to 10); two bodies must fit between the closest slots",
                      bounds=(0.005, 10.0)),
        "safety_margin": Key(0.1, "the gap (m, 0 to 10) every body keeps from every other body and from every "
                             "obstacle, floor and ceiling: a hard constraint (`feasible`); the nominal shape itself "
                             "must keep it", bounds=(0.0, 10.0)),
        "downwash": Key(1.0, "3D only (1 to 10): the separation ellipsoid's vertical over its horizontal extent (a "
                        "Crazyflie's 0.3 m over 0.12 m is 2.5). Every separation (the objective's term, the fit's "
                        "constraint, the hard check, `min_separation_m`, the batched scores, the MPCs' rows, the "
                        "closed loop, `validate`) is measured with vertical distances divided by it, so a pair "
                        "stacked 0.5 m apart can violate the margin that the same pair side by side keeps; the one "
                        "margin, `safety_margin`, is kept by the planner, the check and both MPCs alike",
                        bounds=(1.0, 10.0)),
    },
    "control": {
        "kp_leader": Key(4.0, "a leader's position gain (positive)"),
        "kv_leader": Key(4.0, "a leader's velocity gain (positive)"),
        "kp_follower": Key(4.0, "the follower law's position gain (Zhao 2018 eq. 25; positive)"),
        "kv_follower": Key(4.0, "the follower law's velocity gain (positive)"),
    },
    "time": {
        "dt": Key(0.02, "the grid's step (s), at most 0.1"),
        "horizon": Key(None, "the mission's length (s), a whole number of steps, at least 10 and at most 200000 of "
                       "them", _REQUIRED),
    },
    "route": {
        "waypoints": Key(None, "at least two points of the formation's dimension; the first is the start; "
                         "consecutive ones must differ; none may lie inside an obstacle", _REQUIRED),
        "speed": Key(None, "the cruise speed that seeds the timing (at most `max_speed`); the route must be flyable "
                     "within the horizon at it, starting and stopping at rest", "0.8 max_speed"),
        "tolerance": Key(1.0, "m: a waypoint is reached when the centroid passes this close, in route order"),
    },
    "maneuver": {
        "kind": Key("heading", '`A(t) = R(heading) S(t)`; `"free"`: `A(t) = S(t)`'),
        "transition": Key(1.0, "s: the default blend time of a relabelling (each switch of a plan has its own), at "
                          "most half the horizon"),
        "keyframes": Key(None, "prescribed shape keyframes `{ t = ..., A = [[...]] }` in increasing time; a rank-1 "
                         "`A` (a line) is allowed, a point is not", "none"),
        "optimize_shape": Key(None, "may the optimizer change `S(t)`? With it, every prescribed keyframe must be a "
                              "rotation-scaling within `scale`", "true without keyframes"),
        "scale": Key((0.5, 1.5), "bounds on the singular values of an optimized keyframe, `0 < min <= 1 <= max <= "
                     "10`"),
    },
    "reorganization": {
        "max": Key(5, "the most reorganizations a plan may have"),
        "switch_times": Key(None, "a prescribed schedule (increasing, within the horizon), with `leaders`", "none"),
        "leaders": Key(None, "one leader set per segment of the prescribed schedule", "none"),
        "comm_range": Key(1e9, "m: follower-leader range (the `communication` term)", "1e9"),
        "heartbeat_timeout": Key(0.2, "s until a silent agent is declared lost"),
        "formation_error_threshold": Key(0.3, "m: the formation error a recovered formation stays under (Monte "
                                         "Carlo success)"),
    },
    "objective": {
        "mission_time": Key(0.0, "arrival time at the final waypoint (s)"),
        "path_length_spread": Key(1.0, "max - min per-drone path length (m)"),
        "path_length_std": Key(0.0, "standard deviation of the per-drone path lengths (m)"),
        "speed_spread": Key(0.0, "max - min per-drone mean speed over the mission time (m/s)"),
        "waypoints": Key(10.0, "mean squared distance of the formation centre from each waypoint at its arrival "
                         "time, plus arrival after the horizon"),
        "clearance": Key(100.0, "squared shortfall of obstacle clearance below the margin (safety_margin + 0.02 m), "
                         "its mean plus its L4 mean over time; a gate's walls count 0.5 m deeper so the gradient "
                         "points to the opening"),
        "separation": Key(100.0, "the same for pairwise distance below two radii plus the margin"),
        "front": Key(0.0, "followers' minus leaders' mean position along the heading over the shape's size "
                     "(negative when the leaders lead)"),
        "communication": Key(0.0, "mean squared excess of follower-leader distances over `comm_range`"),
        "distortion": Key(1.0, "how far each keyframe is from a similarity of the nominal size"),
        "effort": Key(0.001, "mean squared acceleration"),
        "limits": Key(10.0, "squared excess of the reference speed over 95% of `max_speed`, and of speed and "
                      "acceleration over their limits"),
        "formation_error": Key(10.0, "mean squared follower formation error `|p_i - sum_j w_ij p_j|`"),
    },
    "forest": {
        "seed": Key(0, "seed of the forest's draw"),
        "count": Key(None, "number of trees (more than the region can hold are refused)", _REQUIRED),
        "region": Key(None, "`[[xmin, ymin], [xmax, ymax]]` the trees stand in", _REQUIRED),
        "radius": Key((0.2, 0.4), "`[rmin, rmax]`: each trunk's radius, drawn between them"),
        "min_gap": Key(1.0, "m between trunks"),
        "clear_radius": Key(2.0, "m kept free of trees around each waypoint (without a `corridor`)"),
        "corridor": Key(0.0, "m kept free of trees on each side of the route's legs (0: only around the "
                        "waypoints)"),
    },
    "bounds": {
        "floor": Key(None, "3D only: the lowest height (last coordinate) a body may reach", "none"),
        "ceiling": Key(None, "3D only: the highest height a body may reach", "none"),
    },
    "failure": {
        "kind": Key(None, "`leader` or `follower` (the agent brakes to a hover and falls silent) or `dropout` (its "
                    "link is down for `duration`)", _REQUIRED),
        "time": Key(None, "s, before the horizon", _REQUIRED),
        "agent": Key(-1, "the agent that fails; -1: any agent of that kind, drawn per run"),
        "duration": Key(2.0, "s: a dropout's length"),
    },
    "events": {
        "kind": Key(None, "`loss` (the agent fails as a `[failure]` leader or follower does), `dropout` (its link is "
                    "down for `duration`), `obstacle` (an obstacle that was there all along is found at `time`, as a "
                    "sensor would find it) or `waypoint` (route waypoint `index` moves to `position` at `time`)",
                    _REQUIRED),
        "time": Key(None, "s: when it happens (is found), after the start and before the horizon", _REQUIRED),
        "agent": Key(None, "`loss`, `dropout`: the agent, 0..n-1", "required"),
        "duration": Key(2.0, "`dropout`: s the link is down"),
        "obstacle": Key(None, "`obstacle`: one obstacle table as in `[[obstacles]]` (every type, map files "
                        "included), e.g. `{ type = \"cylinder\", center = [16.0, 1.2], radius = 0.2 }`", "required"),
        "index": Key(None, "`waypoint`: the route waypoint that moves, 1..W-1 (not the start)", "required"),
        "position": Key(None, "`waypoint`: its new position (d numbers), clear of every obstacle", "required"),
    },
}  # fmt: skip

#: The keys each kind of event takes (besides ``kind`` and ``time``).
EVENT_KEYS = MappingProxyType(
    {"loss": ("agent",), "dropout": ("agent", "duration"), "obstacle": ("obstacle",), "waypoint": ("index", "position")}
)

#: The tables a mission file may hold (``[[obstacles]]`` besides those above; ``[[events]]`` is an
#: array of tables too).
TABLE_NAMES = (*(t for t in TABLES if t), "obstacles")


def default(table: str, key: str) -> Any:
    """The default of ``table.key`` (None where required or derived)."""
    return TABLES[table][key].default


def keys(table: str) -> set[str]:
    """The keys ``table`` may hold."""
    return set(TABLES[table])


def docs_table(table: str) -> list[str]:
    """docs/missions.md's Markdown table of ``table``: a header and one row per key."""
    head = "| term | default | what it measures |" if table == "objective" else "| key | default | meaning |"
    rows = [f"| `{k}` | {key.docs_default} | {key.help} |" for k, key in TABLES[table].items()]
    return [head, "| --- | --- | --- |", *rows]


#: The objective's terms and their default weights (:mod:`rhf_opt.score` defines each term).
DEFAULT_WEIGHTS = MappingProxyType({k: float(key.default) for k, key in TABLES["objective"].items()})
