"""A mission's analytic obstacles sampled into a point cloud, as a lidar scan of them would be:
points on their surfaces about ``spacing`` apart, each moved by seeded Gaussian noise."""

from __future__ import annotations

import math

import numpy as np

from ..errors import MissionError
from ._map_files import MAX_POINTS
from ._mission import Mission


def _ring(radius: float, spacing: float) -> np.ndarray:
    k = max(8, math.ceil(2 * math.pi * radius / spacing))
    a = np.linspace(0, 2 * math.pi, k, endpoint=False)
    return np.stack([np.cos(a), np.sin(a)], -1)


def _span(lo: float, hi: float, spacing: float) -> np.ndarray:
    return np.linspace(lo, hi, max(2, math.ceil((hi - lo) / spacing) + 1))


def _sphere(row, d, spacing) -> np.ndarray:
    c, r = row[:d], row[d]
    if d == 2:
        return c + r * _ring(r, spacing)
    k = max(16, math.ceil(4 * math.pi * r**2 / spacing**2))
    i = np.arange(k) + 0.5  # a Fibonacci lattice: points about evenly spread on the sphere
    z = 1 - 2 * i / k
    a = math.pi * (1 + 5**0.5) * i
    rho = np.sqrt(1 - z**2)
    return c + r * np.stack([rho * np.cos(a), rho * np.sin(a), z], -1)


def _cylinder(row, d, spacing, z_lo, z_hi) -> np.ndarray:
    x, y, r, z0, z1 = row
    ring = np.array([x, y]) + r * _ring(r, spacing)
    if d == 2:
        return ring
    z0, z1 = max(z0, z_lo), min(z1, z_hi)
    side = [np.column_stack([ring, np.full(len(ring), z)]) for z in _span(z0, z1, spacing)]
    caps = []
    for z, cut in ((row[3], z0), (row[4], z1)):  # the end faces where the cylinder ends, not the cut
        if z == cut:
            for rr in _span(0, r, spacing)[:-1]:
                disc = np.array([x, y]) + rr * _ring(max(rr, spacing), spacing)
                caps.append(np.column_stack([disc, np.full(len(disc), z)]))
    return np.concatenate(side + caps)


def _box(row, d, spacing) -> np.ndarray:
    c, h, yaw = row[:d], row[d : 2 * d], row[2 * d]
    faces = []
    for axis in range(d):
        for sign in (-1, 1):
            grids = [_span(-h[a], h[a], spacing) if a != axis else np.array([sign * h[a]]) for a in range(d)]
            faces.append(np.stack(np.meshgrid(*grids, indexing="ij"), -1).reshape(-1, d))
    local = np.concatenate(faces)
    cs, sn = math.cos(yaw), math.sin(yaw)
    xy = local[:, :2] @ np.array([[cs, sn], [-sn, cs]])
    return c + np.concatenate([xy, local[:, 2:]], axis=1)


def _hoop(row, d, spacing) -> np.ndarray:
    c, yaw, ring, tube = row[:d], row[d], row[d + 1], row[d + 2]
    normal = np.array([math.cos(yaw), math.sin(yaw)])
    if d == 2:  # two posts
        side = np.array([-normal[1], normal[0]])
        return np.concatenate([c + s * ring * side + tube * _ring(tube, spacing) for s in (-1, 1)])
    side = np.array([-normal[1], normal[0], 0.0])
    n3, up = np.r_[normal, 0.0], np.array([0.0, 0.0, 1.0])
    around = _ring(ring, spacing)  # along the ring
    cross = _ring(tube, spacing)  # around the tube
    centre = around[:, :1] * side + around[:, 1:] * up
    radial = centre / ring
    pts = centre[:, None] + tube * (cross[None, :, :1] * radial[:, None] + cross[None, :, 1:] * n3)
    return c + pts.reshape(-1, 3)


def _surface(env, d: int, z_lo: float, z_hi: float) -> float:
    """The obstacles' surface measure (m in 2D, m^2 in 3D) as the scan samples it."""
    if d == 2:
        return float(
            sum(2 * math.pi * r[d] for r in env.spheres)
            + sum(2 * math.pi * r[2] for r in env.cylinders)
            + sum(4 * (r[d] + r[d + 1]) for r in env.boxes)
            + sum(4 * math.pi * r[d + 2] for r in env.hoops)
        )
    tall = [max(min(r[4], z_hi) - max(r[3], z_lo), 0.0) for r in env.cylinders]
    h = [r[d : 2 * d] for r in env.boxes]
    return float(
        sum(4 * math.pi * r[d] ** 2 for r in env.spheres)
        + sum(2 * math.pi * r[2] * (z + r[2]) for r, z in zip(env.cylinders, tall))
        + sum(8 * (a * b + b * c + a * c) for a, b, c in h)
        + sum(4 * math.pi**2 * r[d + 1] * r[d + 2] for r in env.hoops)
    )


def scan_points(mission: Mission, spacing: float = 0.05, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    """Points (N, d) on the surfaces of ``mission``'s analytic obstacles, about ``spacing`` apart,
    each moved by Gaussian noise of standard deviation ``noise`` (m), seeded. A 3D cylinder without
    an end is cut at the bounds, or 2 m beyond the route's heights where there are none."""
    if not (np.isfinite(spacing) and 0.001 <= spacing <= 10):
        raise MissionError(f"spacing = {spacing!r}: expected a point spacing from 0.001 to 10 m")
    if not (np.isfinite(noise) and 0 <= noise <= 1):
        raise MissionError(f"noise = {noise!r}: expected a standard deviation from 0 to 1 m")
    env, d = mission.environment, mission.d
    heights = mission.waypoints[:, -1]
    z_lo = env.bounds[0] if np.isfinite(env.bounds[0]) else heights.min() - 2.0
    z_hi = env.bounds[1] if np.isfinite(env.bounds[1]) else heights.max() + 2.0
    count = _surface(env, d, z_lo, z_hi) / spacing ** (d - 1)
    if count > MAX_POINTS:  # estimated before any point is drawn: a fine spacing is refused, not swapped
        fits = spacing * (count / MAX_POINTS) ** (1 / (d - 1)) * 1.01
        raise MissionError(
            f"spacing = {spacing:g} m: the obstacles' surfaces would be about {count:.3g} points, more than a map "
            f"holds ({MAX_POINTS}); spacing = {fits:.3g} m would fit"
        )
    parts = [_sphere(r, d, spacing) for r in env.spheres]
    parts += [_cylinder(r, d, spacing, z_lo, z_hi) for r in env.cylinders]
    parts += [_box(r, d, spacing) for r in env.boxes]
    parts += [_hoop(r, d, spacing) for r in env.hoops]
    if not parts:
        raise MissionError(f"{mission.source}: the mission has no analytic obstacle to scan")
    points = np.concatenate(parts)
    return points + np.random.default_rng(seed).normal(0.0, noise, points.shape)


def write_cloud(path, points: np.ndarray) -> None:
    """Write points (N, 2 or 3) as a binary PLY point cloud (a 2D cloud at z = 0)."""
    import trimesh

    xyz = points if points.shape[1] == 3 else np.column_stack([points, np.zeros(len(points))])
    trimesh.PointCloud(xyz.astype(np.float32)).export(str(path), file_type="ply")
