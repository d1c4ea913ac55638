"""What every trajectory-tracking controller of the closed loop is."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Controller(Protocol):
    """A controller of all drones at once, called once per control step.

    ``name`` is its name among :data:`rhf_opt.flight.control.CONTROLLERS`. A call takes the
    measured positions and velocities ``p``, ``v`` (n, d) and the references over the horizon
    ``p_ref``, ``v_ref``, ``a_ref`` (N+1, n, d): the planned (or, for followers, the
    stress-localized) positions, velocities and the feed-forward accelerations of each step, and
    returns the commanded accelerations (n, d) and whether its solver succeeded. On a failure it
    still returns a command to fly (its previous solution shifted, or braking); the closed loop
    counts the failure and hands over after several in a row.
    """

    name: str

    def __call__(
        self, p: np.ndarray, v: np.ndarray, p_ref: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray
    ) -> tuple[np.ndarray, bool]: ...
