"""Jit-compiled formation rollouts (``lax.scan``) with hard or smoothed reorganizations.

The agent model is :mod:`rhf_opt.simulation.dynamics` (the closed loop flies the same one). A
rollout is stored (:func:`integrate`: every sample kept, for one rollout's gradient and for the
files a run writes) or streamed (:func:`integrate_streamed`: a measure of every sample reduced
inside the loop, for batches). :func:`rollout` is the validated, compiled entry point;
:func:`run_rollout` and :func:`run_rollout_batch` are the pure functions to trace.
"""

from . import dynamics
from ._loop import Carry, Events, StepInputs
from ._rollout import batch_references, initial_positions, rollout, run_rollout, run_rollout_batch, trajectory
from ._stored import integrate
from ._streamed import REDUCERS, STREAM_CHUNK, Sample, integrate_streamed
from ._trajectory import Trajectory

__all__ = [
    "REDUCERS",
    "STREAM_CHUNK",
    "Carry",
    "Events",
    "Sample",
    "StepInputs",
    "Trajectory",
    "batch_references",
    "dynamics",
    "initial_positions",
    "integrate",
    "integrate_streamed",
    "rollout",
    "run_rollout",
    "run_rollout_batch",
    "trajectory",
]
