import jax.numpy as jnp
import numpy as np
import pytest

from rhf_opt.errors import MissionError
from rhf_opt.mission import mission_from_dict, signed_distance
from rhf_opt.mission._environment import obstacle_distances

GATED = {
    "name": "gated",
    "formation": {"shape": "square", "size": 1.2, "leaders": 3},
    "time": {"dt": 0.05, "horizon": 16.0},
    "route": {"waypoints": [[0.0, 0.0], [12.0, 0.0]], "speed": 1.2},
    "obstacles": [{"type": "gate", "center": [6.0, 0.0], "width": 1.4, "wall": 2.0}],
}


def test_gate_is_a_wall_with_an_opening():
    m = mission_from_dict(GATED)
    assert m.obstacle_names == ("obstacles[0] (gate)",) * 2
    sd = np.asarray(signed_distance(m.environment, jnp.array([[6.0, 0.0], [6.0, 1.2], [6.0, -2.0], [6.0, 3.0]])))
    assert sd[0] > 0.6 and sd[1] < 0 and sd[2] < 0 and sd[3] > 0  # opening, walls, beyond the walls
    three = dict(
        GATED,
        formation={"shape": "pyramid", "size": 1.2, "leaders": 4},
        route={"waypoints": [[0.0, 0.0, 2.0], [12.0, 0.0, 2.0]], "speed": 1.2},
        obstacles=[{"type": "gate", "center": [6.0, 0.0, 2.0], "width": 1.4, "height": 1.2}],
    )
    m3 = mission_from_dict(three)
    d = np.asarray(obstacle_distances(m3.environment, jnp.array([[6.0, 0.0, 2.0], [6.0, 0.0, 3.0]])))
    assert d.shape == (2, 4 + 2) and d[0, :4].min() > 0.5 and d[1, :4].min() < 0  # the lintel blocks z = 3
    with pytest.raises(MissionError, match=r"obstacles\[0\]\.width"):
        mission_from_dict(dict(GATED, obstacles=[{"type": "gate", "center": [6.0, 0.0]}]))
