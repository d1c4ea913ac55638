"""The one result type of a run: :func:`rhf_opt.optimize`, :func:`rhf_opt.solve`,
:func:`rhf_opt.simulate`, :func:`rhf_opt.montecarlo` and :func:`rhf_opt.sweep` each return a
:class:`Result`: what the run made, what it measures, and how the run went, apart."""

from __future__ import annotations

import dataclasses
from typing import Any


@dataclasses.dataclass(frozen=True)
class Result:
    """What a run returns (as optimistix's ``Solution``: the value, its measures, the run's stats).

    Attributes:
        plan: the plan made (``optimize``) or flown (``simulate``, ``montecarlo``); None for a sweep.
        trajectory: the plan's hard-switch rollout (``optimize``) or the flown closed loop
            (``simulate``, a :class:`rhf_opt.Trajectory`); None for ``montecarlo`` and ``sweep``.
        metrics: the measures of what was made or flown: the objective, the safety numbers,
            ``feasible`` and ``violations`` (``optimize``, ``simulate``; plus tracking, formation
            errors and the verdict ``diverged`` for a flight); the success rates of each response
            (``montecarlo``: ``{"reorganize": {...}, "no_reorganize": {...}}``); the cells
            (``sweep``: ``{"cells": [...]}``).
        stats: how the run went: ``method`` or ``controller``, ``wall_time_s``,
            ``interrupted_in`` (the phase a Ctrl-C or SIGTERM stopped, or None), and per run kind
            the optimizer's ``history``, ``search`` and ``candidates``, a flight's solver times,
            failures and fallbacks, the scenarios run (``runs_done``), a sweep's spec and workers.
    """

    plan: Any
    trajectory: Any
    metrics: dict
    stats: dict

    @property
    def feasible(self) -> bool | None:
        """Every safety constraint holds with the mission's margin (what fails is in
        ``metrics["violations"]``); None for a Monte Carlo or a sweep (their success rates say)."""
        value = self.metrics.get("feasible")
        return None if value is None else bool(value)

    @property
    def interrupted_in(self) -> str | None:
        return self.stats.get("interrupted_in")

    @property
    def interrupted(self) -> bool:
        return self.interrupted_in is not None

    def record(self) -> dict:
        """metrics.json's (or sweep.json's) content: the measures and the stats in one JSON-ready
        object (``history`` left out: it is a file of its own)."""
        stats = {k: v for k, v in self.stats.items() if k != "history"}
        return {**self.metrics, **stats, "interrupted": self.interrupted}
