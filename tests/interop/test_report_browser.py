"""The report page in a real browser (headless Chromium, the network off): it draws without
console errors or requests, its slider moves the drones to the flown positions and recolours the
leaders, its violation list moves the slider to each violation, its screenshot shows the drones.

Needs Debian's chromium and chromium-driver (.ci/run installs them) and selenium (the test extra)."""

from __future__ import annotations

import io

import numpy as np
import pytest
from _report_runs import planar_run, pyramid_run

from rhf_opt.interop.report import REPORT, report
from rhf_opt.interop.report._panel import FOLLOWER, HIGHLIGHT, LEADER

_browser = pytest.importorskip("_browser", reason="scripts/_browser.py")
pytestmark = pytest.mark.skipif(_browser.available() is not None, reason=str(_browser.available()))

PLOT = "document.querySelector('#panel-0 .plot')"


@pytest.fixture(scope="module")
def driver():
    with _browser.browser() as d:
        yield d


@pytest.fixture(scope="module", params=["planar", "pyramid"])
def page(request, tmp_path_factory, driver):
    run = (planar_run if request.param == "planar" else pyramid_run)(tmp_path_factory.mktemp(request.param))
    report(run.path)
    loaded = _browser.open_report(driver, run.path / REPORT)
    return run, loaded


def _drawn(driver):
    """The drones as drawn: positions (n, d) and marker colours."""
    x, y, z, colors = driver.execute_script(
        f"const t = {PLOT}.data.find(t => t.name.startsWith('drones'));return [t.x, t.y, t.z || null, t.marker.color];"
    )
    return np.c_[x, y] if z is None else np.c_[x, y, z], colors


def _slide(driver, frame: int) -> None:
    driver.execute_script(
        "const s = document.querySelector('#panel-0 .slider'); s.value = arguments[0];"
        "s.dispatchEvent(new Event('input'));",
        frame,
    )


def test_the_page_draws_offline_without_errors(page, driver):
    run, loaded = page
    assert loaded["errors"] == [] and loaded["requests"] == []
    names = driver.execute_script(f"return {PLOT}.data.map(t => t.name)")
    assert [n for n in names if n.startswith("drone ")] == [f"drone {i}" for i in range(run.mission.n)]
    kinds = {"cylinders", "spheres", "boxes", "hoops"} if run.mission.d == 3 else {"cylinders"}
    assert kinds <= {n.split()[0] for n in names}


def test_the_slider_moves_the_drones_to_a_switch_and_recolours_the_new_leaders(page, driver):
    run, _ = page
    data = run.trajectories
    for s in np.asarray(run.plan.switch_times):
        k = int(np.searchsorted(data["t"], s + 0.5))  # just after the switch: the new leaders lead
        frame = driver.execute_script("return window.rhfReport.frameAt(0, arguments[0])", float(data["t"][k]))
        _slide(driver, frame)
        t = driver.execute_script(f"return {PLOT}.parentNode.querySelector('.clock').textContent")
        assert t == f"t = {data['t'][k]:.2f} s"
        pos, colors = _drawn(driver)
        np.testing.assert_allclose(pos, data["positions"][k][:, : run.mission.d], atol=1e-3)
        assert colors == [LEADER if lead else FOLLOWER for lead in data["leader"][k]]
    assert driver.execute_script("return window.rhfReport.panels[0].frame") == frame


def test_a_violation_moves_the_slider_to_its_time_and_highlights_who(page, driver):
    run, _ = page
    violations = run.metrics["violations"]
    buttons = driver.find_elements("css selector", "#panel-0 .violation")
    assert len(buttons) == min(len(violations), 200)
    assert violations or run.mission.d == 3  # the planar run flies into its post; the pyramid clears all
    if not violations:
        return
    v = violations[-1]
    buttons[len(buttons) - 1].click()
    frame = driver.execute_script("return window.rhfReport.panels[0].frame")
    t = driver.execute_script("return window.rhfReport.frameAt(0, arguments[0])", v["time_s"])
    assert frame == t and "selected" in buttons[-1].get_attribute("class")
    _, colors = _drawn(driver)
    assert [i for i, c in enumerate(colors) if c == HIGHLIGHT] == v["agents"]


def test_the_screenshot_shows_the_drones(page, driver):
    from PIL import Image

    _slide(driver, 0)
    driver.execute_script("document.querySelector('#panel-0').scrollIntoView()")
    shot = np.asarray(Image.open(io.BytesIO(driver.get_screenshot_as_png())).convert("RGB")).astype(int)
    for color in (LEADER, FOLLOWER):
        rgb = np.array([int(color[i : i + 2], 16) for i in (1, 3, 5)])
        near = np.abs(shot - rgb).sum(-1) < 40
        assert near.sum() > 20, color
    assert shot.std() > 10  # not blank
