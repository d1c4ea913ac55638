"""Named nominal shapes. The nominal forward axis is +x: leaders "at the front" have large x."""

from __future__ import annotations

import numpy as np

from ..errors import FormationError


def regular_polygon(n: int, side: float) -> np.ndarray:
    """(n, 2) regular n-gon of the given side length, centred, vertex 0 on the +x axis."""
    radius = side / (2.0 * np.sin(np.pi / n))
    a = 2.0 * np.pi * np.arange(n) / n
    return np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)


def _square_pyramid(side: float) -> np.ndarray:
    """(5, 3) square base of the given side and an apex side/sqrt(2) above it (apex last),
    centred on the centroid."""
    h = side / 2.0
    base = np.array([[h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0], [-h, h, 0.0]])
    pts = np.vstack([base, [[0.0, 0.0, side / np.sqrt(2.0)]]])
    return pts - pts.mean(axis=0)


def _bipyramid(side: float) -> np.ndarray:
    """(5, 3) triangular bipyramid: an equilateral triangle of the given side (first slot on +x)
    and apexes side/sqrt(2) above and below. Every four of its slots affinely span R^3, so it
    keeps a viable leader set after the loss of any one drone."""
    tri = np.concatenate([regular_polygon(3, side), np.zeros((3, 1))], axis=1)
    h = side / np.sqrt(2.0)
    return np.vstack([tri, [[0.0, 0.0, h], [0.0, 0.0, -h]]])


_ZHAO7 = np.array([[2, 0], [1, 1], [1, -1], [0, 1], [0, -1], [-1, 1], [-1, -1]], dtype=np.float64)

#: name -> (builder(size) -> (n, d) array, default size, description)
SHAPES = {
    "triangle": (lambda s: regular_polygon(3, s), 1.2, "equilateral triangle, side = size"),
    "square": (lambda s: regular_polygon(4, s), 1.2, "square, side = size"),
    "pentagon": (lambda s: regular_polygon(5, s), 1.2, "regular pentagon, side = size (the paper's Exp. 4)"),
    "hexagon": (lambda s: regular_polygon(6, s), 1.2, "regular hexagon, side = size"),
    "zhao7": (lambda s: s * _ZHAO7, 1.0, "Zhao 2018 Fig. 3 seven-agent shape, scaled by size"),
    "pyramid": (_square_pyramid, 2.0, "3D square pyramid (4 base slots + apex), base side = size"),
    "bipyramid": (_bipyramid, 2.0, "3D triangular bipyramid (3 equatorial slots + 2 apexes), side = size"),
}


def named_shape(name: str, size: float | None = None) -> np.ndarray:
    """The nominal slots (n, d) of a bundled shape; ``size`` defaults to the shape's own."""
    if name not in SHAPES:
        import difflib

        hint = difflib.get_close_matches(name, SHAPES, n=1)
        raise FormationError(
            f"unknown shape {name!r}"
            + (f"; did you mean {hint[0]!r}?" if hint else "")
            + f" (known: {', '.join(SHAPES)})"
        )
    build, default, _ = SHAPES[name]
    s = default if size is None else float(size)
    if not (np.isfinite(s) and s > 0):
        raise FormationError(f"shape {name!r}: size = {size!r} must be a positive finite number")
    return build(s)
