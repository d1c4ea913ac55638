import numpy as np

from rhf_opt.score._report import compare_table


def _result(lengths):
    return {
        "path_length_m": lengths,
        "mean_speed_mps": [x / 10 for x in lengths],
        "objective": 1.0,
        "feasible": True,
        "n_violations": 0,
        "mission_time_s": 10.0,
        "collisions": 0,
        "min_clearance_m": None,
        "min_separation_m": 0.5,
        "n_reorganizations": 1,
        "reached_all_waypoints": True,
    }


def test_a_small_teams_table_has_a_column_per_drone():
    table = compare_table({"fixed": _result([1.0, 2.0, 4.0])})
    assert "| Drone 0 | Drone 1 | Drone 2 | spread |" in table
    assert "| fixed | 1.00 | 2.00 | 4.00 | 3.00 |" in table


def test_a_swarms_table_shows_the_extremes_with_their_drones_and_the_median():
    lengths = list(np.linspace(10.0, 20.0, 500))
    lengths[137], lengths[0] = 30.0, 5.0
    table = compare_table({"optimized": _result(lengths)})
    assert "Drone 1 " not in table and len(table.splitlines()[0].split("|")) == 7
    assert "| optimized | 5.00 (0) | 15.02 | 30.00 (137) | 25.00 |" in table
