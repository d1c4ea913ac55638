"""One run as the data a report page draws: the frames the slider moves through, who leads when,
the topology and shape edges, the timeline and the plotly figures of the world and the paths."""

from __future__ import annotations

import numpy as np
from matplotlib.colors import to_hex
from scipy.spatial import ConvexHull, QhullError

from ...plan._plan import capped_blends
from ...score._safety import describe
from .._plotting import agent_colors
from ._scene import map_traces, millimetres, obstacle_traces, route_trace

#: The most drone positions (frames x drones) a page holds for its slider: 5 drones keep every
#: step of a 78 s mission, 200 drones one step in 3; the page stays a few MB for any swarm.
POSITIONS_BUDGET = 100_000
#: The most path vertices a page draws (all drones together): a browser redraws every path at
#: each slider step, so 200 drones keep a point every 0.7 s of a 68 s mission (their paths are
#: smooth) and a software renderer still moves the slider in under a second.
PATH_BUDGET = 20_000
#: Fewest frames (and path points) a page keeps, however large the swarm.
MIN_FRAMES = 100
#: Marker colours by role (the drones' own colours draw their paths).
LEADER, FOLLOWER, HIGHLIGHT = "#d62728", "#1f77b4", "#ffb000"


def frame_indices(steps: int, n: int, budget: int = POSITIONS_BUDGET) -> np.ndarray:
    """The samples kept (``budget`` positions of ``n`` drones): evenly spaced, the first and the
    last always kept."""
    frames = int(np.clip(budget // max(n, 1), MIN_FRAMES, steps))
    return np.unique(np.linspace(0, steps - 1, frames).round().astype(int))


def shape_edges(nominal: np.ndarray) -> list[list[int]]:
    """Slot pairs of the nominal shape's convex hull: the outline an affine map carries along
    (an affine image of a hull is the hull of the image). Edges inside a flat face (the diagonal
    qhull's triangles put across a square) are left out. Empty for a degenerate shape."""
    r = np.asarray(nominal, dtype=float)
    if len(r) < r.shape[1] + 1:
        return []
    try:
        hull = ConvexHull(r)
    except QhullError:  # flat (a planar shape in 3D, collinear in 2D): no hull to draw
        return []
    planes: dict[tuple[int, int], list[np.ndarray]] = {}
    for simplex, plane in zip(hull.simplices, hull.equations):
        for a in range(len(simplex)):
            for b in range(a + 1, len(simplex)):
                planes.setdefault(tuple(sorted((int(simplex[a]), int(simplex[b])))), []).append(plane)
    scale = max(float(np.ptp(r, axis=0).max()), 1e-12)
    flat = lambda ps: len(ps) == 2 and np.allclose(ps[0], ps[1], atol=1e-9 * scale)  # noqa: E731
    return [list(e) for e, ps in sorted(planes.items()) if not flat(ps)]


def _role_changes(lead: np.ndarray, slots: np.ndarray, keep: np.ndarray) -> list[dict]:
    """Run-length list of (frame, leaders, slots): the page finds a frame's roles by bisection."""
    out, last = [], None
    for f, k in enumerate(keep):
        key = (tuple(np.flatnonzero(lead[k]).tolist()), tuple(slots[k].tolist()))
        if key != last:
            out.append({"frame": f, "leaders": list(key[0]), "slots": list(key[1])})
            last = key
    return out


def _segments(t: np.ndarray, lead: np.ndarray) -> list[dict]:
    """Stretches of one leader set as flown (from trajectories.csv, so a reorganization shows)."""
    out, start = [], 0
    for k in range(1, len(t) + 1):
        if k == len(t) or np.any(lead[k] != lead[start]):
            out.append({"start_s": float(t[start]), "end_s": float(t[min(k, len(t) - 1)]),
                        "leaders": np.flatnonzero(lead[start]).tolist()})  # fmt: skip
            start = k
    return out


def _events(mission) -> list[dict]:
    """The mission's scripted failure and its ``[[events]]``, each with its time and a label."""
    out = []
    f = mission.failure
    if f is not None:
        who = "a drone drawn per run" if f.agent < 0 else f"drone {f.agent}"
        label = f"{f.kind} failure ({who})" + (f" for {f.duration:g} s" if f.kind == "dropout" else "")
        out.append({"time_s": float(f.time), "label": label})
    for e in mission.events:
        label = {
            "loss": f"drone {e.agent} lost",
            "dropout": f"drone {e.agent}'s link down for {e.duration:g} s",
            "obstacle": f"{e.obstacle} found",
            "waypoint": f"waypoint {e.index} moved to {list(e.position)}",
        }[e.kind]
        out.append({"time_s": float(e.time), "label": label})
    return out


def _violations(metrics: dict) -> list[dict]:
    return [
        {"time_s": float(v["time_s"]), "agents": [int(a) for a in v.get("agents", [])], "text": describe(v)}
        for v in metrics.get("violations") or []
        if v.get("time_s") is not None
    ]


def panel_data(label: str, run) -> dict:
    """The page's data for one run folder (a :class:`~rhf_opt.interop.RunFolder`).

    Returns:
        A JSON-able dict: ``t`` (F,), ``positions`` (F, n, 3) in metres (mm precision), ``changes``
        (the roles by frame), ``shape`` (slot pairs), the ``timeline`` (segments, switches,
        blends, events, violations) and the plotly ``traces`` of the world and the paths.
    """
    mission, plan, data, metrics = run.mission, run.plan, run.trajectories, run.metrics or {}
    t, pos = np.asarray(data["t"]), np.asarray(data["positions"], dtype=float)
    steps, n, _ = pos.shape
    keep = frame_indices(steps, n)
    d = mission.d
    frames = pos[keep][..., :d]
    lo, hi = pos.min((0, 1)), pos.max((0, 1))
    z_range = (float(lo[2]) - 1.0, float(hi[2]) + 1.0)
    # the world as flown: the obstacles found in flight and the waypoints where they moved to
    truth = mission.truth
    world = obstacle_traces(truth, z_range) + map_traces(truth) + [route_trace(truth)]
    colors = [to_hex(c) for c in agent_colors(n)]
    route = pos[frame_indices(steps, n, PATH_BUDGET)][..., :d]
    paths = []
    for i in range(n):
        trace = {"type": "scatter3d" if d == 3 else "scatter", "name": f"drone {i}", "mode": "lines",
                 "x": millimetres(route[:, i, 0]), "y": millimetres(route[:, i, 1]),
                 "line": {"color": colors[i], "width": 3 if d == 3 else 1.5}, "hoverinfo": "name",
                 "legendgroup": "paths", "showlegend": n <= 12}  # fmt: skip
        if d == 3:
            trace["z"] = millimetres(route[:, i, 2])
        paths.append(trace)
    switches = np.asarray(plan.switch_times, dtype=float)
    blends = np.asarray(capped_blends(switches, plan.transitions), dtype=float) if len(switches) else np.zeros(0)
    return {
        "label": label,
        "d": d,
        "n": n,
        "t": np.round(t[keep], 4).tolist(),
        "positions": np.round(frames, 3).tolist(),
        "changes": _role_changes(np.asarray(data["leader"]), np.asarray(data["slots"]), keep),
        "shape": shape_edges(mission.nominal),
        "colors": colors,
        "traces": {"world": world, "paths": paths},
        "timeline": {
            "end_s": float(t[-1]),
            "segments": _segments(t, np.asarray(data["leader"])),
            "switches_s": switches.round(4).tolist(),
            "blends": [[float(s), float(s + b)] for s, b in zip(switches, blends)],
            "events": _events(mission),
            "violations": _violations(metrics),
        },
        "feasible": metrics.get("feasible"),
    }
