"""Disturbances shared by every flight model: seeded wind gusts, position noise, initial errors.

Gusts are an Ornstein-Uhlenbeck acceleration per agent and axis, ``dg = -g / tau dt + sigma dW``
with ``sigma = strength * sqrt(2 / tau)``: stationary standard deviation ``strength`` (m/s^2),
correlation time ``tau``, starting calm. The JAX rollout, the closed loop, the Monte Carlo and
the crazyflow validation all draw them here, so one seed gives one wind.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import MissionError

#: Upper bounds on physical magnitudes: larger values are refused, not silently flown.
MAX_WIND = 50.0  # m/s^2, five times gravity
MAX_NOISE = 1.0  # m
MAX_INITIAL_ERROR = 10.0  # m


@dataclasses.dataclass(frozen=True)
class Disturbance:
    """Seeded disturbances: Ornstein-Uhlenbeck wind gusts, position noise, initial error."""

    wind: float = 0.0  # m/s^2: the gusts' stationary standard deviation
    wind_time: float = 2.0  # s: their correlation time
    noise: float = 0.0  # m: standard deviation of the measured positions' noise
    initial_error: float = 0.0  # m: standard deviation of the initial position errors

    def __post_init__(self):
        for name, top in (
            ("wind", MAX_WIND),
            ("noise", MAX_NOISE),
            ("initial_error", MAX_INITIAL_ERROR),
            ("wind_time", np.inf),
        ):
            val = getattr(self, name)
            if (
                isinstance(val, bool)
                or not isinstance(val, (int, float, np.floating, np.integer))
                or not (np.isfinite(val) and 0 <= val <= top)
                or (name == "wind_time" and val <= 0)
            ):
                bound = "a positive number" if name == "wind_time" else f"a number from 0 to {top:g}"
                raise MissionError(f"disturbance.{name} = {val!r} must be {bound}")


def initial_offsets(rng: np.random.Generator, starts: np.ndarray, scale: float, floor: float = -np.inf) -> np.ndarray:
    """Gaussian initial position errors (standard deviation ``scale`` m per axis) of ``starts``
    (..., n, d). In 3D an error that would put a start below ``floor`` is mirrored upwards (that
    drone starts higher than planned instead): a start under the floor is a crash, not an initial
    error. The draws are those of ``rng.standard_normal(starts.shape)``, whatever is mirrored."""
    starts = np.asarray(starts, dtype=np.float64)
    offsets = scale * rng.standard_normal(starts.shape)
    if starts.shape[-1] == 3:
        up = offsets[..., 2]
        offsets[..., 2] = np.where(starts[..., 2] + up < floor, np.abs(up), up)
    return offsets


def gusts(rng: np.random.Generator, shape: tuple[int, ...], dt: float, strength: float, tau: float = 2.0) -> np.ndarray:
    """Ornstein-Uhlenbeck gusts of ``shape`` = (steps, ...), time along axis 0, starting at 0.

    The Euler-Maruyama recursion ``g_k = (1 - dt / tau) g_{k-1} + strength sqrt(2 dt / tau) e_k``
    is run as one linear filter over the time axis.
    """
    noise = rng.standard_normal(shape)
    if strength <= 0:
        return np.zeros(shape)
    import scipy.signal  # here, not at the top: its import costs about 0.5 s and only windy flights need it

    b = strength * np.sqrt(2 * dt / tau)
    return scipy.signal.lfilter([b], [1.0, -(1.0 - dt / tau)], noise, axis=0)
