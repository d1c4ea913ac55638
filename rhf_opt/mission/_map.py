"""Obstacles from map files: point clouds, meshes and occupancy grids, read into points.

Every format becomes a set of surface points in the mission frame plus ``slack``: how much closer
than its nearest point the real obstacle may be. A point cloud is its own data (slack 0: clear
means clear of every measured point); a mesh is sampled on its surface ``resolution / 4`` apart
(slack: that spacing, a bound on how far a surface point lies from its nearest sample); an
occupancy grid is the centres of its occupied cells (slack: half a cell's diagonal). The hard
clearance (:meth:`ObstacleMap.distance`) is the distance to the nearest point (a KD-tree) less the
slack and ``inflate``, so a plan reported feasible keeps its margin to the data, not to voxels.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..errors import MissionError

#: File suffixes read as point clouds (rows of coordinates) or by trimesh (points or surfaces).
TABLE_SUFFIXES = (".xyz", ".csv", ".npy")
TRIMESH_SUFFIXES = (".ply", ".obj", ".stl")
SUFFIXES = (*TABLE_SUFFIXES, *TRIMESH_SUFFIXES, ".pcd", ".npz")
#: The most points a map may hold (a 1 GB-class scan; more is a sign of the wrong units or file).
MAX_POINTS = 20_000_000


@dataclasses.dataclass(frozen=True, eq=False)
class ObstacleMap:
    """One ``[[obstacles]] type = "map"`` entry, placed in the mission frame."""

    name: str  # for reports, e.g. "obstacles[0] (map forest_scan.ply)"
    file: str  # as the mission file gives it (relative to the mission file, or absolute)
    kind: str  # "points", "mesh" or "occupancy"
    points: np.ndarray  # (N, d) surface points in the mission frame
    slack: float  # m: how much closer than its nearest point the obstacle may be (see the module doc)
    resolution: float  # m: the distance grid's spacing
    inflate: float  # m: grown by this much (in the grid and in the hard check)
    covers: np.ndarray | None  # (2, d): the region the scan covers, free space included, if given
    tree: cKDTree = dataclasses.field(repr=False)

    @property
    def extent(self) -> np.ndarray:
        """(2, d): the region the map covers: ``extent`` as the mission gives it, or else the
        lowest and highest corner of the points' bounding box."""
        if self.covers is not None:
            return self.covers
        return np.stack([self.points.min(axis=0), self.points.max(axis=0)])

    def distance(self, p) -> np.ndarray:
        """Distance (...,) from points p (..., d) to the obstacle: to the nearest map point, less
        the slack and ``inflate`` (negative inside the inflated surface)."""
        p = np.asarray(p, dtype=np.float64)
        dist, _ = self.tree.query(p.reshape(-1, p.shape[-1]), workers=-1)
        return dist.reshape(p.shape[:-1]) - self.slack - self.inflate


def _fail(label: str, message: str) -> MissionError:
    return MissionError(f"{label}: {message}")


def _table(path: Path, label: str) -> np.ndarray:
    if path.suffix == ".npy":
        try:
            return np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise _fail(label, f"cannot read {path} as a NumPy array ({exc})") from None
    try:  # one header line of names is allowed (skip it when the first row is not numbers)
        first = path.read_text(encoding="utf-8").lstrip().split("\n", 1)[0]
        delimiter = "," if "," in first else None
        header = any(c.isalpha() and c not in "eE" for c in first)
        return np.loadtxt(path, delimiter=delimiter, comments="#", skiprows=int(header), ndmin=2)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise _fail(label, f"cannot read {path} as rows of coordinates ({exc})") from None


def _trimesh(path: Path, label: str, resolution: float) -> tuple[np.ndarray, str, float]:
    import trimesh  # only when a mesh or PLY file is read

    try:
        geometry = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many kinds on a damaged file
        raise _fail(label, f"cannot read {path} ({type(exc).__name__}: {exc})") from None
    if isinstance(geometry, trimesh.Scene):
        geometry = geometry.to_geometry() if geometry.geometry else None
    if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces):
        spacing = resolution / 4
        count = int(min(MAX_POINTS, max(1, math.ceil(geometry.area / spacing**2))))
        points, _ = trimesh.sample.sample_surface_even(geometry, count, radius=spacing, seed=0)
        return np.concatenate([points, geometry.vertices]), "mesh", spacing
    vertices = getattr(geometry, "vertices", None)
    if vertices is None:
        raise _fail(label, f"{path} holds no points or faces")
    return np.asarray(vertices), "points", 0.0


def _pcd(path: Path, label: str) -> np.ndarray:
    try:
        from pypcd4 import PointCloud
    except ImportError:
        raise _fail(label, "reading .pcd files needs pypcd4: pip install -e '.[maps]'") from None
    try:
        cloud = PointCloud.from_path(path)
        fields = [f for f in ("x", "y", "z") if f in cloud.fields]
        return cloud.numpy(fields)
    except Exception as exc:  # pypcd4 raises many kinds on a damaged file
        raise _fail(label, f"cannot read {path} as a PCD file ({type(exc).__name__}: {exc})") from None


def _occupancy(path: Path, label: str) -> tuple[np.ndarray, float]:
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("occupancy", "origin", "resolution") if k not in data]
            if missing:
                raise _fail(
                    label, f"{path} lacks {', '.join(missing)} (an occupancy grid has occupancy, origin, resolution)"
                )
            occ, origin, res = np.asarray(data["occupancy"]), np.asarray(data["origin"], float), data["resolution"]
    except (OSError, ValueError) as exc:
        raise _fail(label, f"cannot read {path} as an occupancy grid ({exc})") from None
    res = float(np.asarray(res).reshape(-1)[0]) if np.size(res) else float("nan")
    if occ.ndim not in (2, 3) or origin.shape != (occ.ndim,) or not res > 0:
        raise _fail(
            label,
            f"{path}: occupancy must be a 2D or 3D array with origin of as many numbers and a positive "
            f"resolution (got occupancy {occ.shape}, origin {origin.shape}, resolution {res})",
        )
    cells = np.argwhere(occ.astype(bool))
    return origin + (cells + 0.5) * res, res * math.sqrt(occ.ndim) / 2


def read_points(path: Path, label: str, resolution: float) -> tuple[np.ndarray, str, float]:
    """The points (N, 2 or 3) of a map file, its kind and its slack (see the module doc)."""
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise _fail(label, f"{path.name}: unknown map format {suffix!r} (expected one of {', '.join(SUFFIXES)})")
    if not path.is_file():
        raise _fail(label, f"{path} does not exist")
    if suffix in TABLE_SUFFIXES:
        points, kind, slack = _table(path, label), "points", 0.0
    elif suffix == ".pcd":
        points, kind, slack = _pcd(path, label), "points", 0.0
    elif suffix == ".npz":
        points, slack = _occupancy(path, label)
        kind = "occupancy"
    else:
        points, kind, slack = _trimesh(path, label, resolution)
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise _fail(label, f"{path.name}: expected rows of 2 or 3 coordinates, got shape {points.shape}")
    if len(points) == 0:
        raise _fail(label, f"{path.name} holds no points")
    if len(points) > MAX_POINTS:
        raise _fail(label, f"{path.name} holds {len(points)} points, more than {MAX_POINTS}")
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        raise _fail(label, f"{path.name}: point {k} is {points[k].tolist()} (not finite); {int(bad.sum())} such")
    return points, kind, slack


def place(points: np.ndarray, d: int, offset, yaw_deg: float, z_range, label: str) -> np.ndarray:
    """The map's points in the mission frame: turned by ``yaw_deg`` about the vertical, moved by
    ``offset``, cropped to ``z_range`` (3D points) and, in a 2D mission, flattened."""
    if d == 3 and points.shape[1] == 2:
        raise _fail(label, "a 3D mission needs 3D map points (got 2 coordinates per point)")
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    xy = points[:, :2] @ np.array([[c, s], [-s, c]])
    out = np.concatenate([xy, points[:, 2:]], axis=1)
    if z_range is not None and out.shape[1] == 3:
        out = out[(out[:, 2] >= z_range[0]) & (out[:, 2] <= z_range[1])]
        if len(out) == 0:
            raise _fail(label, f"no point lies within z_range = {list(z_range)}")
    out = out[:, :d] + np.asarray(offset, dtype=np.float64)
    return np.ascontiguousarray(out)


def obstacle_map(name, file, kind, points, slack, resolution, inflate, covers=None) -> ObstacleMap:
    """An :class:`ObstacleMap` with its KD-tree built."""
    # sliding-midpoint splits: a scan's points cluster on surfaces, where median splits make
    # nearest-neighbour queries several times slower (measured: 0.9 s against 6.1 s for 1e5
    # queries into 1e6 trunk-surface points)
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    return ObstacleMap(name, file, kind, points, slack, resolution, inflate, covers, tree)


def exact_distances(mission, p) -> np.ndarray:
    """Signed distances (..., O + M + 2) from points p (..., d) to each analytic obstacle, each map
    (exactly, to its points: :meth:`ObstacleMap.distance`), the floor and the ceiling, in the order
    of ``mission.obstacle_names`` then floor and ceiling."""
    from ._environment import obstacle_distances

    p = np.asarray(p, dtype=np.float64)
    analytic = np.asarray(obstacle_distances(mission.environment, p))
    o = mission.environment.n_obstacles
    maps = [m.distance(p)[..., None] for m in mission.maps]
    return np.concatenate([analytic[..., :o], *maps, analytic[..., o:]], axis=-1)
