"""Distances from points to a triangle mesh: the hard clearance of a mesh map, exact and fast.

A mesh's triangles are split (exactly: midpoint subdivision changes no point of the surface) at
two levels. The *fine* split (edges up to twice the map's resolution) keeps only its centroids: a
point's distance to the nearest one is an upper bound of its distance to the surface (a centroid
lies on it) and, less ``fine_reach`` (the largest centroid-to-corner distance), a lower bound:
what the distance grid reads. The *coarse* split (edges up to half the exact range) is searched
exactly: the nearest centroid's triangle gives an upper bound U, and every triangle whose
centroid lies within U + ``reach`` is measured (no other can be closer), from the k nearest
centroids or, where they do not reach that far, a ball query. Exact below ``exact_below``; above
it the fine lower bound, within a resolution of the truth.

A closed (watertight) mesh is a solid: a point inside it has a negative distance, found by the
parity of a ray's crossings (points outside the mesh's bounding box are outside).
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


def split_edges(vertices: np.ndarray, faces: np.ndarray, resolution: float, exact_within: float) -> tuple[float, float]:
    """The coarse and fine edge lengths a mesh is split to (see the module doc): half the exact
    range and twice the resolution, each longer where the split would pass :data:`MAX_TRIANGLES` (each
    halving of the edges quarters a triangle's area)."""
    tri = vertices[faces]
    area = float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum() / 2)
    # a split triangle of longest edge h has area at least about h^2 / 16 (halving keeps the shape)
    least = 4.0 * math.sqrt(area / max(MAX_TRIANGLES - len(faces), 1))
    # twice the resolution: centroids about a resolution apart (denser ones only slow the grid's
    # queries, by 10x for 4x the points on a warehouse's planar walls, measured)
    fine = max(2 * resolution, least)
    return max(exact_within / 2, fine), fine


#: Nearest centroids measured per point before a ball query is needed.
_K = 16
#: m: the fine centroids' deterministic jitter (see TriangleSet.create).
_JITTER = 1e-6


@dataclasses.dataclass(frozen=True, eq=False)
class TriangleSet:
    """A mesh as split triangles, with KD-trees of their centroids (see the module doc)."""

    triangles: np.ndarray  # (F, 3, 3) coarse split triangles in the mission frame (z = 0 in 2D)
    reach: float  # m: the largest centroid-to-corner distance of a coarse triangle
    solid: bool  # watertight: points inside have negative distance
    tree: cKDTree = dataclasses.field(repr=False)  # coarse centroids
    fine_tree: cKDTree = dataclasses.field(repr=False)  # fine centroids
    fine_reach: float = 0.0
    ray_tree: cKDTree | None = dataclasses.field(default=None, repr=False)  # coarse centroids along the ray
    ray_reach: float = 0.0
    box: np.ndarray | None = None  # (2, 3): the mesh's bounding box

    @staticmethod
    def create(vertices: np.ndarray, faces: np.ndarray, coarse: float, fine: float, *, solid: bool) -> TriangleSet:
        """The split triangles of a mesh of ``vertices`` (V, 3) and ``faces`` (F, 3), split to
        edges of at most ``coarse`` and ``fine`` m."""
        vertices, faces = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
        tri = _subdivide(vertices, faces, coarse)
        centroids = tri.mean(axis=1)
        reach = float(np.linalg.norm(tri - centroids[:, None], axis=2).max())
        small = _subdivide(vertices, faces, fine) if fine < coarse else tri
        fine_centroids = small.mean(axis=1)
        fine_reach = float(np.linalg.norm(small - fine_centroids[:, None], axis=2).max())
        # centroids on planar faces share coordinates, which slows a sliding-midpoint KD-tree
        # 8x (measured); moved by at most _JITTER per axis, the bounds widen by sqrt(3) of it
        fine_centroids += np.random.default_rng(0).uniform(-_JITTER, _JITTER, fine_centroids.shape)
        fine_reach += math.sqrt(3) * _JITTER
        kd = lambda x: cKDTree(x, balanced_tree=False, compact_nodes=False)  # noqa: E731
        ray_tree, ray_reach = None, 0.0
        if solid:
            flat = _project(tri)
            ray_tree = kd(flat.mean(axis=1))
            ray_reach = float(np.linalg.norm(flat - flat.mean(axis=1)[:, None], axis=2).max())
        box = np.stack([vertices.min(axis=0), vertices.max(axis=0)])
        return TriangleSet(tri, reach, solid, kd(centroids), kd(fine_centroids), fine_reach, ray_tree, ray_reach, box)

    def bounds(self, p: np.ndarray, cap: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (K,) of the distance from points p (K, 3) to the surface
        (unsigned); beyond ``cap`` both read infinite (a KD-tree search that may stop there is
        many times faster far from a dense surface)."""
        lower, upper = np.full(len(p), np.inf), np.full(len(p), np.inf)
        k = np.arange(len(p))
        if np.isfinite(cap):  # the few coarse centroids first: a point beyond cap + reach of them is beyond cap
            k = np.flatnonzero(np.isfinite(self.tree.query(p, distance_upper_bound=cap + self.reach, workers=-1)[0]))
        near = self.fine_tree.query(p[k], distance_upper_bound=cap + self.fine_reach, workers=-1)[0]
        lower[k], upper[k] = np.maximum(near - self.fine_reach, 0.0), near + math.sqrt(3) * _JITTER
        return lower, upper

    def distance(self, p: np.ndarray, exact_below: float, cap: float = np.inf) -> np.ndarray:
        """Distance (K,) from points p (K, 3) to the surface, negative inside a solid: exact where
        its lower bound is below ``exact_below`` (m), else a bound that never reads above it
        (infinite beyond ``cap``)."""
        inside = self._inside(p) if self.solid else np.zeros(len(p), dtype=bool)
        lower, upper = self.bounds(p, cap)
        deep = np.flatnonzero(inside & np.isinf(upper))
        if len(deep):  # inside, farther than cap from the surface: its depth needs a finite bound
            upper[deep] = self.bounds(p[deep])[1]
        out = np.where(inside, -upper, lower)  # inside: minus an upper bound of the depth
        todo = np.flatnonzero(lower < exact_below)
        for s in range(0, len(todo), _BLOCK):
            k = todo[s : s + _BLOCK]
            exact = self._exact(p[k])
            out[k] = np.where(inside[k], -exact, exact)
        return out

    def _exact(self, p: np.ndarray) -> np.ndarray:
        """The exact distance of each point to the coarse triangles (see the module doc)."""
        k = min(_K, len(self.triangles))
        near, idx = self.tree.query(p, k=k, workers=-1)
        near, idx = near.reshape(len(p), k), idx.reshape(len(p), k)
        best = point_triangle_distance(p, self.triangles[idx[:, 0]])  # U: an upper bound
        limit = best + self.reach
        d = point_triangle_distance(np.repeat(p, k, axis=0), self.triangles[idx.reshape(-1)]).reshape(len(p), k)
        best = np.minimum(best, np.where(near <= limit[:, None], d, np.inf).min(axis=1))
        # where the k-th centroid is still within reach of a closer triangle, look farther
        more = np.flatnonzero(near[:, -1] <= limit) if k < len(self.triangles) else np.zeros(0, int)
        if len(more):
            best[more] = self._nearest(p[more], best[more])
        return best

    def _nearest(self, p: np.ndarray, bound: np.ndarray) -> np.ndarray:
        """The exact distance of each point, given an upper bound, by a ball query of centroids."""
        lists = self.tree.query_ball_point(p, bound + self.reach + 1e-12, workers=-1)
        counts = np.fromiter((len(c) for c in lists), np.int64, len(lists))
        owner = np.repeat(np.arange(len(p)), counts)
        cand = np.fromiter((j for c in lists for j in c), np.int64, int(counts.sum()))
        best = bound.copy()
        np.minimum.at(best, owner, point_triangle_distance(p[owner], self.triangles[cand]))
        return best

    def _inside(self, p: np.ndarray) -> np.ndarray:
        """Whether each point lies inside the solid: an odd number of crossings of a ray from it."""
        inside = np.zeros(len(p), dtype=bool)
        boxed = np.flatnonzero(np.all((p >= self.box[0]) & (p <= self.box[1]), axis=1))
        q = _project(p[boxed][:, None])[:, 0]
        for s in range(0, len(boxed), _BLOCK):
            lists = self.ray_tree.query_ball_point(q[s : s + _BLOCK], self.ray_reach + 1e-12, workers=-1)
            counts = np.fromiter((len(c) for c in lists), np.int64, len(lists))
            owner = np.repeat(np.arange(len(lists)), counts)
            cand = np.fromiter((j for c in lists for j in c), np.int64, int(counts.sum()))
            hits = _crosses(p[boxed[s + owner]], self.triangles[cand])
            inside[boxed[s : s + len(lists)]] = np.bincount(owner[hits], minlength=len(lists)) % 2 == 1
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
