"""Jit-compiled formation rollouts (``lax.scan``) with hard or smoothed reorganizations.

The agent model is :mod:`rhf_opt.simulation.dynamics` (the closed loop flies the same one). A
rollout is stored (:func:`integrate`: every sample kept, for one rollout's gradient and for the
files a run writes) or streamed (:func:`integrate_streamed`: a measure of every sample reduced
inside the loop, for batches). :func:`rollout` is the validated, compiled entry point;
:func:`run_rollout` and :func:`run_rollout_batch` are the pure functions to trace.
"""

from . import dynamics as dynamics
from ._loop import Events as Events
from ._rollout import rollout as rollout
from ._rollout import run_rollout as run_rollout
from ._rollout import run_rollout_batch as run_rollout_batch
from ._stored import integrate as integrate
from ._streamed import integrate_streamed as integrate_streamed
from ._trajectory import Trajectory as Trajectory

__all__ = [
    "Events",
    "Trajectory",
    "dynamics",
    "integrate",
    "integrate_streamed",
    "rollout",
    "run_rollout",
    "run_rollout_batch",
]
