"""Trajectory-tracking controllers for the closed loop (:func:`rhf_opt.flight.simulate`), each a
:class:`Controller`.

* :class:`LinearMPC`: sparse linear MPC of the double integrator (OSQP), all drones in one QP
  with linearized separation half-planes.
* ``QuadrotorMPC`` (``_casadi``): nonlinear MPC of a quadrotor's translational dynamics
  (CasADi): converged (ipopt) or real-time iteration (one SQP step).
* :class:`PDTracker`: the PD baseline.
"""

from ._make import CONTROLLERS, floor_altitude, make_controller
from ._osqp import LinearMPC
from ._pd import PDTracker
from ._protocol import Controller
from ._settings import CasadiSettings, OSQPSettings

__all__ = [
    "CONTROLLERS",
    "CasadiSettings",
    "Controller",
    "LinearMPC",
    "OSQPSettings",
    "PDTracker",
    "floor_altitude",
    "make_controller",
]
