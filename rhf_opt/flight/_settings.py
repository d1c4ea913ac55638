"""How a flight is flown, as values passed in: :class:`FlightSettings` (the MPC's horizon, how
many steps, whether the survivors reorganize after a loss, the Monte Carlo's batch) and
:class:`Draws` (a scenario's own initial offset and gusts instead of drawing them from a seed)."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from .._arguments import integer


@dataclasses.dataclass(frozen=True)
class FlightSettings:
    """Settings of :func:`rhf_opt.simulate` and :func:`rhf_opt.montecarlo`; the defaults are the CLI's.

    Arguments:
        horizon: the MPC's prediction horizon in control steps (1-1000).
        steps: fly this many steps (default: the whole mission).
        reorganize: after a loss the survivors switch to their best leader set (else they keep
            their leaders, Zhao 2018).
        batch: scenarios flown per batched rollout (Monte Carlo): one compilation, the same
            numbers however the runs are chunked.
    """

    horizon: int = 20
    steps: int | None = None
    reorganize: bool = True
    batch: int = 250

    def __post_init__(self):
        integer("horizon", self.horizon, 1, 1000)
        if self.steps is not None:
            integer("steps", self.steps, 1)
        if not isinstance(self.reorganize, bool):
            raise TypeError(f"reorganize: expected True or False, got {self.reorganize!r}")
        integer("batch", self.batch, 1)


class Draws(NamedTuple):
    """A scenario's own draws (a Monte Carlo's): the initial offset (n, d) from the references and
    the gusts (steps, n, d); either None draws it from the flight's seed."""

    initial_offset: np.ndarray | None = None
    gusts: np.ndarray | None = None
