"""Trajectory-tracking controllers for the closed loop (``rhf_opt.closed_loop``).

* :class:`~rhf_opt.control.osqp_mpc.LinearMPC`: sparse linear MPC of the double integrator
  (OSQP), all drones in one QP with optional linearized separation half-planes.
* :class:`~rhf_opt.control.casadi_mpc.QuadrotorMPC`: nonlinear MPC of a quadrotor's translational
  dynamics (CasADi): converged (ipopt) or real-time iteration (one SQP step).
* :class:`~rhf_opt.control.pd.PDTracker`: the PD baseline.

Every controller maps ``(positions, velocities, reference positions over the horizon,
reference velocities over the horizon)`` to accelerations of all drones and reports whether its
solver succeeded; on failure it returns a fallback (shifted previous plan or braking).
"""

from .pd import PDTracker
from .osqp_mpc import LinearMPC

__all__ = ["LinearMPC", "PDTracker"]
