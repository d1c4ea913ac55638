"""Which shape keyframes a formation can fly: the rules the mission reader and the plan check share.

A keyframe ``A`` maps the nominal slots to the formation's shape. It may be singular (the paper's
Exp. 4 flattens a pentagon onto a line), but not a point, and not a reflection: the agents would
have to pass through a collapsed formation to reach their mirror image. Between two keyframes the
shape is blended linearly (a smoothstep in time), so the blend must not pass through a collapse
either: its determinant must keep the sign of its ends, and, where both ends are non-singular,
stay above a fraction of theirs (a nearly flat formation midway is a collapse in all but name).
"""

from __future__ import annotations

import numpy as np

#: A blend between non-singular keyframes may not thin the shape below this fraction of the
#: smaller end's area (volume).
BLEND_DET_FRACTION = 0.01
#: Blend fractions at which the determinant is checked (the ends excluded).
_S = np.linspace(0.0, 1.0, 101)[1:-1]


def _tol(*mats) -> float:
    """What counts as a zero determinant for these matrices (relative to their size)."""
    d = mats[0].shape[-1]
    return 1e-9 * max(float(np.linalg.svd(m, compute_uv=False)[0]) for m in mats) ** d


def keyframe_issue(a: np.ndarray) -> str | None:
    """Why the keyframe ``a`` (d, d) cannot be flown, or None."""
    sv = np.linalg.svd(a, compute_uv=False)
    if sv[0] < 1e-3:  # a line (rank 1, the paper's Exp. 4) is a formation; a point is not
        return f"collapses the formation to a point (singular values {np.round(sv, 4).tolist()})"
    det = float(np.linalg.det(a))
    if det < -_tol(a):
        return (
            f"is a reflection (det {det:.3g} < 0): the formation would pass through a collapse to reach its "
            "mirror image"
        )
    return None


def blend_issue(a: np.ndarray, b: np.ndarray) -> str | None:
    """Why the linear blend from keyframe ``a`` to ``b`` cannot be flown, or None."""
    tol = _tol(a, b)
    dets = np.linalg.det((1 - _S)[:, None, None] * a + _S[:, None, None] * b)
    ends = [float(np.linalg.det(a)), float(np.linalg.det(b))]
    k = int(np.argmin(dets))
    if dets[k] < -tol:
        return f"the blend between them reflects the shape (det {dets[k]:.3g} at {100 * _S[k]:.0f}% of the way)"
    if min(ends) > tol and dets[k] < BLEND_DET_FRACTION * min(ends):
        return (
            f"the blend between them nearly collapses the shape (det {dets[k]:.3g} at {100 * _S[k]:.0f}% of the way, "
            f"against {min(ends):.3g} at its ends)"
        )
    if dets[k] <= tol and max(ends) > tol:  # one singular end: the shape may flatten there, not before
        return f"the blend between them collapses the shape before it reaches the singular keyframe (det {dets[k]:.3g})"
    return None
