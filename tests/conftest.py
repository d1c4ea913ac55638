import os

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, settings

jax.config.update("jax_enable_x64", True)

settings.register_profile(
    "default", max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("ci", max_examples=40, deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci" if os.environ.get("CI") else "default")

ZHAO_R = np.array([[2, 0], [1, 1], [1, -1], [0, 1], [0, -1], [-1, 1], [-1, -1]], dtype=float)
ZHAO_EDGES_1B = [(1, 2), (1, 3), (1, 4), (1, 5), (2, 4), (2, 7), (3, 5), (3, 6), (4, 5), (4, 6), (5, 7), (6, 7)]
ZHAO_EDGES = [(i - 1, j - 1) for i, j in ZHAO_EDGES_1B]


@pytest.fixture
def zhao():
    return ZHAO_R.copy(), list(ZHAO_EDGES)
