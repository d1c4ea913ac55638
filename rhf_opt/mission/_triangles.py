"""Exact distances from points to a triangle mesh: the hard clearance of a mesh map.

A mesh's triangles are split (exactly: midpoint subdivision changes no point of the surface) until
no edge is longer than ``edge``, so every triangle lies within ``reach`` (its largest centroid to
vertex distance) of its centroid. A point's distance to the surface is then bounded below by its
distance to the nearest centroid less ``reach``; where that bound is below ``exact_below`` the
distance is computed exactly, as the smallest point-triangle distance over every triangle whose
centroid lies within the nearest centroid's triangle distance plus ``reach`` (no other triangle
can be closer). Above ``exact_below`` the lower bound is returned: a clearance there is reported
at most ``2 * reach`` short, never long.

A closed (watertight) mesh is a solid: a point inside it has a negative distance (minus its
distance to the surface), found by the parity of a ray's crossings.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.spatial import cKDTree

#: The most triangles a mesh is split into (about 0.3 GB of float64 corners); a finer split
#: makes the exact search cheaper, not more exact, so the edge length grows to stay below it.
MAX_TRIANGLES = 4_000_000
#: Points per block of the exact search (bounds the candidate lists' memory).
_BLOCK = 4096
# a ray direction no axis-aligned mesh has an edge or face along (parity counts are then generic)
_RAY = np.array([0.2113248654, 0.1547005384, 0.9652036081])
_RAY /= np.linalg.norm(_RAY)


def point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance (K,) from points p (K, 3) to the filled triangles tri (K, 3, 3),
    degenerate triangles (segments, points) included."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]

    def segment(u, v):
        uv = v - u
        t = np.clip(np.einsum("kd,kd->k", p - u, uv) / np.maximum(np.einsum("kd,kd->k", uv, uv), 1e-300), 0.0, 1.0)
        return np.linalg.norm(p - (u + t[:, None] * uv), axis=1)

    edges = np.minimum(np.minimum(segment(a, b), segment(b, c)), segment(c, a))
    n = np.cross(b - a, c - a)
    nn = np.einsum("kd,kd->k", n, n)
    flat = nn > 1e-24 * np.maximum(np.einsum("kd,kd->k", b - a, b - a), 1e-300) ** 2
    # the foot of the perpendicular, in barycentric terms: inside iff every sub-area has n's sign
    ap, bp, cp = p - a, p - b, p - c
    inside = (
        flat
        & (np.einsum("kd,kd->k", np.cross(b - a, ap), n) >= 0)
        & (np.einsum("kd,kd->k", np.cross(c - b, bp), n) >= 0)
        & (np.einsum("kd,kd->k", np.cross(a - c, cp), n) >= 0)
    )
    plane = np.abs(np.einsum("kd,kd->k", ap, n)) / np.sqrt(np.where(flat, nn, 1.0))
    return np.where(inside, np.minimum(plane, edges), edges)


def _subdivide(vertices: np.ndarray, faces: np.ndarray, edge: float) -> np.ndarray:
    """Triangles (F', 3, 3) of the mesh split at edge midpoints until no edge exceeds ``edge``."""
    tri = vertices[faces]
    while True:
        lengths = np.linalg.norm(tri - np.roll(tri, -1, axis=1), axis=2).max(axis=1)
        long = lengths > edge
        if not long.any():
            return tri
        t = tri[long]
        m = (t + np.roll(t, -1, axis=1)) / 2  # midpoints of ab, bc, ca
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        ab, bc, ca = m[:, 0], m[:, 1], m[:, 2]
        split = np.concatenate(
            [np.stack(x, axis=1) for x in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))], axis=0
        )
        tri = np.concatenate([tri[~long], split], axis=0)


def split_edge(vertices: np.ndarray, faces: np.ndarray, resolution: float) -> float:
    """The edge length a mesh is split to: ``resolution``, or longer where that would pass
    :data:`MAX_TRIANGLES` (each split quarters a triangle's area)."""
    tri = vertices[faces]
    area = float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum() / 2)
    # a split triangle of longest edge h has area at least about h^2 / 16 (halving keeps the shape)
    budget = max(MAX_TRIANGLES - len(faces), 1)
    return max(resolution, 4.0 * math.sqrt(area / budget))


@dataclasses.dataclass(frozen=True, eq=False)
class TriangleSet:
    """A mesh as split triangles, with a KD-tree of their centroids (see the module doc)."""

    triangles: np.ndarray  # (F, 3, 3) split triangles in the mission frame (z = 0 in a 2D mission)
    reach: float  # m: the largest centroid-to-corner distance of any triangle
    solid: bool  # watertight: points inside have negative distance
    tree: cKDTree = dataclasses.field(repr=False)
    ray_tree: cKDTree | None = dataclasses.field(repr=False)  # centroids projected along the ray (solids)
    ray_reach: float = 0.0

    @staticmethod
    def create(vertices: np.ndarray, faces: np.ndarray, edge: float, solid: bool) -> TriangleSet:
        """The split triangles of a mesh of ``vertices`` (V, 3) and ``faces`` (F, 3)."""
        tri = _subdivide(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), edge)
        centroids = tri.mean(axis=1)
        reach = float(np.linalg.norm(tri - centroids[:, None], axis=2).max()) if len(tri) else 0.0
        tree = cKDTree(centroids, balanced_tree=False, compact_nodes=False)
        ray_tree, ray_reach = None, 0.0
        if solid:
            flat = _project(tri)
            ray_tree = cKDTree(flat.mean(axis=1), balanced_tree=False, compact_nodes=False)
            ray_reach = float(np.linalg.norm(flat - flat.mean(axis=1)[:, None], axis=2).max())
        return TriangleSet(tri, reach, solid, tree, ray_tree, ray_reach)

    def distance(self, p: np.ndarray, exact_below: float) -> np.ndarray:
        """Distance (K,) from points p (K, 3) to the surface: exact where it is below
        ``exact_below`` (m), a lower bound above; negative inside a solid."""
        near, idx = self.tree.query(p, workers=-1)
        out = near - self.reach
        # a point inside a solid is measured exactly: a lower bound of its distance to the surface,
        # negated, would read above its true (negative) distance
        inside = self._inside(p) if self.solid else np.zeros(len(p), dtype=bool)
        todo = np.flatnonzero((out < exact_below) | inside)
        for s in range(0, len(todo), _BLOCK):
            k = todo[s : s + _BLOCK]
            bound = point_triangle_distance(p[k], self.triangles[idx[k]])
            out[k] = self._nearest(p[k], bound)
        out[inside] = -out[inside]
        return out

    def _nearest(self, p: np.ndarray, bound: np.ndarray) -> np.ndarray:
        """The exact distance of each point, given an upper bound (the nearest centroid's triangle)."""
        lists = self.tree.query_ball_point(p, bound + self.reach + 1e-12, workers=-1)
        counts = np.fromiter((len(c) for c in lists), np.int64, len(lists))
        owner = np.repeat(np.arange(len(p)), counts)
        cand = np.fromiter((j for c in lists for j in c), np.int64, int(counts.sum()))
        d = point_triangle_distance(p[owner], self.triangles[cand])
        best = bound.copy()
        np.minimum.at(best, owner, d)
        return best

    def _inside(self, p: np.ndarray) -> np.ndarray:
        """Whether each point lies inside the solid: an odd number of crossings of a ray from it."""
        q = _project(p[:, None])[:, 0]
        inside = np.zeros(len(p), dtype=bool)
        for s in range(0, len(p), _BLOCK):
            lists = self.ray_tree.query_ball_point(q[s : s + _BLOCK], self.ray_reach + 1e-12, workers=-1)
            counts = np.fromiter((len(c) for c in lists), np.int64, len(lists))
            owner = np.repeat(np.arange(len(lists)), counts) + s
            cand = np.fromiter((j for c in lists for j in c), np.int64, int(counts.sum()))
            hits = _crosses(p[owner], self.triangles[cand])
            inside[s : s + len(lists)] = np.bincount(owner[hits] - s, minlength=len(lists)) % 2 == 1
        return inside


def _project(x: np.ndarray) -> np.ndarray:
    """(..., 3) points as (..., 2) coordinates in the plane across the ray."""
    u = np.cross(_RAY, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(_RAY, u)
    return np.stack([x @ u, x @ v], axis=-1)


def _crosses(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Whether the ray from each point p (K, 3) along :data:`_RAY` crosses its triangle (K, 3, 3)
    (Moller-Trumbore)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    h = np.cross(_RAY, e2)
    det = np.einsum("kd,kd->k", e1, h)
    ok = np.abs(det) > 1e-300
    inv = 1.0 / np.where(ok, det, 1.0)
    s = p - tri[:, 0]
    u = np.einsum("kd,kd->k", s, h) * inv
    qv = np.cross(s, e1)
    v = (qv @ _RAY) * inv
    t = np.einsum("kd,kd->k", e2, qv) * inv
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
