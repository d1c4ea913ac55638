"""The PD tracker: the baseline every MPC is compared with, and the rollout's own leader law."""

from __future__ import annotations

import dataclasses

from ...simulation import dynamics


@dataclasses.dataclass
class PDTracker:
    """``a = a_ref + kp (p_ref - p) + kv (v_ref - v)``, limited to ``max_accel``
    (:func:`rhf_opt.simulation.dynamics.leader_command`, the law a leader follows in the rollout, with the
    flown vehicle's hard limit)."""

    kp: float
    kv: float
    max_accel: float
    name: str = "pd"

    def __call__(self, p, v, p_ref, v_ref, a_ref):
        """p, v (n, d); p_ref, v_ref, a_ref (N+1, n, d) over the horizon (only [0] is used)."""
        return dynamics.leader_command(
            p, v, p_ref[0], v_ref[0], a_ref[0], self.kp, self.kv, self.max_accel, dynamics.clip_norm
        ), True
