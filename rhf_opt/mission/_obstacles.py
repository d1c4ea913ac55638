"""The ``[[obstacles]]``, ``[forest]`` and ``[bounds]`` tables of a mission file."""

from __future__ import annotations

import dataclasses
import math
import stat
from pathlib import Path
from types import MappingProxyType

import numpy as np

from ..errors import MissionError
from ._environment import Environment, random_forest
from ._events import Revealed
from ._grid import check_size, distance_grid
from ._map import ObstacleMap, obstacle_map, place
from ._map_files import SUFFIXES, read_map
from ._schema import MAX_COORDINATE, default, keys
from ._tables import TableReader


def _gate_boxes(o: TableReader, d: int) -> list[list[float]]:
    """A gate is a wall with an opening: ``width`` (m) wide (and ``height`` tall in 3D), walls
    ``wall`` m long beside it (and above and below it in 3D), ``thickness`` deep along the gate's
    normal (``yaw_deg``, the direction of flight through it). Built from boxes, so a formation
    must really fly through the opening."""
    c = o.array("center", f"{d} numbers", ndim=1)
    if c is None or c.shape != (d,):
        raise o.fail("center", f"expected {d} numbers")
    width, wall = o.number("width", positive=True), o.number("wall", 2.0, positive=True)
    depth, yaw = o.number("thickness", 0.1, positive=True), math.radians(o.angle("yaw_deg", 0.0))
    across = np.array([-math.sin(yaw), math.cos(yaw)])
    half_side = width / 2 + wall / 2
    if d == 2:
        return [[*(c + sign * half_side * across), depth / 2, wall / 2, yaw] for sign in (-1, 1)]
    height = o.number("height", positive=True)
    span = height / 2 + wall
    sides = [[*(c + np.r_[sign * half_side * across, 0.0]), depth / 2, wall / 2, span, yaw] for sign in (-1, 1)]
    lintels = [
        [*(c + np.r_[0.0, 0.0, sign * (height / 2 + wall / 2)]), depth / 2, width / 2, wall / 2, yaw]
        for sign in (-1, 1)
    ]
    return sides + lintels


class _Collected:
    """The obstacles read so far, by Environment kind, each row with its report name."""

    def __init__(self, exact_within: float, waypoints: np.ndarray, pad: float):
        self.exact_within = exact_within  # m: a mesh's hard distances are exact below this
        self.waypoints = waypoints
        self.grid_box = (waypoints.min(axis=0) - pad, waypoints.max(axis=0) + pad)  # the distance grid's box
        self.size_keys: list[str] = []  # each map's resolution key, for the grid's size error
        self.rows = {kind: [] for kind in ("spheres", "cylinders", "boxes", "hoops")}
        self.names = {kind: [] for kind in self.rows}
        self.gates: list[tuple[float, ...]] = []
        self.maps: list[ObstacleMap] = []
        self.files: dict[str, bytes] = {}  # each map file's bytes as read, by its name in the mission

    def add(self, kind: str, rows: list, label: str) -> None:
        self.rows[kind].extend(rows)
        self.names[kind].extend([label] * len(rows))


def _centre(o: TableReader, d: int) -> np.ndarray:
    c = o.array("center", f"{d} numbers", ndim=1)
    if c is None or c.shape != (d,):
        raise o.fail("center", f"expected {d} numbers")
    return c


def _sphere(o: TableReader, d: int, out: _Collected, label: str) -> None:
    c = _centre(o, d)
    out.add("spheres", [[*c, o.number("radius", positive=True)]], label)


def _cylinder(o: TableReader, d: int, out: _Collected, label: str) -> None:
    c = o.array("center", "2 numbers (x, y)", ndim=1)
    if c is None or c.shape[0] < 2:
        raise o.fail("center", "expected at least the (x, y) of the axis")
    row = [c[0], c[1], o.number("radius", positive=True), o.number("z_min", -1e9), o.number("z_max", 1e9)]
    out.add("cylinders", [row], label)


def _box(o: TableReader, d: int, out: _Collected, label: str) -> None:
    c = o.array("center", f"{d} numbers", ndim=1)
    s = o.array("size", f"{d} full side lengths", ndim=1)
    if c is None or c.shape != (d,) or s is None or s.shape != (d,) or np.any(s <= 0):
        raise o.fail("size", f"center and size must be {d} numbers each, sizes positive")
    out.add("boxes", [[*c, *(s / 2), math.radians(o.angle("yaw_deg", 0.0))]], label)


def _gate(o: TableReader, d: int, out: _Collected, label: str) -> None:
    out.add("boxes", _gate_boxes(o, d), label)
    out.gates.append(tuple(float(x) for x in o.array("center", f"{d} numbers", ndim=1)))


def _hoop(o: TableReader, d: int, out: _Collected, label: str) -> None:
    c = _centre(o, d)
    ring, tube = o.number("radius", positive=True), o.number("thickness", 0.05, positive=True)
    if tube >= ring:
        raise o.fail("thickness", f"= {tube} must be smaller than the radius {ring}")
    out.add("hoops", [[*c, math.radians(o.angle("yaw_deg", 0.0)), ring, tube]], label)
    out.gates.append(tuple(float(x) for x in c))


def _map(o: TableReader, d: int, out: _Collected, label: str) -> None:
    file = o.get("file")
    if not isinstance(file, str) or not file:
        raise o.fail("file", "expected the map file's path (relative to the mission file)")
    # relative to the mission file (a dict without a source: to the working directory)
    base = Path.cwd() if o.source == "<dict>" else Path(o.source).parent
    if not Path(file).is_absolute() and ".." in Path(file).parts:
        raise o.fail(
            "file",
            f"= {file!r}: keep map files beside or below the mission file (run folders copy them with it), "
            "or give an absolute path",
        )
    resolution = o.number("resolution", 0.1, positive=True)
    if not 0.005 <= resolution <= 10:
        raise o.fail("resolution", f"= {resolution} m is not a voxel size (expected 0.005 to 10)")
    inflate = o.number("inflate", 0.0, nonneg=True)
    offset = o.array("offset", f"{d} numbers", default=[0.0] * d, ndim=1)
    if offset.shape != (d,):
        raise o.fail("offset", f"expected {d} numbers")
    z_range = o.array("z_range", "[z_min, z_max]", ndim=1)
    if z_range is not None and (z_range.shape != (2,) or z_range[1] <= z_range[0]):
        raise o.fail("z_range", "expected [z_min, z_max] with z_max > z_min")
    covers = o.array("extent", f"[[{d} numbers], [{d} numbers]]")
    if covers is not None and (covers.shape != (2, d) or np.any(covers[1] <= covers[0])):
        raise o.fail("extent", f"expected [[lowest corner], [highest corner]] of {d} numbers each, highest > lowest")
    where = f"{o.source}: {o.key('file')}"
    size_key = f"{o.source}: {o.key('resolution')}"
    if covers is not None and np.all((out.waypoints >= covers[0]) & (out.waypoints <= covers[1])):
        check_size(*out.grid_box, resolution, size_key)  # known before reading: refuse before any work
    if file not in out.files:
        out.files[file] = _file_bytes(base / file, where)
    data = read_map(out.files[file], str(base / file), where, d)
    points, triangles, solid = place(data, d, offset, o.angle("yaw_deg", 0.0), z_range, where)
    if np.abs(points).max() > MAX_COORDINATE:
        raise o.fail("file", f"= {file!r}: a point reaches beyond {MAX_COORDINATE:g} m (wrong units?)")
    name = f"{label[:-1]} {Path(file).name})"
    out.size_keys.append(size_key)
    out.maps.append(
        obstacle_map(
            name,
            file,
            data.kind,
            points,
            data.slack,
            resolution,
            inflate,
            covers,
            triangles,
            solid=solid,
            exact_within=out.exact_within,
        )
    )


def _file_bytes(path: Path, label: str) -> bytes:
    """A map file's bytes, read once (the mission keeps them: a run folder writes what was read)."""
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise MissionError(
            f"{label}: {path.name}: unknown map format {suffix!r} (expected one of {', '.join(SUFFIXES)})"
        )
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        reason = "does not exist" if isinstance(exc, FileNotFoundError) else f"cannot be read ({exc.strerror})"
        raise MissionError(f"{label}: {path} {reason}") from None
    if stat.S_ISDIR(mode):
        raise MissionError(f"{label}: {path} is a directory, not a map file")
    if not stat.S_ISREG(mode):
        raise MissionError(f"{label}: {path} is not a regular file (a pipe or device cannot be a map)")
    try:
        return path.read_bytes()
    except OSError as exc:
        raise MissionError(f"{label}: {path} cannot be read ({exc.strerror})") from None


#: ``[[obstacles]] type = ...``: the reader of each kind and the keys it reads (a key of another
#: kind is an error: a map with a ``radius`` would otherwise be read without it, in silence).
KINDS = {
    "sphere": (_sphere, {"center", "radius"}),
    "cylinder": (_cylinder, {"center", "radius", "z_min", "z_max"}),
    "box": (_box, {"center", "size", "yaw_deg"}),
    "gate": (_gate, {"center", "width", "wall", "thickness", "yaw_deg", "height"}),
    "hoop": (_hoop, {"center", "radius", "thickness", "yaw_deg"}),
    "map": (_map, {"file", "resolution", "inflate", "offset", "yaw_deg", "z_range", "extent"}),
}


def _forest(fo: TableReader, waypoints: np.ndarray, out: _Collected) -> None:
    region = fo.array("region", "[[xmin, ymin], [xmax, ymax]]")
    if region is None or region.shape != (2, 2) or np.any(region[1] <= region[0]):
        raise fo.fail("region", "expected [[xmin, ymin], [xmax, ymax]] with max > min")
    if np.abs(region).max() > MAX_COORDINATE:
        raise fo.fail("region", f"= {region.tolist()} reaches beyond {MAX_COORDINATE:g} m")
    rad = fo.array("radius", "[rmin, rmax]", default=default("forest", "radius"), ndim=1)
    if rad.shape != (2,) or not 0 < rad[0] <= rad[1]:
        raise fo.fail("radius", f"= {rad.tolist()}: expected [rmin, rmax] with 0 < rmin <= rmax")
    count = fo.number("count", integer=True, positive=True)
    # trees need their own disc plus the gap: more than the region can hold is refused, not searched for
    gap = fo.number("min_gap", default("forest", "min_gap"), nonneg=True)
    area = float(np.prod(region[1] - region[0]))
    room = area / (math.pi * (rad[0] + gap / 2) ** 2) + 1  # float: a huge region is not an overflow
    if count > room:
        raise fo.fail(
            "count",
            f"= {count} trees of radius >= {rad[0]} m with min_gap {gap} m cannot fit in the "
            f"{area:.1f} m^2 region (at most about {room:.0f})",
        )
    corridor = fo.number("corridor", default("forest", "corridor"), nonneg=True)
    keep = waypoints
    if corridor > 0:  # keep trees off the route itself: sample its legs every 0.25 m
        keep = np.concatenate(
            [
                np.linspace(a, b, max(2, int(np.linalg.norm(b - a) / 0.25)))
                for a, b in zip(waypoints[:-1], waypoints[1:])
            ]
        )
    seed = fo.number("seed", default("forest", "seed"), integer=True, nonneg=True)
    clear_radius = fo.number("clear_radius", default("forest", "clear_radius"), nonneg=True)
    clear = clear_radius if corridor == 0 else corridor
    try:
        trees = random_forest(seed, count, region, tuple(rad), gap, keep, clear)
    except MissionError as exc:
        raise fo.fail("count", str(exc).removeprefix("forest: ")) from None
    fo.check_unknown(keys("forest"))
    out.rows["cylinders"].extend(trees.tolist())
    out.names["cylinders"].extend(f"forest tree {k}" for k in range(len(trees)))


def _bounds(rd: TableReader) -> np.ndarray:
    b = rd.table("bounds")
    floor = -np.inf if b.data.get("floor") is None else b.number("floor")
    ceiling = np.inf if b.data.get("ceiling") is None else b.number("ceiling")
    b.check_unknown(keys("bounds"))
    if floor >= ceiling:
        raise b.fail("ceiling", f"= {ceiling} must be above the floor {floor}")
    return np.array([floor, ceiling])


def _coverage(rd: TableReader, maps: list[ObstacleMap], waypoints: np.ndarray, pad: float) -> None:
    """Every waypoint lies within the maps' extent grown by the formation's reach (``pad``): a
    route beyond what was scanned would be planned against nothing."""
    lo = np.min([m.extent[0] for m in maps], axis=0) - pad
    hi = np.max([m.extent[1] for m in maps], axis=0) + pad
    outside = np.any((waypoints < lo) | (waypoints > hi), axis=1)
    if outside.any():
        k = int(np.argmax(outside))
        raise rd.fail(
            "route.waypoints",
            f"waypoint {k} at {waypoints[k].tolist()} lies outside the maps' extent {np.round(lo + pad, 3).tolist()} "
            f"to {np.round(hi - pad, 3).tolist()} (grown by the formation's reach, {pad:.2f} m): "
            "the scan does not cover the route (give the region it covers as extent, if it does)",
        )


def _read_one(o: TableReader, d: int, out: _Collected, label: str) -> str:
    """One obstacle table into ``out``; returns its report name."""
    kind = o.get("type")
    if kind not in KINDS:
        raise o.fail("type", f"= {kind!r}: expected one of {', '.join(KINDS)}")
    read, keys = KINDS[kind]
    o.check_unknown({"type", *keys})  # before reading: a stray key is named, not misread
    name = f"{label} ({kind})"
    read(o, d, out, name)
    return name


def _built(rd: TableReader, out: _Collected, d: int, waypoints: np.ndarray, pad: float, cap: float, grid=None):
    """The environment of everything ``out`` holds so far, its report names, gates and maps;
    ``grid`` (the previous stage's grid fields) is reused when no map was added since."""
    widths = {"spheres": d + 1, "cylinders": 5, "boxes": 2 * d + 1, "hoops": d + 3}
    arrays = {k: np.asarray(out.rows[k], dtype=np.float64).reshape(-1, w) for k, w in widths.items()}
    env = dataclasses.replace(Environment.empty(d), **arrays, bounds=_bounds(rd))
    if out.maps:
        if grid is None:
            _coverage(rd, out.maps, waypoints, pad)
            finest = min(range(len(out.maps)), key=lambda i: out.maps[i].resolution)
            check_size(*out.grid_box, out.maps[finest].resolution, out.size_keys[finest])
            g, origin, step = distance_grid(out.maps, *out.grid_box, cap)
            grid = {"grid": g, "grid_origin": origin, "grid_step": np.asarray(step)}
        env = dataclasses.replace(env, **grid)
    names = tuple(name for kind in widths for name in out.names[kind]) + tuple(m.name for m in out.maps)
    return env, names, tuple(out.gates), tuple(out.maps), grid


def read_obstacles(rd: TableReader, d: int, waypoints: np.ndarray, pad: float, cap: float, hidden=()) -> tuple:
    """The environment known at the start, one name per obstacle in Environment order then one per
    map (for violation reports), the centres of the gates and hoops, the maps, each map file's
    bytes as read (by its name in the mission file), and the obstacle events' stages: for each
    ``(time, reader, label, index)`` of ``hidden`` (in time order) a :class:`Revealed` of
    everything known from then on, with the names the events' obstacles got (by event index).
    The maps' distance grid spans the route's box grown by ``pad`` (m, the formation's reach) and
    saturates at ``cap`` (m)."""
    out = _Collected(exact_within=cap, waypoints=waypoints, pad=pad)
    for i, o in enumerate(rd.tables("obstacles", "[[obstacles]]")):
        _read_one(o, d, out, f"obstacles[{i}]")
    if rd.get("forest") is not None:
        _forest(rd.table("forest"), waypoints, out)
    env, names, gates, maps, grid = _built(rd, out, d, waypoints, pad, cap)
    stages, found = [], {}
    for time, o, label, index in sorted(hidden, key=lambda h: h[0]):
        maps_before = len(out.maps)
        found[index] = _read_one(o, d, out, label.strip())
        stage = _built(rd, out, d, waypoints, pad, cap, grid if len(out.maps) == maps_before else None)
        grid = stage[4]
        stages.append(Revealed(time, *stage[:4]))
    return env, names, gates, maps, MappingProxyType(out.files), tuple(stages), found
