"""The environment E: differentiable signed distances and a seeded forest generator.

Every obstacle kind is a fixed-size array, so an Environment is a pytree that ``vmap`` can batch
(e.g. many random forests of the same size). Distances are positive outside, negative inside.

* spheres (S, d+1): centre, radius. In 2D a sphere is a disc.
* cylinders (C, 5): vertical axis through (x, y), radius, z_min, z_max (2D: a disc).
* boxes (B, 2d+1): centre (d), half extents (d), yaw about z (rotated boxes).
* hoops (H, d+3): centre (d), yaw of the ring's normal, ring radius, tube radius. The formation
  passes through the ring; in 2D a hoop is two posts, discs of the tube radius (a mission's
  ``gate`` is a wall with an opening, built from boxes).
* bounds: floor and ceiling on the last coordinate in 3D (``-inf``/``inf`` when absent).
* grid (G_1, ..., G_d), grid_origin (d,), grid_step (): the distance grid of the mission's maps
  (:mod:`rhf_opt.mission._grid`), read trilinearly; no nodes when the mission has no map.
  :func:`signed_distance` includes it; :func:`obstacle_distances` lists the analytic obstacles
  only (the hard check measures a map exactly, to its points).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .._persistent_jit import persistent_jit
from ..errors import MissionError
from ._grid import empty_grid, grid_distance


@dataclasses.dataclass(frozen=True)
class Environment:
    spheres: np.ndarray
    cylinders: np.ndarray
    boxes: np.ndarray
    hoops: np.ndarray
    bounds: np.ndarray  # (2,): floor, ceiling
    grid: np.ndarray  # (G_1, ..., G_d) or no nodes
    grid_origin: np.ndarray  # (d,)
    grid_step: np.ndarray  # ()

    @classmethod
    def empty(cls, d: int) -> Environment:
        return cls(
            np.zeros((0, d + 1)),
            np.zeros((0, 5)),
            np.zeros((0, 2 * d + 1)),
            np.zeros((0, d + 3)),
            np.array([-np.inf, np.inf]),
            *empty_grid(d),
        )

    @property
    def n_obstacles(self) -> int:
        return sum(len(x) for x in (self.spheres, self.cylinders, self.boxes, self.hoops))


jax.tree_util.register_dataclass(
    Environment,
    data_fields=["spheres", "cylinders", "boxes", "hoops", "bounds", "grid", "grid_origin", "grid_step"],
    meta_fields=[],
)


def _norm(x, axis=-1):
    # sqrt with a floor so that the gradient at the origin is finite
    return jnp.sqrt(jnp.sum(x * x, axis=axis) + 1e-12)


def _min_last(x):
    return jnp.min(x, axis=-1, initial=jnp.inf)


def _spheres(p, s):
    d = p.shape[-1]
    return _norm(p[..., None, :] - s[:, :d]) - s[:, d]


def _cylinders(p, c):
    radial = _norm(p[..., None, :2] - c[:, :2]) - c[:, 2]
    if p.shape[-1] == 2:
        return radial
    z = p[..., None, 2]
    vertical = jnp.maximum(c[:, 3] - z, z - c[:, 4])
    outside = _norm(jnp.stack([jnp.maximum(radial, 0.0), jnp.maximum(vertical, 0.0)], -1))
    return outside + jnp.minimum(jnp.maximum(radial, vertical), 0.0)


def _rot_inv(yaw, v):
    """Rotate the planar part of v by -yaw (into an obstacle's frame)."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    x, y = v[..., 0], v[..., 1]
    planar = jnp.stack([c * x + s * y, -s * x + c * y], -1)
    return jnp.concatenate([planar, v[..., 2:]], -1)


def _boxes(p, b):
    d = p.shape[-1]
    q = jnp.abs(_rot_inv(b[:, 2 * d], p[..., None, :] - b[:, :d])) - b[:, d : 2 * d]
    outside = _norm(jnp.maximum(q, 0.0))
    return outside + jnp.minimum(jnp.max(q, -1), 0.0)


def _hoops(p, h):
    d = p.shape[-1]
    local = _rot_inv(h[:, d], p[..., None, :] - h[:, :d])  # x along the normal
    ring, tube = h[:, d + 1], h[:, d + 2]
    if d == 2:
        # the gate's posts at +-ring along the local y axis
        post = jnp.stack([local[..., 0], jnp.abs(local[..., 1]) - ring], -1)
        return _norm(post) - tube
    in_plane = _norm(local[..., 1:]) - ring
    return _norm(jnp.stack([local[..., 0], in_plane], -1)) - tube


_KINDS = ((_spheres, "spheres"), (_cylinders, "cylinders"), (_boxes, "boxes"), (_hoops, "hoops"))


@persistent_jit  # one compiled call for the NumPy callers (metrics, constraint checks), not op by op
def obstacle_distances(env: Environment, p):
    """Signed distances (..., n_obstacles + 2) from points p (..., d) to each obstacle, in the order
    spheres, cylinders, boxes, hoops, then the floor and the ceiling (``inf`` in 2D)."""
    each = [f(p, getattr(env, name)) for f, name in _KINDS]
    if p.shape[-1] == 3:
        bounds = [p[..., 2] - env.bounds[0], env.bounds[1] - p[..., 2]]
    else:
        bounds = [jnp.full(p.shape[:-1], jnp.inf, p.dtype)] * 2
    return jnp.concatenate(each + [b[..., None] for b in bounds], axis=-1)


@jax.jit
def signed_distance(env: Environment, p):
    """Signed distance (...,) from points p (..., d) to the nearest obstacle or bound."""
    dist = jnp.minimum(
        jnp.minimum(_min_last(_spheres(p, env.spheres)), _min_last(_cylinders(p, env.cylinders))),
        jnp.minimum(_min_last(_boxes(p, env.boxes)), _min_last(_hoops(p, env.hoops))),
    )
    if p.shape[-1] == 3:
        dist = jnp.minimum(dist, jnp.minimum(p[..., 2] - env.bounds[0], env.bounds[1] - p[..., 2]))
    if env.grid.size:  # static: a mission without maps compiles without the lookup
        dist = jnp.minimum(dist, grid_distance(env.grid, env.grid_origin, env.grid_step, p))
    return dist


def random_forest(
    seed: int,
    count: int,
    region,
    radius=(0.2, 0.4),
    min_gap: float = 1.0,
    keep_clear=(),
    clear_radius: float = 2.0,
    height=(-np.inf, np.inf),
) -> np.ndarray:
    """Seeded random forest: (count, 5) vertical cylinders in ``region`` = [[xmin, ymin], [xmax, ymax]].

    Trees keep ``min_gap`` between trunks and ``clear_radius`` from each point of ``keep_clear``
    (start, waypoints). Rejection sampling with a fixed budget; raises if the region is too full.
    """
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(region, dtype=np.float64)
    clear = np.asarray(keep_clear, dtype=np.float64).reshape(
        -1, np.asarray(keep_clear).shape[-1] if len(keep_clear) else 2
    )
    trees: list[np.ndarray] = []
    for _ in range(200 * max(count, 1)):
        if len(trees) == count:
            break
        xy = rng.uniform(lo, hi)
        rad = rng.uniform(*radius)
        if any(np.hypot(*(xy - t[:2])) < rad + t[2] + min_gap for t in trees):
            continue
        if len(clear) and np.min(np.hypot(*(clear[:, :2] - xy).T)) < clear_radius + rad:
            continue
        trees.append(np.array([xy[0], xy[1], rad, height[0], height[1]]))
    if len(trees) < count:
        raise MissionError(
            f"forest: could place only {len(trees)} of {count} trees in region "
            f"{np.asarray(region).tolist()}; lower the count or the gap"
        )
    return np.array(trees).reshape(count, 5)
