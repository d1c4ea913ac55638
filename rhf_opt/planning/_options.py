"""The optimizer's settings, one value per phase (as optimistix's solvers take theirs):
:class:`BeamSettings`, :class:`SearchSettings` and :class:`FitSettings`, gathered in
:class:`Options` (``optimize(mission, options=Options(fit=FitSettings(iterations=50)))``)."""

from __future__ import annotations

import dataclasses
import math

from ..errors import MissionError


def _check(settings, prefix: str, nonneg: tuple[str, ...] = ()) -> None:
    """Every field a finite number of its type, positive (or non-negative where listed)."""
    for f in dataclasses.fields(settings):
        value = getattr(settings, f.name)
        integer = f.type == "int"
        if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
            kind = "an integer" if integer else "a number"
            raise MissionError(f"{prefix}.{f.name} = {value!r} must be {kind}")
        floor = f.name in nonneg
        if not math.isfinite(value) or not (value >= 0 if floor else value > 0):
            raise MissionError(f"{prefix}.{f.name} = {value!r} must be {'non-negative' if floor else 'positive'}")


@dataclasses.dataclass(frozen=True)
class BeamSettings:
    """The discrete search over leader sets and roles at each turn (:func:`rhf_opt.planning.beam_search`).

    Arguments:
        width: schedules kept per stage.
        schedules: the best of them that the population search starts from (besides both
            baselines' fitted plans).
        fits: the best of them also fitted by gradient from their own start while the search
            runs (local optima the search's generations may not reach; each is a candidate).
    """

    width: int = 4
    schedules: int = 8
    fits: int = 2

    def __post_init__(self):
        _check(self, "options.beam", nonneg=("fits",))


@dataclasses.dataclass(frozen=True)
class SearchSettings:
    """The population search (:func:`rhf_opt.planning.population_search`): CMA-ES on the
    hard-switch objective, every schedule's population scored in one batch.

    Arguments:
        population: plans per schedule and generation.
        generations: generations in all (split into rounds of successive halving across the
            schedules).
        refine: how many of the best plans so far (the search's points and the beam schedules'
            own fits, ranked by the hard-switch objective) a gradient fit then refines.
    """

    population: int = 16
    generations: int = 30
    refine: int = 2

    def __post_init__(self):
        _check(self, "options.search", nonneg=("refine",))


@dataclasses.dataclass(frozen=True)
class FitSettings:
    """The continuous fits (:func:`rhf_opt.planning.fit_continuous`): Adam on an augmented
    Lagrangian of the safety constraints, then an L-BFGS polish.

    Arguments:
        iterations: Adam iterations per fit, at ``learning_rate`` (cosine decay).
        switch_smoothing: the logistic width (s) of the role blending the gradients see (every
            result is judged with hard switches).
        al_phases: multiplier updates; after each, multipliers += penalty * violation and the
            penalty grows by ``penalty_growth`` (from ``initial_penalty``, per unit violation
            squared).
        violation_tol: a constraint counts as met below it (m, m/s, s).
        stall_iterations, stall_tol: Adam stops once the constraints are met and the hard
            objective has not improved by a relative ``stall_tol`` for ``stall_iterations``.
        polish_iterations: L-BFGS iterations (at most twice as many evaluations).
        min_transition: the shortest relabelling blend (s) a fit may choose.
        switch_edge: switches stay this many legs (in fractional waypoint index) away from the
            route's ends (below half a leg).
    """

    iterations: int = 100
    learning_rate: float = 0.05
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

    def __post_init__(self):
        _check(self, "options.fit", nonneg=("polish_iterations", "stall_tol", "violation_tol"))
        if self.switch_edge >= 0.5:
            raise MissionError(f"options.fit.switch_edge = {self.switch_edge!r} must be below half a leg (0.5)")


@dataclasses.dataclass(frozen=True)
class Options:
    """Settings of :func:`rhf_opt.optimize` and :func:`rhf_opt.solve`, one value per phase; the
    defaults are the CLI's (``--iterations`` sets ``fit.iterations``).

    Arguments:
        beam: the discrete search (:class:`BeamSettings`).
        search: the population search (:class:`SearchSettings`).
        fit: the gradient fits (:class:`FitSettings`).
        fit_threads: fits run side by side (a rollout's loop is one thread, so two fits use both
            cores; each fit is deterministic, so the results do not depend on it).
    """

    beam: BeamSettings = BeamSettings()
    search: SearchSettings = SearchSettings()
    fit: FitSettings = FitSettings()
    fit_threads: int = 2

    def __post_init__(self):
        for name, kind in (("beam", BeamSettings), ("search", SearchSettings), ("fit", FitSettings)):
            if not isinstance(getattr(self, name), kind):
                got = type(getattr(self, name)).__name__
                raise MissionError(f"options.{name}: expected rhf_opt.planning.{kind.__name__}, got {got}")
        if isinstance(self.fit_threads, bool) or not isinstance(self.fit_threads, int) or self.fit_threads < 1:
            raise MissionError(f"options.fit_threads = {self.fit_threads!r} must be a positive integer")
