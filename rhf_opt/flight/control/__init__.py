"""Trajectory-tracking controllers for the closed loop (:func:`rhf_opt.flight.simulate`), each a
:class:`Controller`.

* :class:`LinearMPC`: sparse linear MPC of the double integrator (OSQP), all drones in one QP
  with linearized separation half-planes.
* ``QuadrotorMPC`` (``_casadi``): nonlinear MPC of a quadrotor's translational dynamics
  (CasADi): converged (ipopt) or real-time iteration (one SQP step).
* :class:`PDTracker`: the PD baseline.
"""

from ._make import CONTROLLERS as CONTROLLERS
from ._make import make_controller as make_controller
from ._osqp import LinearMPC as LinearMPC
from ._pd import PDTracker as PDTracker
from ._protocol import Controller as Controller
from ._settings import CasadiSettings as CasadiSettings
from ._settings import OSQPSettings as OSQPSettings

__all__ = ["CONTROLLERS", "CasadiSettings", "Controller", "LinearMPC", "OSQPSettings", "PDTracker", "make_controller"]
