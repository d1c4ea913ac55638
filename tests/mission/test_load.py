"""Mission loader validation, including hypothesis fuzzing (found cases kept as regressions)."""

import copy
import math

import numpy as np
import pytest
from conftest import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from rhf_opt.errors import FormationError, MissionError
from rhf_opt.mission import load_mission, mission_from_dict

BASE = {
    "name": "t",
    "formation": {"shape": "pentagon", "size": 1.2, "leaders": 3},
    "time": {"dt": 0.05, "horizon": 20.0},
    "route": {"waypoints": [[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]], "speed": 1.0},
}


@pytest.mark.parametrize("name", sorted(p.stem for p in (ROOT / "problems").glob("*.toml")))
def test_bundled_missions_load(name):
    m = load_mission(ROOT / "problems" / f"{name}.toml")
    assert m.description and m.n >= m.d + 1


def with_(path, value):
    data = copy.deepcopy(BASE)
    node = data
    *head, last = path
    for k in head:
        node = node.setdefault(k, {})
    node[last] = value
    return data


@pytest.mark.parametrize(
    "path, value, match",
    [
        (("formation", "shape"), "pentagn", "did you mean 'pentagon'"),
        (("formation", "leaders"), 2, "formation.leaders: = 2"),
        (("formation", "size"), -1.0, "formation.size: = -1.0 must be positive"),
        (("vehicle", "max_speed"), float("nan"), "vehicle.max_speed: = nan is not finite"),
        (("vehicle", "max_sped"), 1.0, "vehicle.max_sped: unknown key; did you mean 'max_speed'"),
        (("time", "dt"), 0.0, "time.dt: = 0.0 must be positive"),
        (("time", "horizon"), 0.1, "fewer than 10 steps"),
        (("route", "speed"), 5.0, "exceeds vehicle.max_speed"),
        (("route", "waypoints"), [[0.0, 0.0]], "at least 2 points"),
        (("route", "waypoints"), [[0.0, 0.0], [0.0, 0.0]], "coincide"),
        (("route", "waypoints"), [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], "formation's dimension"),
        (("route", "speed"), 0.1, "more than time.horizon"),
        (("maneuver", "kind"), "wobbly", "maneuver.kind"),
        (("reorganization", "switch_times"), [5.0, 3.0], "increase strictly"),
        (("objective", "clearence"), 1.0, "did you mean 'clearance'"),
        (("objective", "separation"), -1.0, "must not be negative"),
        (("formation", "nominal"), [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]], "give exactly one"),
    ],
)
def test_field_errors_name_the_key(path, value, match):
    with pytest.raises(MissionError, match=match):
        mission_from_dict(with_(path, value), "t.toml")


def test_nominal_and_obstacle_errors():
    data = copy.deepcopy(BASE)
    data["formation"] = {"nominal": [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]], "leaders": 3}
    with pytest.raises(MissionError, match="do not affinely span"):
        mission_from_dict(data)
    data = copy.deepcopy(BASE)
    data["obstacles"] = [{"type": "cylinder", "center": [5.0, 0.0], "radius": 0.5}]
    with pytest.raises(MissionError, match="waypoint 1 at \\[5.0, 0.0\\] is inside an obstacle"):
        mission_from_dict(data)
    data["obstacles"] = [{"type": "tree", "center": [9.0, 9.0]}]
    with pytest.raises(MissionError, match="obstacles\\[0\\].type"):
        mission_from_dict(data)


def test_unreadable_files(tmp_path):
    with pytest.raises(MissionError, match="cannot read"):
        load_mission(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[formation\nshape = 1")
    with pytest.raises(MissionError, match="not valid TOML"):
        load_mission(bad)


scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 50),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.floats(-10, 10), max_size=4),
)
FIELDS = [
    ("formation", "size"),
    ("formation", "leaders"),
    ("formation", "shape"),
    ("vehicle", "max_speed"),
    ("vehicle", "radius"),
    ("time", "dt"),
    ("time", "horizon"),
    ("route", "speed"),
    ("route", "waypoints"),
    ("maneuver", "transition"),
    ("reorganization", "max"),
    ("objective", "front"),
    ("control", "kp_leader"),
]


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(FIELDS), scalars)
def test_fuzz_mission_fields_fail_cleanly(path, value):
    """Any value in any field either loads into finite numbers or raises MissionError naming the key."""
    try:
        m = mission_from_dict(with_(path, value), "fuzz.toml")
    except MissionError as exc:
        assert path[-1] in str(exc) or path[0] in str(exc) or "fuzz.toml" in str(exc)
    else:
        assert math.isfinite(m.dt) and math.isfinite(m.vehicle.max_speed) and m.steps >= 10


# found by the fuzzer: kept as regressions
@pytest.mark.parametrize(
    "path, value, names",
    [
        (("formation", "leaders"), True, r"fuzz.toml: formation\.leaders"),
        (("route", "waypoints"), [1.0, 2.0], r"fuzz.toml: route\.waypoints"),
        (("time", "horizon"), float("inf"), r"fuzz.toml: time\.horizon"),
        (("formation", "shape"), 3, r"fuzz.toml: formation\.shape"),
    ],
)
def test_fuzz_regressions(path, value, names):
    """Each is one line naming the file and the key."""
    with pytest.raises((MissionError, FormationError), match=names) as err:
        mission_from_dict(with_(path, value), "fuzz.toml")
    assert "\n" not in str(err.value)


FOREST = {"seed": 1, "count": 3, "region": [[1.0, -3.0], [4.0, 3.0]], "radius": [0.1, 0.2]}


@pytest.mark.parametrize(
    "path, value, match",
    [
        (("maneuver", "keyframes"), [1, 2], r"maneuver.keyframes\[0\]: = 1: expected a table"),
        (("maneuver", "keyframes"), [{"t": 0.0, "A": [[0.0, 0.0], [0.0, 0.0]]}], "collapses the formation to a point"),
        (("maneuver", "transition"), 25.0, "maneuver.transition: = 25.0 s"),
        (("reorganization", "leaders"), 5, "reorganization.leaders: = 5: expected a list of leader sets"),
        (("forest",), {**FOREST, "radius": [0.1, 0.2, 0.3]}, r"forest.radius: = \[0.1, 0.2, 0.3\]"),
        (("forest",), {**FOREST, "radius": [0.3, 0.1]}, "0 < rmin <= rmax"),
        (("forest",), {**FOREST, "radius": [-0.3, 0.1]}, "0 < rmin <= rmax"),
        (("forest",), {**FOREST, "count": 100_000_000}, "forest.count: = 100000000 trees .* cannot fit"),
        (("vehicle", "max_accel"), 1e-9, "vehicle.max_accel: = 1e-09 is not a physical value"),
        (("vehicle", "radius"), 0.9, "two bodies do not fit between the closest slots"),
        (("time", "dt"), 1.9, "time.dt: = 1.9 s is too coarse"),
    ],
)
def test_physically_wrong_values_are_refused(path, value, match):
    with pytest.raises(MissionError, match=match):
        mission_from_dict(with_(path, value), "t.toml")


def test_non_utf8_mission_files_are_refused(tmp_path):
    (tmp_path / "latin1.toml").write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    (tmp_path / "binary.toml").write_bytes(bytes(range(256)))
    for name in ("latin1.toml", "binary.toml"):
        with pytest.raises(MissionError, match=f"{name}: not a UTF-8 text file"):
            load_mission(tmp_path / name)


def test_nearly_collinear_leaders_are_refused_by_their_gain():
    from rhf_opt import Formation, FormationError

    r = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1e-5], [3.0, 0.0], [1.0, 1.0]])
    with pytest.raises(FormationError, match="follower map's gain is .* 1 mm of leader error"):
        Formation.create(r, [0, 1, 2])
    assert np.linalg.norm(Formation.create(r, [0, 3, 4]).follower_map, 2) < 1e3


def test_a_scripted_failure_is_a_failure():
    from rhf_opt.mission import Failure, load_mission

    m = load_mission(ROOT / "problems" / "leader_failure.toml")
    assert isinstance(m.failure, Failure) and m.failure.kind == "leader" and m.failure.loses_agent
    assert load_mission(ROOT / "problems" / "hoop.toml").failure is None


GATED = {
    "name": "gated",
    "formation": {"shape": "square", "size": 1.2, "leaders": 3},
    "time": {"dt": 0.05, "horizon": 16.0},
    "route": {"waypoints": [[0.0, 0.0], [12.0, 0.0]], "speed": 1.2},
    "obstacles": [{"type": "gate", "center": [6.0, 0.0], "width": 1.4, "wall": 2.0}],
}


def test_safety_margin_and_scale_are_validated():
    with pytest.raises(MissionError, match="vehicle.safety_margin"):
        mission_from_dict(dict(GATED, vehicle={"safety_margin": -0.1}))
    with pytest.raises(MissionError, match="vehicle.safety_margin"):  # the nominal shape itself would violate it
        mission_from_dict(dict(GATED, vehicle={"safety_margin": 1.0}))
    with pytest.raises(MissionError, match="maneuver.scale"):
        mission_from_dict(dict(GATED, maneuver={"scale": [1.2, 1.5]}))
    m = mission_from_dict(dict(GATED, vehicle={"safety_margin": 0.3}, maneuver={"scale": [0.6, 1.2]}))
    assert m.vehicle.safety_margin == 0.3 and m.scale == (0.6, 1.2)


def test_horizon_check_agrees_with_the_initial_timing():
    # 24 m at 1.2 m/s is 20 s of cruise, but starting and stopping at rest takes 1.5x on a lone leg
    doc = dict(
        GATED,
        route={"waypoints": [[0.0, 0.0], [24.0, 0.0]], "speed": 1.2},
        time={"dt": 0.05, "horizon": 25.0},
        obstacles=[],
    )
    with pytest.raises(MissionError, match="starting and stopping at rest, it takes 30.0 s"):
        mission_from_dict(doc)


def test_absurd_angles_are_refused():
    doc = copy.deepcopy(BASE)
    doc["formation"]["rotate_deg"] = 1e300
    with pytest.raises(MissionError, match=r"formation.rotate_deg: = 1e\+300 degrees: expected an angle"):
        mission_from_dict(doc)
    doc = copy.deepcopy(BASE)
    doc["obstacles"] = [{"type": "box", "center": [2.5, 3.0], "size": [0.5, 0.5], "yaw_deg": 720.0}]
    with pytest.raises(MissionError, match=r"obstacles\[0\].yaw_deg: = 720.0 degrees"):
        mission_from_dict(doc)


def test_a_formation_that_cannot_fly_its_route_is_refused_with_the_reason():
    doc = copy.deepcopy(BASE)
    doc["formation"]["size"] = 1e5  # a 1e5 m pentagon on a 10 m route with a right-angle turn
    with pytest.raises(MissionError, match="formation.size: the formation .* cannot turn with its route"):
        mission_from_dict(doc)
    doc = copy.deepcopy(BASE)
    doc["formation"] = {"shape": "pyramid", "size": 2.0, "leaders": 4}
    doc["route"] = {"waypoints": [[0.0, 0.0, 1.0], [5.0, 0.0, 1.0]], "speed": 1.0}
    doc["maneuver"] = {"optimize_shape": False}  # the nominal pyramid: 1.41 m tall, with bodies and margins 1.85 m
    doc["bounds"] = {"floor": 0.0, "ceiling": 1.6}
    with pytest.raises(MissionError, match="formation.size: the formation needs .* between floor and ceiling"):
        mission_from_dict(doc)
    doc["bounds"] = {"floor": 0.0, "ceiling": 3.0}
    assert mission_from_dict(doc).d == 3


def test_a_dropouts_default_length_is_one_number_for_the_api_and_the_file(small_mission):
    import copy

    from conftest import SMALL_MISSION

    from rhf_opt.mission import Failure, mission_from_dict

    doc = copy.deepcopy(SMALL_MISSION) | {"failure": {"kind": "dropout", "time": 3.0, "agent": 1}}
    assert mission_from_dict(doc).failure.duration == Failure("dropout", 1, 3.0).duration == 2.0
