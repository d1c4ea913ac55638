"""The fly scripts check every file they would send before anything flies, --dry-run included."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rhf_opt.interop.export import export_crazyswarm2, export_px4


@pytest.fixture(scope="module")
def exports(run_folder, tmp_path_factory):
    root = tmp_path_factory.mktemp("exports")
    export_crazyswarm2(run_folder, root / "cs", pieces=2, tolerance=0.001)  # chunks: several files per drone
    export_px4(run_folder, root / "px4")
    return root


def _fly(folder, *args):
    script = "fly_crazyswarm2.py" if (folder / "fly_crazyswarm2.py").exists() else "fly_px4.py"
    # an empty environment of modules: the script needs neither rhf-opt nor NumPy
    return subprocess.run(
        [sys.executable, "-I", str(folder / script), *args], capture_output=True, text=True, cwd=folder.parent
    )


def _copy(exports, name, tmp_path):
    import shutil

    return shutil.copytree(exports / name, tmp_path / name)


@pytest.mark.parametrize("name", ["cs", "px4"])
def test_a_whole_export_passes_its_dry_run(exports, name):
    proc = _fly(exports / name, "--dry-run")
    assert proc.returncode == 0, proc.stderr
    assert "every file checked" in proc.stdout


def test_a_deleted_chunk_or_a_nan_coefficient_fails_the_dry_run(exports, tmp_path):
    cs = _copy(exports, "cs", tmp_path)
    chunk = sorted(cs.glob("drone_0_*.csv"))[-1]
    text = chunk.read_text()
    chunk.unlink()
    proc = _fly(cs, "--dry-run")
    assert proc.returncode == 2 and f"{chunk.name}: cannot read" in proc.stderr and "Traceback" not in proc.stderr
    lines = text.splitlines()
    row = lines[1].split(",")
    row[3] = "nan"
    chunk.write_text("\n".join([lines[0], ",".join(row), *lines[2:]]) + "\n")
    proc = _fly(cs, "--dry-run")
    assert proc.returncode == 2 and "not the file the export wrote and checked" in proc.stderr


def test_a_real_flight_without_crazyflie_py_is_one_line(exports):
    proc = _fly(exports / "cs")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "needs crazyflie_py" in proc.stderr


def test_a_nan_setpoint_a_cut_file_or_a_missing_spawn_file_fails_the_dry_run(exports, tmp_path):
    px4 = _copy(exports, "px4", tmp_path)
    meta = json.loads((px4 / "export.json").read_text())
    path = px4 / meta["drones"][1]["file"]
    lines = path.read_text().splitlines()
    proc = _fly(px4, "--dry-run", "--spawn", str(tmp_path / "spawn.json"))
    assert proc.returncode == 2 and "--spawn" in proc.stderr and "cannot read" in proc.stderr
    (tmp_path / "spawn.json").write_text(json.dumps([[0, 0, 0]] * (len(meta["drones"]) - 1)))
    proc = _fly(px4, "--dry-run", "--spawn", str(tmp_path / "spawn.json"))
    assert proc.returncode == 2 and f"a list of {len(meta['drones'])} [north, east, down]" in proc.stderr
    path.write_text("\n".join(lines[: len(lines) // 2]) + "\n")
    proc = _fly(px4, "--dry-run")
    assert proc.returncode == 2 and "not the file the export wrote and checked" in proc.stderr
    row = lines[5].split(",")
    row[2] = "nan"
    path.write_text("\n".join([*lines[:5], ",".join(row), *lines[6:]]) + "\n")
    proc = _fly(px4, "--dry-run")
    assert proc.returncode == 2 and proc.stderr.startswith("fly_px4.py: error: ")
