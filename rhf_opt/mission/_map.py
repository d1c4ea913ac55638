"""Obstacles from map files, placed in the mission frame: point clouds, meshes and occupancy grids.

A point cloud is its own data: clear means clear of every measured point (slack 0). A mesh is its
triangles: the hard clearance is the exact distance to them (:mod:`._triangles`; negative inside a
closed mesh). An occupancy grid is its occupied cells: the distance to the nearest cell centre
less half a cell's diagonal (``slack``), never more than the distance to the cell itself. The hard
clearance (:meth:`ObstacleMap.distance`) also subtracts ``inflate``, so a plan reported feasible
keeps its margin to the data, not to a voxel grid. Files are read from the mission snapshot's
bytes (:mod:`._map_files`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.spatial import cKDTree

from ..errors import MissionError
from ._map_files import MapData
from ._triangles import TriangleSet, split_edges


@dataclasses.dataclass(frozen=True, eq=False)
class ObstacleMap:
    """One ``[[obstacles]] type = "map"`` entry, placed in the mission frame."""

    name: str  # for reports, e.g. "obstacles[0] (map forest_scan.ply)"
    file: str  # as the mission file gives it (relative to the mission file, or absolute)
    kind: str  # "points", "mesh" or "occupancy"
    points: np.ndarray  # (N, d) surface points (a mesh: its corners and split triangles' centroids)
    slack: float  # m: how much closer than its nearest point the obstacle may be (0 for a mesh)
    resolution: float  # m: the distance grid's spacing
    inflate: float  # m: grown by this much (in the grid and in the hard check)
    covers: np.ndarray | None  # (2, d): the region the scan covers, free space included, if given
    tree: cKDTree = dataclasses.field(repr=False)
    surface: TriangleSet | None = dataclasses.field(default=None, repr=False)  # a mesh's triangles
    exact_within: float = 2.0  # m: a mesh's distances below this are exact, above it lower bounds

    @property
    def extent(self) -> np.ndarray:
        """(2, d): the region the map covers: ``extent`` as the mission gives it, or else the
        lowest and highest corner of the points' bounding box."""
        if self.covers is not None:
            return self.covers
        return np.stack([self.points.min(axis=0), self.points.max(axis=0)])

    def distance(self, p) -> np.ndarray:
        """Distance (...,) from points p (..., d) to the obstacle less ``inflate``, negative inside:
        never more than the true distance (see the module doc)."""
        return self.capped_distance(p, np.inf)

    def capped_distance(self, p, cap: float) -> np.ndarray:
        """:meth:`distance` (``cap`` infinite), or a cheaper lower bound of it for the distance
        grid: within ``cap`` of the map exact for clouds and grids, within a resolution of it for a
        mesh (its fine bound, see :mod:`._triangles`); beyond ``cap`` at least ``cap``."""
        p = np.asarray(p, dtype=np.float64)
        flat = p.reshape(-1, p.shape[-1])
        if self.surface is not None:
            q = flat if flat.shape[1] == 3 else np.column_stack([flat, np.zeros(len(flat))])
            # exact for the hard check; the grid (a finite cap) reads the fine bounds only
            exact = self.exact_within if np.isinf(cap) else -np.inf
            dist = self.surface.distance(q, exact, cap + self.inflate)
        else:
            bound = cap + self.slack + self.inflate if np.isfinite(cap) else np.inf
            dist = self.tree.query(flat, distance_upper_bound=bound, workers=-1)[0] - self.slack
        return dist.reshape(p.shape[:-1]) - self.inflate


def _fail(label: str, message: str) -> MissionError:
    return MissionError(f"{label}: {message}")


def place(
    data: MapData, d: int, offset, yaw_deg: float, z_range, label: str
) -> tuple[np.ndarray, np.ndarray | None, bool]:
    """The map in the mission frame: turned by ``yaw_deg`` about the vertical, cropped to
    ``z_range`` (in the map's frame), moved by ``offset`` and, in a 2D mission, flattened.

    Returns:
        The points (N, d); a mesh's triangles (F, 3, 3) (at z = 0 in a 2D mission; a triangle
        reaching into ``z_range`` is kept whole, which only makes clearances smaller) or None;
        whether the triangles close a solid (a watertight mesh, uncropped, in a 3D mission).
    """
    if d == 3 and data.points.shape[1] == 2:
        raise _fail(label, "a 3D mission needs 3D map points (got 2 coordinates per point)")
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    turn = np.array([[c, s], [-s, c]])
    shift = np.asarray(offset, dtype=np.float64)
    points = np.concatenate([data.points[:, :2] @ turn, data.points[:, 2:]], axis=1)
    zr = None if z_range is None else [float(v) for v in z_range]
    if data.faces is None:
        if zr is not None and points.shape[1] == 3:
            points = points[(points[:, 2] >= zr[0]) & (points[:, 2] <= zr[1])]
            if len(points) == 0:
                raise _fail(label, f"no point lies within z_range = {zr}")
        return np.ascontiguousarray(points[:, :d] + shift), None, False
    tri = points[data.faces]  # (F, 3, 3)
    if zr is not None:
        tri = tri[(tri[..., 2].max(axis=1) >= zr[0]) & (tri[..., 2].min(axis=1) <= zr[1])]
        if len(tri) == 0:
            raise _fail(label, f"no triangle reaches into z_range = {zr}")
    solid = d == 3 and data.watertight and len(tri) == len(data.faces)
    if d == 2:
        tri = np.concatenate([tri[..., :2] + shift, np.zeros((*tri.shape[:2], 1))], axis=-1)
    else:
        tri = tri + shift
    corners = np.unique(tri.reshape(-1, 3)[:, :d], axis=0)
    return np.ascontiguousarray(corners), np.ascontiguousarray(tri), solid


def obstacle_map(
    name, file, kind, points, slack, resolution, inflate, covers=None, triangles=None, *, solid=False, exact_within=2.0
) -> ObstacleMap:
    """An :class:`ObstacleMap` with its KD-tree (and a mesh's split triangles) built."""
    surface = None
    if triangles is not None:
        flat = triangles.reshape(-1, 3)
        faces = np.arange(len(flat)).reshape(-1, 3)
        surface = TriangleSet.create(flat, faces, *split_edges(flat, faces, resolution, exact_within), solid=solid)
        d = points.shape[1]
        points = np.ascontiguousarray(np.concatenate([points, surface.fine_tree.data[:, :d]]))
    # sliding-midpoint splits: a scan's points cluster on surfaces, where median splits make
    # nearest-neighbour queries several times slower (measured: 0.9 s against 6.1 s for 1e5
    # queries into 1e6 trunk-surface points)
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    return ObstacleMap(name, file, kind, points, slack, resolution, inflate, covers, tree, surface, exact_within)
