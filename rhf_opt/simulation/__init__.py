"""Jit-compiled formation rollouts (``lax.scan``) with hard or smoothed reorganizations.

The agent model is :mod:`rhf_opt.simulation.dynamics` (the closed loop flies the same one). A
rollout is stored (:func:`integrate`: every sample kept, for one rollout's gradient and for the
files a run writes) or streamed (``_streamed.integrate_streamed``: a measure of every sample
reduced inside the loop, what :func:`rhf_opt.evaluate_batch` scores batches with).
:func:`rollout` is the validated, compiled entry point; :func:`run_rollout` the pure function to
trace (``_rollout.run_rollout_batch`` its batch-last batch).
"""

from . import dynamics as dynamics
from ._loop import Events as Events
from ._rollout import rollout as rollout
from ._rollout import run_rollout as run_rollout
from ._stored import integrate as integrate
from ._trajectory import Trajectory as Trajectory

__all__ = ["Events", "Trajectory", "dynamics", "integrate", "rollout", "run_rollout"]
