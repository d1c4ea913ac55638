"""The report page's data and file: frames and roles as flown, obstacles drawn on their surfaces,
bounded for any swarm, self-contained, refused or kept as every output is (browser checks:
test_report_browser.py)."""

from __future__ import annotations

import json
import re
import shutil

import jax.numpy as jnp
import numpy as np
import pytest
from _report_runs import planar_run, pyramid_run
from hypothesis import given
from hypothesis import strategies as st

from rhf_opt.cli import main
from rhf_opt.geometry import named_shape
from rhf_opt.interop._output import write_json
from rhf_opt.interop.report import REPORT, report
from rhf_opt.interop.report._page import report_html
from rhf_opt.interop.report._panel import MIN_FRAMES, frame_indices, panel_data, shape_edges
from rhf_opt.mission import signed_distance


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    return planar_run(tmp_path_factory.mktemp("planar"))


@pytest.fixture(scope="module")
def pyramid(tmp_path_factory):
    return pyramid_run(tmp_path_factory.mktemp("pyramid"))


def _payload(html: str) -> dict:
    return json.loads(re.search(r'<script type="application/json" id="rhf-data">(.*?)</script>', html, re.S)[1])


@given(st.integers(2, 20_000), st.integers(1, 600))
def test_frames_are_evenly_spread_bounded_and_keep_both_ends(steps, n):
    keep = frame_indices(steps, n)
    assert keep[0] == 0 and keep[-1] == steps - 1
    assert np.all(np.diff(keep) > 0)
    assert len(keep) <= max(MIN_FRAMES, 100_000 // n) and len(keep) <= steps
    assert len(keep) == steps or len(keep) >= min(steps, MIN_FRAMES)


def test_the_shape_outline_is_the_nominal_hull():
    assert len(shape_edges(named_shape("pentagon"))) == 5  # a pentagon's five sides
    assert len(shape_edges(named_shape("pyramid"))) == 8  # a square pyramid: 4 base + 4 slant edges
    flat = np.c_[named_shape("pentagon"), np.zeros(5)]  # a planar shape in 3D has no hull to draw
    assert shape_edges(flat) == []


@pytest.mark.parametrize("which", ["planar", "pyramid"])
def test_frames_hold_the_flown_positions_and_roles(which, request):
    run = request.getfixturevalue(which)
    p = panel_data("fixed", run)
    data, d = run.trajectories, run.mission.d
    t = np.asarray(p["t"])
    k = np.searchsorted(data["t"], t - 1e-9)
    np.testing.assert_allclose(np.asarray(p["positions"]), data["positions"][k][..., :d], atol=5e-4)
    # each frame's leaders as the run's trajectories.csv records them, one change per leader switch
    starts = [c["frame"] for c in p["changes"]]
    for f in range(len(t)):
        c = p["changes"][np.searchsorted(starts, f, side="right") - 1]
        assert c["leaders"] == np.flatnonzero(data["leader"][k[f]]).tolist()
        assert c["slots"] == data["slots"][k[f]].tolist()
    assert len(p["timeline"]["segments"]) == 3
    assert p["timeline"]["switches_s"] == pytest.approx(np.asarray(run.plan.switch_times))
    assert [tr["name"] for tr in p["traces"]["paths"]] == [f"drone {i}" for i in range(run.mission.n)]


def test_obstacles_are_drawn_on_their_surfaces(pyramid):
    """Every vertex of every drawn obstacle lies on that obstacle's surface (to the mm rounding)."""
    world = panel_data("fixed", pyramid)["traces"]["world"]
    meshes = [tr for tr in world if tr["type"] == "mesh3d"]
    assert {tr["name"].split()[0] for tr in meshes} == {"cylinders", "spheres", "boxes", "hoops"}
    env = pyramid.mission.environment
    for tr in meshes:
        v = np.c_[tr["x"], tr["y"], tr["z"]]
        inside = v[:, 2] > env.bounds[0] + 1e-3  # a cylinder's cap may sit on the floor
        dist = np.asarray(signed_distance(env, jnp.asarray(v)))[inside]
        assert np.abs(dist).max() < 2e-3, tr["name"]
        assert max(tr["i"] + tr["j"] + tr["k"]) < len(v)


def test_the_planar_page_draws_discs_and_lists_the_violations(planar):
    p = panel_data("fixed", planar)
    assert [tr["name"] for tr in p["traces"]["world"]] == ["cylinders (1)", "route and waypoints"]
    disc = p["traces"]["world"][0]
    xy = np.c_[disc["x"], disc["y"]][[x is not None for x in disc["x"]]].astype(float)
    np.testing.assert_allclose(np.linalg.norm(xy - [2.0, 0.55], axis=1), 0.2, atol=1e-3)
    v = p["timeline"]["violations"]
    assert v and len(v) == len(planar.metrics["violations"]) and 4 in v[0]["agents"]


def test_the_page_is_self_contained(planar):
    html = report_html("t", "d", [("fixed", planar)])
    assert not re.search(r"<(script|link|img|iframe)[^>]*\b(src|href)\s*=", html)
    assert "<\\/" not in html.split('id="rhf-data">')[0][-100:]  # the payload escapes "</"
    payload = _payload(html)
    assert payload["panels"][0]["n"] == 5


def test_a_large_swarm_page_stays_bounded(planar, monkeypatch):
    """500 drones for 4000 steps: frames and paths shrink to the budgets, the page to a few MB."""
    n, steps = 500, 4000
    rng = np.random.default_rng(0)
    data = {
        "t": np.arange(steps) * 0.05,
        "positions": np.cumsum(rng.normal(0, 0.01, (steps, n, 3)), 0),
        "leader": np.tile(np.arange(n) < 4, (steps, 1)),
        "slots": np.tile(np.arange(n), (steps, 1)),
    }
    mission = planar.mission
    monkeypatch.setattr(type(mission), "n", property(lambda self: n))
    big = planar._replace(trajectories=data)
    p = panel_data("fixed", big)
    assert len(p["t"]) * n <= 100_000 and sum(len(tr["x"]) for tr in p["traces"]["paths"]) <= 50_000
    assert len(report_html("t", "d", [("fixed", big)])) < 20e6


def test_report_writes_beside_the_run_and_keeps_an_existing_page(planar, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(planar.path, run)
    assert main(["report", str(run)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["file"] == str(run / REPORT) and info["panels"] == 1 and info["bytes"] > 1e6
    (run / REPORT).write_text("mine")
    assert main(["report", str(run)]) == 2
    err = capsys.readouterr().err
    assert "exists; pass --force" in err and len(err.strip().splitlines()) == 1
    assert (run / REPORT).read_text() == "mine"
    assert main(["report", str(run), "--force", "--out", str(tmp_path / "pages" / "a.html")]) == 0
    assert (tmp_path / "pages" / "a.html").stat().st_size > 1e6 and (run / REPORT).read_text() == "mine"
    assert main(["report", str(run), "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err


def test_a_damaged_run_folder_is_refused(planar, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(planar.path, run)
    csv = run / "trajectories.csv"
    csv.write_text(csv.read_text().replace("\n0.0000,0,", "\n0.0000,1,", 1))
    assert main(["report", str(run)]) == 2
    err = capsys.readouterr().err
    assert "trajectories.csv" in err and len(err.strip().splitlines()) == 1 and not (run / REPORT).exists()


def test_a_compare_folder_shows_its_methods_side_by_side(planar, tmp_path, capsys):
    root = tmp_path / "cmp"
    for m in ("fixed", "optimized"):
        shutil.copytree(planar.path, root / m)
    write_json(root / "compare.json", {"mission": "run_small", "methods": {"fixed": {}, "optimized": {}}})
    info = report(root)
    assert info["panels"] == 2
    page = _payload((root / REPORT).read_text())
    assert [p["label"] for p in page["panels"]] == ["fixed", "optimized"]
    write_json(root / "compare.json", {"methods": []})
    assert main(["report", str(root), "--force"]) == 2
    assert "compare.json: methods = []" in capsys.readouterr().err
