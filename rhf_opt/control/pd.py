"""The PD tracker: the baseline every MPC is compared with, and the rollout's own leader law."""

from __future__ import annotations

import dataclasses

import numpy as np

from .. import dynamics


def clip_norm(x: np.ndarray, limit: float) -> np.ndarray:
    """Scale each row of x down to norm ``limit`` where it exceeds it."""
    norm = np.linalg.norm(x, axis=-1, keepdims=True)
    return x * np.minimum(1.0, limit / np.maximum(norm, 1e-12))


@dataclasses.dataclass
class PDTracker:
    """``a = a_ref + kp (p_ref - p) + kv (v_ref - v)``, smoothly limited to ``max_accel``
    (:func:`rhf_opt.dynamics.leader_command`, the law a leader follows in the rollout)."""

    kp: float
    kv: float
    max_accel: float
    name: str = "pd"

    def __call__(self, p, v, p_ref, v_ref, a_ref):
        """p, v (n, d); p_ref, v_ref, a_ref (N+1, n, d) over the horizon (only [0] is used)."""
        return dynamics.leader_command(p, v, p_ref[0], v_ref[0], a_ref[0], self.kp, self.kv, self.max_accel), True
