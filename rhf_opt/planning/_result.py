"""What a plan scores: the hard-switch evaluation of a plan, and the re-check of the paper's
constraints on a result."""

from __future__ import annotations

from typing import Any

from ..errors import MissionError
from ..geometry._formation import Formation
from ..geometry._topology import viable_role_permutations
from ..mission._load import as_mission
from ..mission._mission import Mission
from ..plan._check import as_plan, check_plan
from ..plan._plan import Plan, as_arrays
from ..score._measures import det_omega_ff
from ..score._metrics import metrics as hard_metrics
from ._options import Options
from ._problem import fit_problem, hard_score


def hard_rollout(mission: Mission, plan: Plan, options: Options) -> tuple[Any, float]:
    """Trajectory and hard-switch objective of a (validated) plan."""
    traj, j, _ = hard_score(fit_problem(mission, plan, options), as_arrays(plan))
    return traj, float(j)


def evaluate(mission: Mission, plan: Plan, options: Options | None = None) -> tuple[Any, float, dict]:
    """Hard-switch rollout, objective and metrics (with the safety check) of a plan."""
    mission = as_mission(mission)
    plan = as_plan(plan, mission)
    traj, j = hard_rollout(mission, plan, options or Options())
    return traj, j, hard_metrics(mission, plan, traj, j)


def check_result(mission: Mission, plan: Plan) -> None:
    """Re-check the paper's constraints on a result: det(Omega_FF) > 0 and r in A(r_o)."""
    check_plan(mission, plan)
    symmetries = set(viable_role_permutations(mission.nominal))
    for k, (lead, perm) in enumerate(zip(plan.leaders, plan.perms)):
        f = Formation.create(mission.nominal, lead.tolist(), perm.tolist())
        det = det_omega_ff(f)
        if not det > 0 or tuple(perm.tolist()) not in symmetries:
            raise MissionError(f"result segment {k}: det(Omega_FF) = {det} or roles {perm.tolist()} violate eq. (8)")
