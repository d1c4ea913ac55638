"""Map files read as written: what a file says of itself is checked, never trusted or guessed at,
and every damaged or misleading file is one line naming it."""

from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh

from rhf_opt.errors import MissionError
from rhf_opt.mission import _triangles as triangles
from rhf_opt.mission import mission_from_dict
from rhf_opt.mission._triangles import TriangleSet, split_edges

EXTENT2 = [[-1.0, -2.0], [7.0, 3.0]]
EXTENT3 = [[-1.0, -2.0, 0.0], [7.0, 3.0, 3.0]]


def _load(entry, d=2):
    return mission_from_dict(
        {
            "name": "maps",
            "formation": {"shape": "pentagon" if d == 2 else "pyramid", "size": 0.8, "leaders": d + 1},
            "time": {"dt": 0.05, "horizon": 20.0},
            "route": {"waypoints": [[0.0, 0.0, 1.0][:d], [6.0, 0.0, 1.0][:d]], "speed": 1.0},
            "obstacles": [{"type": "map", "extent": EXTENT2 if d == 2 else EXTENT3, **entry}],
        }
    )


def _refused(entry, pattern, d=2):
    with pytest.raises(MissionError, match=pattern) as err:
        _load(entry, d)
    assert "\n" not in str(err.value)
    return str(err.value)


def _pcd(path, fields: str, rows: np.ndarray):
    n = len(rows)
    k = len(fields.split())
    path.write_text(
        "# .PCD v0.7\nVERSION 0.7\n"
        f"FIELDS {fields}\nSIZE {' '.join(['4'] * k)}\nTYPE {' '.join(['F'] * k)}\nCOUNT {' '.join(['1'] * k)}\n"
        f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA ascii\n"
        + "\n".join(" ".join(f"{v:.3f}" for v in r) for r in rows)
        + "\n"
    )
    return path


@pytest.mark.parametrize("fields", ["x z", "y z intensity", "z x"])
def test_a_pcd_without_the_fields_the_mission_needs_is_refused(tmp_path, fields):
    f = _pcd(tmp_path / "c.pcd", fields, np.full((5, len(fields.split())), 3.0))
    _refused({"file": str(f)}, rf"c.pcd has FIELDS {fields}, without (x|y) \(a 2D mission reads x, y by name\)")


def test_a_pcd_is_read_by_field_name_whatever_their_order(tmp_path):
    rows = np.array([[1.0, 3.0, 2.0, 7.0], [1.5, 3.0, 2.5, 7.0]])  # z, x, y, intensity
    f = _pcd(tmp_path / "c.pcd", "z x y intensity", rows)
    (m,) = _load({"file": str(f)}, d=3).maps
    assert np.allclose(np.sort(m.points, axis=0), [[3.0, 2.0, 1.0], [3.0, 2.5, 1.5]])


def _ascii_ply(path, declared: int, rows: int):
    pts = np.column_stack([np.linspace(2, 4, rows), np.full(rows, 2.0), np.zeros(rows)])
    path.write_text(
        f"ply\nformat ascii 1.0\nelement vertex {declared}\nproperty float x\nproperty float y\nproperty float z\n"
        "end_header\n" + "\n".join(" ".join(map(str, p)) for p in pts) + "\n"
    )
    return path


@pytest.mark.parametrize(("declared", "rows"), [(10, 1065), (1565, 1065)])
def test_an_ascii_ply_whose_header_counts_lie_is_refused(tmp_path, declared, rows):
    f = _ascii_ply(tmp_path / "c.ply", declared, rows)
    _refused(
        {"file": str(f)}, rf"c.ply: the header declares {declared} vertex \({declared} rows\), the file has {rows}$"
    )


def test_an_honest_ascii_ply_is_read_whole(tmp_path):
    (m,) = _load({"file": str(_ascii_ply(tmp_path / "c.ply", 50, 50))}).maps
    assert len(m.points) == 50


def test_damaged_arrays_are_one_line_each(tmp_path):
    structured = np.zeros(4, dtype=[("x", "f8"), ("y", "f8")])
    np.save(tmp_path / "s.npy", structured)
    _refused({"file": str(tmp_path / "s.npy")}, r"s.npy is a structured array \(fields x, y\)")
    np.save(tmp_path / "c.npy", np.ones((4, 2)) * (1 + 2j))
    _refused({"file": str(tmp_path / "c.npy")}, r"c.npy holds complex128 values, expected real numbers")
    (tmp_path / "e.xyz").write_text("# nothing\n")
    _refused({"file": str(tmp_path / "e.xyz")}, r"e.xyz holds no points")
    occ = np.zeros((10, 10), bool)
    occ[5, 5] = True
    for res, pattern in (("abc", r"resolution = 'abc'"), (np.array([0.1, 5.0]), r"resolution = \[0.1, 5.0\]")):
        np.savez(tmp_path / "g.npz", occupancy=occ, origin=np.zeros(2), resolution=res)
        _refused({"file": str(tmp_path / "g.npz")}, pattern + ", expected one positive number")
    np.savez(tmp_path / "n.npz", occupancy=np.full((10, 10), np.nan), origin=np.zeros(2), resolution=0.5)
    _refused({"file": str(tmp_path / "n.npz")}, r"occupancy must hold 0/1 or true/false cells")


def test_a_mesh_with_a_nan_vertex_is_refused(tmp_path):
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    _refused({"file": str(tmp_path / "m.obj")}, r"m.obj: (vertex|point) \d is \[", d=3)


def test_a_fine_mesh_resolution_is_a_one_line_refusal_and_the_split_stays_within_memory(tmp_path, monkeypatch):
    box = trimesh.creation.box(extents=(0.5, 0.5, 2.0))
    box.apply_translation([3.0, 2.2, 1.0])
    box.export(tmp_path / "box.obj")
    _refused({"file": str(box_path := tmp_path / "box.obj"), "resolution": 0.005}, r"more than 1 GB; resolution", d=3)
    assert box_path.is_file()
    # a 100 x 100 m floor split at 5 mm would be 10^9 triangles: the edge grows to keep the cap
    monkeypatch.setattr(triangles, "MAX_TRIANGLES", 100_000)
    floor = trimesh.creation.box(extents=(100.0, 100.0, 0.1))
    coarse, fine = split_edges(np.asarray(floor.vertices), np.asarray(floor.faces), 0.005, 2.0)
    assert fine > 0.005 and coarse >= fine
    tri = TriangleSet.create(np.asarray(floor.vertices), np.asarray(floor.faces), coarse, fine, solid=True)
    assert len(tri.fine_tree.data) <= 100_000
    p = np.array([[0.0, 0.0, 0.3], [10.0, -20.0, -0.45], [0.0, 0.0, 0.0]])
    assert tri.distance(p, 2.0) == pytest.approx([0.25, 0.4, -0.05], abs=1e-9)


def test_a_directory_or_a_pipe_is_not_a_missing_file(tmp_path):
    (tmp_path / "x.ply").mkdir()
    _refused({"file": str(tmp_path / "x.ply")}, r"x.ply is a directory, not a map file")
    os.mkfifo(tmp_path / "p.xyz")
    _refused({"file": str(tmp_path / "p.xyz")}, r"p.xyz is not a regular file")
    _refused({"file": str(tmp_path / "gone.xyz")}, r"gone.xyz does not exist")


@pytest.mark.parametrize("key", ["center", "radius", "size", "width"])
def test_a_map_with_another_obstacle_types_key_is_refused(tmp_path, key):
    np.save(tmp_path / "c.npy", np.array([[3.0, 2.0], [3.0, 2.5]]))
    _refused({"file": str(tmp_path / "c.npy"), key: 1.0}, rf"obstacles\[0\]\.{key}: unknown key")


def test_a_sphere_with_a_maps_key_is_refused():
    with pytest.raises(MissionError, match=r"obstacles\[0\]\.resolution: unknown key"):
        mission_from_dict(
            {
                "name": "s",
                "formation": {"shape": "pentagon", "size": 0.8, "leaders": 3},
                "time": {"dt": 0.05, "horizon": 20.0},
                "route": {"waypoints": [[0.0, 0.0], [6.0, 0.0]], "speed": 1.0},
                "obstacles": [{"type": "sphere", "center": [3.0, 2.0], "radius": 0.3, "resolution": 0.1}],
            }
        )


def test_a_scan_too_fine_to_hold_is_refused_before_sampling_with_the_spacing_that_fits():
    from rhf_opt.mission._scan import scan_points

    m = mission_from_dict(
        {
            "name": "block",
            "formation": {"shape": "pyramid", "size": 0.8, "leaders": 4},
            "time": {"dt": 0.05, "horizon": 30.0},
            "route": {"waypoints": [[0.0, 0.0, 1.0], [16.0, 0.0, 1.0]], "speed": 1.0},
            "obstacles": [{"type": "box", "center": [8.0, 8.0, 2.5], "size": [10.0, 10.0, 5.0]}],
        }
    )
    with pytest.raises(
        MissionError, match=r"spacing = 0.001 m: .* about 4e\+08 points, .*; spacing = 0.0045. m would fit"
    ):
        scan_points(m, spacing=0.001)
    assert len(scan_points(m, spacing=0.5)) > 1000


def test_a_damaged_npz_is_one_line(tmp_path):
    """Found by fuzz_cli: an npz is a zip, and a cut or garbled one raised zipfile's own errors."""
    occ = np.zeros((20, 20), bool)
    occ[10, 10] = True
    np.savez(tmp_path / "g.npz", occupancy=occ, origin=np.zeros(2), resolution=0.2)
    data = (tmp_path / "g.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    _refused({"file": str(tmp_path / "cut.npz")}, r"cut.npz as an occupancy grid")
    raw = bytearray(data)
    raw[len(raw) // 3] ^= 0xFF  # inside occupancy.npy: its CRC no longer matches
    (tmp_path / "crc.npz").write_bytes(bytes(raw))
    _refused({"file": str(tmp_path / "crc.npz")}, r"crc.npz")
