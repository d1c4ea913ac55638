"""The distance grid of a mission's maps: built once on the host, read by trilinear interpolation
in the jitted rollout.

The grid's nodes hold each map's hard distance (:meth:`ObstacleMap.capped_distance
<rhf_opt.mission.ObstacleMap.capped_distance>`: to the nearest point less the slack, or to a mesh's
triangles; capped at ``cap``) less inflate, negative at nodes inside occupied space (the Euclidean
distance transform of the occupied cells, ``sampling = resolution``), and less half a cell's
diagonal: trilinear interpolation of a 1-Lipschitz distance reads at most that much above it, so
the interpolated grid never reads a point as farther from the map than it is.
"""

from __future__ import annotations

import math

import numpy as np
from jax.scipy.ndimage import map_coordinates
from scipy.ndimage import distance_transform_edt

from ..errors import MissionError

#: The largest grid built (bytes of float64 nodes).
MAX_GRID_BYTES = 1 << 30


def grid_shape(lo, hi, resolution: float) -> tuple[int, ...]:
    """Nodes per axis of a grid of spacing ``resolution`` over the box [lo, hi] (at least 2)."""
    return tuple(int(max(2, math.ceil((h - lo_) / resolution) + 1)) for lo_, h in zip(lo, hi))


def check_size(lo, hi, resolution: float, label: str) -> tuple[int, ...]:
    """The grid's shape, or a one-line error when it would pass :data:`MAX_GRID_BYTES`."""
    shape = grid_shape(lo, hi, resolution)
    size = 8 * math.prod(shape)
    if size > MAX_GRID_BYTES:
        fits = resolution * (size / MAX_GRID_BYTES) ** (1 / len(shape)) * 1.01
        raise MissionError(
            f"{label}: resolution = {resolution} m over the route's box {np.round(lo, 2).tolist()} to "
            f"{np.round(hi, 2).tolist()} is a {'x'.join(map(str, shape))} grid of {size / 2**30:.1f} GB, "
            f"more than 1 GB; resolution = {fits:.3g} m would fit"
        )
    return shape


def distance_grid(maps: list, lo, hi, cap: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The grid (G_1, ..., G_d), its origin (d,) and spacing of ``maps`` over the box [lo, hi]
    (see the module doc), at the finest of their resolutions."""
    step = min(m.resolution for m in maps)
    lo = np.asarray(lo, dtype=np.float64)
    shape = grid_shape(lo, hi, step)
    d = len(shape)
    axes = [lo[a] + step * np.arange(shape[a]) for a in range(d)]
    grid = np.full(shape, np.inf)
    occupied = np.zeros(shape, dtype=bool)
    for m in maps:
        # one slab of nodes per query bounds the working memory (coordinates, distances, indices)
        rest = np.stack(np.meshgrid(*axes[1:], indexing="ij"), -1).reshape(-1, d - 1)
        for i, x in enumerate(axes[0]):
            nodes = np.concatenate([np.full((len(rest), 1), x), rest], axis=1)
            grid[i] = np.minimum(grid[i], m.capped_distance(nodes, cap).reshape(shape[1:]))
        cell = np.rint((m.points - lo) / step).astype(np.int64)
        inside = np.all((cell >= 0) & (cell < shape), axis=1)
        occupied[tuple(cell[inside].T)] = True
    depth = distance_transform_edt(occupied, sampling=step) if occupied.any() else 0.0
    grid = np.where(occupied, np.minimum(grid, -depth), np.minimum(grid, cap))
    return grid - step * math.sqrt(d) / 2, lo, step


def grid_distance(grid, origin, step, p):
    """The grid's distance (...,) at points p (..., d), trilinear between nodes; a point outside
    the grid reads the nearest node on its boundary."""
    u = (p - origin) / step
    coords = [u[..., a] for a in range(p.shape[-1])]
    flat = [c.reshape(-1) for c in coords]
    return map_coordinates(grid, flat, order=1, mode="nearest").reshape(p.shape[:-1])


def empty_grid(d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grid of a mission without maps: no nodes (the distance functions skip it by shape)."""
    return np.zeros((0,) * d), np.zeros(d), np.ones(())
