"""The hard clearance of a point to everything a mission holds: analytic obstacles, maps, bounds."""

from __future__ import annotations

import numpy as np

from ._environment import obstacle_distances


def exact_distances(mission, p) -> np.ndarray:
    """Signed distances (..., O + M + 2) from points p (..., d) to each analytic obstacle, each map
    (:meth:`ObstacleMap.distance <rhf_opt.mission.ObstacleMap.distance>`, never more than the true
    distance), the floor and the ceiling, in the order of ``mission.obstacle_names`` then floor and
    ceiling."""
    p = np.asarray(p, dtype=np.float64)
    analytic = np.asarray(obstacle_distances(mission.environment, p))
    o = mission.environment.n_obstacles
    maps = [m.distance(p)[..., None] for m in mission.maps]
    return np.concatenate([analytic[..., :o], *maps, analytic[..., o:]], axis=-1)
