"""The MPCs' tuning as values: weights, horizons of the safety rows, solver settings. The physical
limits and the safety distances come from the mission (:func:`make_controller`); these do not."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class OSQPSettings:
    """Tuning of :class:`~rhf_opt.flight.control.LinearMPC`.

    Arguments:
        q_pos, q_vel: weights of the position and velocity errors against the references.
        r_acc: weight of the acceleration's deviation from the reference acceleration.
        separation_steps: the first steps of the horizon that carry separation and obstacle rows.
        slack_cost: (linear, quadratic) cost of a slack, large: a row gives way only when nothing
            else can hold it.
        eps_abs, eps_rel, max_iter: OSQP's tolerances and iteration cap (warm-started, so a step
            takes a few iterations).
    """

    q_pos: float = 100.0
    q_vel: float = 10.0
    r_acc: float = 0.1
    separation_steps: int = 5
    slack_cost: tuple[float, float] = (1e3, 1e4)
    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    max_iter: int = 4000


@dataclasses.dataclass(frozen=True)
class CasadiSettings:
    """Tuning of the CasADi quadrotor MPC.

    Arguments:
        mode: ``"converged"`` (the NLP solved by ``solver``) or ``"rti"`` (one Gauss-Newton SQP
            step a control step, warm-started).
        solver: the converged mode's NLP solver: ``"ipopt"``, or ``"fatrop"`` (CasADi's structure-
            exploiting interior point solver).
        separation_steps: the first steps of the horizon that carry separation rows.
        tilt_max: the largest roll and pitch (rad).
        q_pos, q_vel: weights of the position and velocity errors.
        r_u: weight of the inputs' deviation from hover.
    """

    mode: str = "converged"
    solver: str = "ipopt"
    separation_steps: int = 5
    tilt_max: float = 0.6
    q_pos: float = 100.0
    q_vel: float = 10.0
    r_u: float = 0.5
