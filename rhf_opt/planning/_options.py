"""The optimizer's settings, as one value passed in (``optimize(mission, options=Options(...))``)."""

from __future__ import annotations

import dataclasses
import math

from ..errors import MissionError


@dataclasses.dataclass(frozen=True)
class Options:
    """Settings of :func:`rhf_opt.optimize` and :func:`rhf_opt.solve`; the defaults are the CLI's.

    The discrete search (:func:`rhf_opt.planning.beam_search`):

    * ``beam``: schedules kept per stage; ``search_schedules``: the best of them that the
      population search starts from (besides both baselines' fitted plans); ``beam_fits``: the
      best of them also fitted by gradient from their own start while the search runs (local
      optima the search's generations may not reach; each is a candidate).

    The population search (:func:`rhf_opt.planning.population_search`), CMA-ES on the hard-switch
    objective, every schedule's population scored in one batch:

    * ``search_population`` plans per schedule and generation, ``search_generations``
      generations in all (split into rounds of successive halving across the schedules);
    * ``refine``: how many of the best plans so far (the search's points and the beam schedules'
      own fits, ranked by the hard-switch objective) a gradient fit then refines.

    The continuous fits (:func:`rhf_opt.planning.fit_continuous`), Adam on an augmented
    Lagrangian of the safety constraints, then an L-BFGS polish:

    * ``iterations`` Adam iterations per fit at ``learning_rate`` (cosine decay);
    * ``switch_smoothing``: the logistic width (s) of the role blending the gradients see
      (every result is judged with hard switches);
    * ``al_phases`` multiplier updates; after each, multipliers += penalty * violation and the
      penalty grows by ``penalty_growth`` (from ``initial_penalty``, per unit violation squared);
    * a constraint counts as met below ``violation_tol`` (m, m/s, s);
    * Adam stops once the constraints are met and the hard objective has not improved by a
      relative ``stall_tol`` for ``stall_iterations`` iterations;
    * ``polish_iterations`` L-BFGS iterations (at most twice as many evaluations);
    * ``min_transition``: the shortest relabelling blend (s) a fit may choose; switches stay
      ``switch_edge`` legs (in fractional waypoint index) away from the route's ends;
    * ``fit_threads`` fits run side by side (a rollout's loop is one thread, so two fits use
      both cores; each fit is deterministic, so the results do not depend on it).
    """

    iterations: int = 100
    learning_rate: float = 0.05
    beam: int = 4
    search_schedules: int = 8
    search_population: int = 16
    search_generations: int = 30
    refine: int = 2
    beam_fits: int = 2
    switch_smoothing: float = 0.2
    al_phases: int = 3
    initial_penalty: float = 100.0
    penalty_growth: float = 10.0
    violation_tol: float = 1e-3
    stall_iterations: int = 30
    stall_tol: float = 1e-3
    polish_iterations: int = 20
    min_transition: float = 0.5
    switch_edge: float = 0.05
    fit_threads: int = 2

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            integer = f.type == "int"
            if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
                kind = "an integer" if integer else "a number"
                raise MissionError(f"options.{f.name} = {value!r} must be {kind}")
            floor = 0 if f.name in ("polish_iterations", "stall_tol", "violation_tol", "refine", "beam_fits") else None
            if not math.isfinite(value) or not (value >= floor if floor is not None else value > 0):
                bound = "non-negative" if floor is not None else "positive"
                raise MissionError(f"options.{f.name} = {value!r} must be {bound}")
        if self.switch_edge >= 0.5:
            raise MissionError(f"options.switch_edge = {self.switch_edge!r} must be below half a leg (0.5)")
