"""The mission's world as plotly traces: obstacles (one trace per kind), maps (clouds thinned),
the route and its waypoints. Surfaces are triangle meshes (3D) or filled outlines (2D)."""

from __future__ import annotations

import numpy as np

#: The most points of the maps a page draws (all maps together; evenly subsampled, seeded).
MAP_POINTS = 20_000
#: Segments around a circle (cylinders, spheres, hoops, 2D discs).
_AROUND = 24
_OBSTACLE = "rgb(140,140,140)"
_HOOP = "rgb(214,39,40)"


def _ring(n: int = _AROUND) -> tuple[np.ndarray, np.ndarray]:
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.cos(a), np.sin(a)


def _grid_faces(rows: int, cols: int, wrap_rows: bool) -> np.ndarray:
    """Triangles of a (rows, cols) vertex grid, columns wrapped (rows too if ``wrap_rows``)."""
    faces = []
    for i in range(rows if wrap_rows else rows - 1):
        for j in range(cols):
            a, b = i * cols + j, i * cols + (j + 1) % cols
            c, e = ((i + 1) % rows) * cols + j, ((i + 1) % rows) * cols + (j + 1) % cols
            faces += [(a, b, e), (a, e, c)]
    return np.array(faces, dtype=np.int64)


def _cylinder(c: np.ndarray, z_lo: float, z_hi: float):
    """A pillar; an end beyond the drawn height range is left open (the pillar goes on)."""
    cos, sin = _ring()
    lo, hi = max(c[3], z_lo), min(c[4], z_hi)
    x, y = c[0] + c[2] * cos, c[1] + c[2] * sin
    verts = np.concatenate([np.stack([x, y, np.full_like(x, z)], -1) for z in (lo, hi)])
    verts = np.concatenate([verts, [[c[0], c[1], lo], [c[0], c[1], hi]]])
    m = len(cos)
    faces = [_grid_faces(2, m, wrap_rows=False)]
    if c[3] >= z_lo:
        faces.append(np.array([(2 * m, (j + 1) % m, j) for j in range(m)]))
    if c[4] <= z_hi:
        faces.append(np.array([(2 * m + 1, m + j, m + (j + 1) % m) for j in range(m)]))
    used = np.unique(np.concatenate(faces))
    remap = np.full(len(verts), -1)
    remap[used] = np.arange(len(used))
    return verts[used], remap[np.concatenate(faces)]


def _sphere(s: np.ndarray):
    cos, sin = _ring()
    polar = np.linspace(0.0, np.pi, _AROUND // 2 + 1)
    verts = np.concatenate(
        [np.stack([np.sin(p) * cos, np.sin(p) * sin, np.full_like(cos, np.cos(p))], -1) for p in polar]
    )
    return s[:3] + s[3] * verts, _grid_faces(len(polar), len(cos), wrap_rows=False)


def _box(b: np.ndarray):
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    c, s = np.cos(b[6]), np.sin(b[6])
    local = corners * b[3:6]
    verts = np.stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1], local[:, 2]], -1) + b[:3]
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
             (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]  # fmt: skip
    return verts, np.array(faces)


def _torus(h: np.ndarray):
    """A hoop: a ring of radius h[4] and tube h[5] in the vertical plane with normal yaw h[3]."""
    normal = np.array([np.cos(h[3]), np.sin(h[3]), 0.0])
    side, up = np.array([-normal[1], normal[0], 0.0]), np.array([0.0, 0.0, 1.0])
    cu, su = _ring(2 * _AROUND)
    cv, sv = _ring(_AROUND // 2)
    centre = h[:3] + h[4] * (cu[:, None] * side + su[:, None] * up)  # (U, 3)
    radial = cu[:, None] * side + su[:, None] * up
    verts = centre[:, None, :] + h[5] * (cv[None, :, None] * radial[:, None, :] + sv[None, :, None] * normal)
    return verts.reshape(-1, 3), _grid_faces(len(cu), len(cv), wrap_rows=True)


def _mesh_trace(parts, name: str, color: str) -> dict:
    """One Mesh3d of many (vertices, faces) parts."""
    verts, faces, base = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + base)
        base += len(v)
    v, f = np.concatenate(verts), np.concatenate(faces)
    return {
        "type": "mesh3d", "name": name, "x": millimetres(v[:, 0]), "y": millimetres(v[:, 1]), "z": millimetres(v[:, 2]),
        "i": f[:, 0].tolist(), "j": f[:, 1].tolist(), "k": f[:, 2].tolist(), "color": color, "opacity": 0.45,
        "flatshading": True, "hoverinfo": "name", "showlegend": True,
    }  # fmt: skip


def _outline_trace(outlines, name: str, color: str) -> dict:
    """One filled 2D Scatter of many closed outlines (gaps between them)."""
    xs, ys = [], []
    for o in outlines:
        o = np.concatenate([o, o[:1]])
        xs += [*millimetres(o[:, 0]), None]
        ys += [*millimetres(o[:, 1]), None]
    return {
        "type": "scatter", "name": name, "x": xs, "y": ys, "mode": "lines", "fill": "toself",
        "fillcolor": color.replace("rgb", "rgba").replace(")", ",0.45)"), "line": {"color": color, "width": 1},
        "hoverinfo": "name",
    }  # fmt: skip


def _disc(center, r: float) -> np.ndarray:
    cos, sin = _ring(40)
    return np.stack([center[0] + r * cos, center[1] + r * sin], -1)


def _rectangle(b: np.ndarray) -> np.ndarray:
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float) * b[2:4]
    c, s = np.cos(b[4]), np.sin(b[4])
    return corners @ np.array([[c, s], [-s, c]]) + b[:2]


def millimetres(x) -> list:
    """Millimetres: what a page needs, a third of the bytes of full precision."""
    return np.round(np.asarray(x, dtype=float), 3).tolist()


def obstacle_traces(mission, z_range: tuple[float, float]) -> list[dict]:
    """Plotly trace dicts of the mission's obstacles, one per kind present: meshes in 3D, filled
    outlines in 2D. Unbounded cylinders are drawn over ``z_range`` (m)."""
    env, d = mission.environment, mission.d
    out = []
    if d == 3:
        kinds = (
            ("cylinders", env.cylinders, lambda c: _cylinder(c, *z_range), _OBSTACLE),
            ("spheres", env.spheres, _sphere, _OBSTACLE),
            ("boxes", env.boxes, _box, _OBSTACLE),
            ("hoops", env.hoops, _torus, _HOOP),
        )
        for name, rows, mesh, color in kinds:
            if len(rows):
                out.append(
                    _mesh_trace([mesh(np.asarray(r, dtype=float)) for r in rows], f"{name} ({len(rows)})", color)
                )
        return out

    def posts(h):
        side = np.array([-np.sin(h[2]), np.cos(h[2])])
        return [_disc(h[:2] + sgn * h[3] * side, h[4]) for sgn in (-1, 1)]

    kinds = (
        ("cylinders", env.cylinders, lambda c: [_disc(c[:2], c[2])], _OBSTACLE),
        ("discs", env.spheres, lambda s: [_disc(s[:2], s[2])], _OBSTACLE),
        ("boxes", env.boxes, lambda b: [_rectangle(b)], _OBSTACLE),
        ("hoops", env.hoops, posts, _HOOP),
    )
    for name, rows, outline, color in kinds:
        if len(rows):
            shapes = [o for r in rows for o in outline(np.asarray(r, dtype=float))]
            out.append(_outline_trace(shapes, f"{name} ({len(rows)})", color))
    return out


def map_traces(mission) -> list[dict]:
    """The maps' points as one marker trace each, at most :data:`MAP_POINTS` in all."""
    out, total = [], sum(len(m.points) for m in mission.maps)
    for m in mission.maps:
        pts = np.asarray(m.points, dtype=float)
        keep = max(1, int(MAP_POINTS * len(pts) / max(total, 1)))
        if len(pts) > keep:
            pts = pts[np.sort(np.random.default_rng(0).choice(len(pts), keep, replace=False))]
        trace = {"name": f"{m.name} ({len(m.points)} points)", "x": millimetres(pts[:, 0]), "y": millimetres(pts[:, 1]),
                 "mode": "markers", "marker": {"size": 2 if mission.d == 3 else 3, "color": "rgb(90,90,90)",
                                               "opacity": 0.6}, "hoverinfo": "name"}  # fmt: skip
        if mission.d == 3:
            trace |= {"type": "scatter3d", "z": millimetres(pts[:, 2])}
        else:
            trace["type"] = "scattergl"
        out.append(trace)
    return out


def route_trace(mission) -> dict:
    """The route: its waypoints joined in order, the waypoints marked."""
    w = np.asarray(mission.waypoints, dtype=float)
    trace = {"name": "route and waypoints", "x": millimetres(w[:, 0]), "y": millimetres(w[:, 1]),
             "mode": "lines+markers",
             "line": {"color": "black", "width": 2, "dash": "dot"},
             "marker": {"symbol": "diamond", "size": 6 if mission.d == 3 else 10, "color": "black"},
             "text": [f"waypoint {i}" for i in range(len(w))], "hoverinfo": "text"}  # fmt: skip
    if mission.d == 3:
        return trace | {"type": "scatter3d", "z": millimetres(w[:, 2])}
    return trace | {"type": "scatter"}
