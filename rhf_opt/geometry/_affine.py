"""Affine geometry of configurations: span, least-squares fit, image membership, heading frames.

A configuration is an (n, d) array whose row i is agent (or slot) i. Its affine image is
``{p : p_i = A r_i + b}`` for any d x d matrix ``A`` (singular ones included) and translation ``b``.
"""

from __future__ import annotations

import numpy as np

from ..errors import FormationError
from . import _checks

#: Largest follower-map gain accepted (the affine localization of followers from leaders, used by
#: Formation and by the greedy leader choice): a leader error of 1 mm may move a follower by at most 1 m.
MAX_FOLLOWER_GAIN = 1e3

#: Relative singular-value threshold under which a direction counts as collapsed.
SPAN_RTOL = 1e-9


def _scale(x: np.ndarray) -> float:
    """Largest distance of a point from the centroid (0 for a single point)."""
    return float(np.max(np.linalg.norm(x - x.mean(axis=0), axis=1))) if len(x) else 0.0


def affine_rank(points: np.ndarray, rtol: float = SPAN_RTOL) -> int:
    """Affine dimension + 1 of ``points``: rank of ``[points, 1]``, scale-invariant."""
    centred = points - points.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    if s.size == 0 or s[0] == 0.0:
        return 1
    return 1 + int(np.sum(s > rtol * s[0]))


def affinely_spans(points) -> bool:
    """True iff the rows of ``points`` (n, d) affinely span R^d, i.e. rank ``[points, 1]`` = d+1.

    Needs n >= d+1. The test is relative to the configuration's own scale, so it answers the
    same for a formation measured in millimetres or kilometres.
    """
    p = _checks.points(points, "points")
    d = p.shape[1]
    return len(p) >= d + 1 and affine_rank(p) == d + 1


def fit_affine(nominal, positions) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares affine map with ``positions ~ nominal @ A.T + b``.

    Args:
        nominal: (n, d) configuration that must affinely span R^d (else the map is not unique).
        positions: (n, d) positions of the same agents.

    Returns:
        ``(A, b, residual)``: A (d, d), b (d,), and the largest per-agent distance between
        ``positions`` and the fitted image.
    """
    r = _checks.points(nominal, "nominal")
    p = _checks.points(positions, "positions")
    if p.shape != r.shape:
        raise FormationError(f"positions: shape {p.shape} does not match nominal shape {r.shape}")
    if not affinely_spans(r):
        raise FormationError(
            f"nominal: the points do not affinely span R^{r.shape[1]}, so the affine map is not unique"
        )
    pbar = np.hstack([r, np.ones((len(r), 1))])
    x, *_ = np.linalg.lstsq(pbar, p, rcond=None)
    a, b = x[:-1].T, x[-1]
    residual = float(np.max(np.linalg.norm(pbar @ x - p, axis=1)))
    return a, b, residual


def in_affine_image(nominal, positions, tol: float = 1e-9) -> bool:
    """True iff ``positions`` lies in the affine image of ``nominal`` (singular maps included).

    ``tol`` is relative: the fit residual is compared with ``tol`` times the larger of the two
    configurations' scales (distance of the furthest point from the centroid).
    """
    if not (np.isfinite(tol) and tol >= 0):
        raise FormationError(f"tol = {tol!r} must be a finite non-negative number")
    r = _checks.points(nominal, "nominal")
    p = _checks.points(positions, "positions")
    _, _, residual = fit_affine(r, p)
    scale = max(_scale(r), _scale(p))
    return residual <= tol * scale


def rotation(psi, d: int) -> np.ndarray:
    """Heading rotation: 2D rotation by ``psi``, or in 3D the yaw rotation about z (NumPy)."""
    c, s = np.cos(psi), np.sin(psi)
    if d == 2:
        return np.array([[c, -s], [s, c]])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def heading_aligned(psi, shape) -> np.ndarray:
    """``A = R(psi) S``: the shape part ``S`` (d, d) turned to heading ``psi`` (docs/design.md section 4)."""
    s = np.asarray(shape, dtype=np.float64)
    return rotation(psi, s.shape[0]) @ s
