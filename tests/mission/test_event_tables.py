"""The [[events]] tables: each kind's keys, validated like every other table (one line naming the
file, the key and the value)."""

import pytest

from rhf_opt.errors import MissionError
from rhf_opt.mission import mission_from_dict

BASE = {
    "formation": {"shape": "square"},
    "time": {"horizon": 30.0},
    "route": {"waypoints": [[0.0, 0.0], [10.0, 0.0], [20.0, 5.0]]},
}
FOUND = {"kind": "obstacle", "time": 6.0, "obstacle": {"type": "cylinder", "center": [12.0, 1.0], "radius": 0.3}}


def test_events_are_read_in_file_order_with_what_each_reveals():
    m = mission_from_dict(
        {
            **BASE,
            "events": [
                FOUND,
                {"kind": "dropout", "agent": 1, "time": 20.0},
                {"kind": "waypoint", "time": 5.0, "index": 2, "position": [20.0, 8.0]},
            ],
        }
    )
    assert [e.kind for e in m.events] == ["obstacle", "dropout", "waypoint"]
    assert m.events[0].obstacle == "events[0] (cylinder)" and m.events[1].duration == 2.0
    assert m.obstacle_names == () and m.truth.obstacle_names == ("events[0] (cylinder)",)
    assert m.known_at(4.9).waypoints[2].tolist() == [20.0, 5.0]
    assert m.known_at(5.0).waypoints[2].tolist() == [20.0, 8.0] and m.waypoints[2].tolist() == [20.0, 5.0]


@pytest.mark.parametrize(
    "event, match",
    [
        ({"kind": "wind", "time": 1.0}, r"events\[1\].kind: = 'wind': expected one of loss, dropout"),
        ({"kind": "loss", "agent": 9, "time": 1.0}, r"events\[1\].agent: = 9: expected an agent index in 0..3"),
        ({"kind": "loss", "time": 1.0}, r"events\[1\].agent: is required"),
        ({"kind": "loss", "agent": 0, "time": 31.0}, r"events\[1\].time: = 31.0 s is not before the horizon"),
        ({"kind": "loss", "agent": 0, "time": 0.0}, r"events\[1\].time: = 0.0 must be positive"),
        ({"kind": "loss", "agent": 0, "time": 1.0, "index": 1}, r"events\[1\].index: unknown key"),
        ({"kind": "dropout", "agent": 0, "time": 1.0, "duration": -1.0}, r"events\[1\].duration: = -1.0 must be"),
        ({"kind": "obstacle", "time": 2.0}, r"events\[1\].obstacle: is required"),
        ({"kind": "obstacle", "time": 2.0, "obstacle": {"type": "blob"}}, r"events\[1\].obstacle.type: = 'blob'"),
        ({**FOUND, "obstacle": {"type": "cylinder", "center": [1.0, 1.0]}}, r"events\[1\].obstacle.radius"),
        ({"kind": "waypoint", "time": 2.0, "index": 0, "position": [1.0, 1.0]}, r"events\[1\].index: = 0"),
        ({"kind": "waypoint", "time": 2.0, "index": 1, "position": [1.0]}, r"events\[1\].position: expected 2"),
        ({"kind": "waypoint", "time": 2.0, "index": 1, "position": [12.0, 1.0]}, r"events\[1\].position: .* from an"),
    ],
)
def test_a_bad_event_is_one_line_naming_its_key(event, match):
    with pytest.raises(MissionError, match=rf"^m.toml: {match}") as err:
        mission_from_dict({**BASE, "events": [FOUND, event]}, "m.toml")
    assert "\n" not in str(err.value)


def test_one_loss_or_dropout_a_flight():
    two = [{"kind": "loss", "agent": 0, "time": 5.0}, {"kind": "dropout", "agent": 1, "time": 6.0}]
    with pytest.raises(MissionError, match="one loss or dropout"):
        mission_from_dict({**BASE, "events": two}, "m.toml")
    with pytest.raises(MissionError, match="one loss or dropout"):
        mission_from_dict({**BASE, "events": two[:1], "failure": {"kind": "leader", "time": 3.0}}, "m.toml")
