"""Shape keyframes as a rotation, a bounded stretch and a rotation: ``S = R(a) diag(s) R(b)``.

The optimizer's shape variables. With every singular value ``s`` held in ``[lo, hi]`` (the
mission's ``[maneuver] scale``) by a logistic, a keyframe may scale and squeeze the formation
(to pass a gate) but never shear it flat or reflect it: ``det S > 0`` and the shape's aspect
ratio stays within ``hi / lo`` by construction, and separation is left to be the binding
constraint. Rotations are an angle in 2D and a rotation vector (Rodrigues) in 3D.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation


def n_angles(d: int) -> int:
    """Rotation parameters per keyframe side: 1 in 2D, 3 in 3D."""
    return 1 if d == 2 else 3


def _rotations(w, d: int):
    """(Q, d, d) rotation matrices from (Q, n_angles(d)) parameters."""
    if d == 2:
        c, s = jnp.cos(w[:, 0]), jnp.sin(w[:, 0])
        return jnp.stack([jnp.stack([c, -s], -1), jnp.stack([s, c], -1)], -2)
    th2 = jnp.sum(w * w, -1)
    small = th2 < 1e-8
    safe = jnp.where(small, 1.0, th2)  # the double-where keeps the gradient finite at 0
    th = jnp.sqrt(safe)
    a = jnp.where(small, 1.0 - th2 / 6.0, jnp.sin(th) / th)
    b = jnp.where(small, 0.5 - th2 / 24.0, (1.0 - jnp.cos(th)) / safe)
    z = jnp.zeros_like(w[:, 0])
    k = jnp.stack(
        [
            jnp.stack([z, -w[:, 2], w[:, 1]], -1),
            jnp.stack([w[:, 2], z, -w[:, 0]], -1),
            jnp.stack([-w[:, 1], w[:, 0], z], -1),
        ],
        -2,
    )
    eye = jnp.eye(3, dtype=w.dtype)
    return eye + a[:, None, None] * k + b[:, None, None] * (k @ k)


def keyframe_matrices(params: dict, scale) -> jax.Array:
    """(Q, d, d) keyframes from ``{"left", "stretch", "right"}`` and ``scale = (lo, hi)``."""
    lo, hi = scale[0], scale[1]
    d = params["stretch"].shape[-1]
    s = lo + (hi - lo) * jax.nn.sigmoid(params["stretch"])
    return (_rotations(params["left"], d) * s[:, None, :]) @ _rotations(params["right"], d)


def keyframe_params(matrices: np.ndarray, scale) -> dict:
    """Inverse of :func:`keyframe_matrices` for (Q, d, d) matrices with positive determinant; singular values
    outside ``scale`` are clipped into it."""
    m = np.asarray(matrices, dtype=np.float64)
    lo, hi = float(scale[0]), float(scale[1])
    u, s, vt = np.linalg.svd(m)
    flip = np.linalg.det(u) < 0  # then det(vt) < 0 too (det m > 0): flip both, the product is unchanged
    u[flip, :, -1] *= -1
    vt[flip, -1, :] *= -1
    d = m.shape[-1]
    if hi - lo < 1e-12:
        stretch = np.zeros(s.shape)
    else:
        frac = np.clip((s - lo) / (hi - lo), 1e-6, 1 - 1e-6)
        stretch = np.log(frac / (1 - frac))

    def angles(r):
        if d == 2:
            return np.arctan2(r[:, 1, 0], r[:, 0, 0])[:, None]
        return Rotation.from_matrix(r).as_rotvec()

    return {"left": angles(u), "stretch": stretch, "right": angles(vt)}
