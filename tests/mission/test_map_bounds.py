"""Every map kind's hard clearance is a bound: never more than the true distance to what the file
defines (a mesh's triangles, a cloud's points, a grid's occupied cells)."""

from __future__ import annotations

import io

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from rhf_opt.errors import MissionError
from rhf_opt.mission import mission_from_dict
from rhf_opt.mission._map import obstacle_map, place
from rhf_opt.mission._map_files import MapData, read_map
from rhf_opt.mission._triangles import point_triangle_distance


def _box_distance(p, centre, half, turn):
    """Signed distance from points p (K, 3) to a box (turned by ``turn`` about z): the truth."""
    c, s = np.cos(turn), np.sin(turn)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    q = np.abs((p - centre) @ rot) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    return outside + np.minimum(q.max(axis=1), 0.0)


def _mesh_map(mesh, resolution, d=3, exact_within=2.0):
    data = MapData(np.asarray(mesh.vertices), "mesh", 0.0, np.asarray(mesh.faces), bool(mesh.is_watertight))
    points, tri, solid = place(data, d, np.zeros(d), 0.0, None, "m")
    return obstacle_map(
        "m", "m", "mesh", points, 0.0, resolution, 0.0, None, tri, solid=solid, exact_within=exact_within
    )


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.tuples(st.floats(0.02, 3.0), st.floats(0.02, 3.0), st.floats(0.02, 4.0)),
    st.floats(0.0, 3.1416),
    st.sampled_from([0.05, 0.5, 2.0, 10.0]),
)
def test_a_box_meshs_clearance_never_exceeds_the_true_distance(seed, size, turn, resolution):
    """Boxes from thin posts to blocks, turned, at every resolution: reported <= true, and exact
    (to rounding) wherever the true distance is below the exact range."""
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-2, 2, 3)
    half = np.asarray(size) / 2
    mesh = trimesh.creation.box(extents=size)
    c, s = np.cos(turn), np.sin(turn)
    mesh.apply_transform(np.array([[c, -s, 0, centre[0]], [s, c, 0, centre[1]], [0, 0, 1, centre[2]], [0, 0, 0, 1]]))
    m = _mesh_map(mesh, resolution)
    p = centre + rng.normal(0, 1, (300, 3)) * np.r_[half + 0.5]
    true = _box_distance(p, centre, half, turn)
    read = m.distance(p)
    assert np.all(read <= true + 1e-9)
    near = true < m.exact_within
    assert np.allclose(read[near], true[near], atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_point_triangle_distance_against_a_fine_sampling(seed):
    """Slanted, thin and degenerate triangles: the exact distance lies between the nearest of a
    fine barycentric sampling and that less the sampling's covering radius."""
    rng = np.random.default_rng(seed)
    tri = rng.normal(0, 1, (3, 3))
    if seed % 5 == 0:  # a segment (two corners together) or a sliver
        tri[2] = tri[1] + rng.normal(0, 1e-9 if seed % 10 == 0 else 1e-3, 3)
    p = rng.normal(0, 2, (50, 3))
    k = 120
    i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
    keep = i + j <= k
    w = np.stack([i[keep], j[keep], k - i[keep] - j[keep]], axis=1) / k
    samples = w @ tri
    sampled = np.linalg.norm(p[:, None] - samples[None], axis=2).min(axis=1)
    cover = np.linalg.norm(tri - np.roll(tri, 1, axis=0), axis=1).max() / k
    exact = point_triangle_distance(p, np.broadcast_to(tri, (len(p), 3, 3)))
    assert np.all(exact <= sampled + 1e-12)
    assert np.all(exact >= sampled - cover - 1e-12)


def test_the_post_mesh_a_body_sat_inside_is_a_collision(tmp_path):
    """The 0.2 x 0.2 x 3.25 m post as an .obj at resolution 2 (surface sampling missed it): a body
    centred 0.02 m inside a face reads inside, at the exact depth."""
    post = trimesh.creation.box(extents=(0.2, 0.2, 3.25))
    post.apply_translation([5.0, 0.0, 1.625])
    post.export(tmp_path / "post.obj")
    m = mission_from_dict(
        {
            "name": "post",
            "formation": {"shape": "pyramid", "size": 0.8, "leaders": 4},
            "time": {"dt": 0.05, "horizon": 20.0},
            "route": {"waypoints": [[0.0, 2.0, 1.0], [9.0, 2.0, 1.0]], "speed": 1.0},
            "obstacles": [
                {
                    "type": "map",
                    "file": str(tmp_path / "post.obj"),
                    "resolution": 2.0,
                    "extent": [[0, -3, 0], [9, 4, 4]],
                }
            ],
        }
    )
    (mesh,) = m.maps
    probe = np.array([[5.08, 0.0, 1.0], [5.3, 0.0, 1.0], [5.0, 0.4, 3.5]])
    assert mesh.distance(probe) == pytest.approx([-0.02, 0.2, np.hypot(0.3, 0.25)], abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([2, 3]))
def test_a_clouds_clearance_is_the_distance_to_its_nearest_point(seed, d):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1, 1, (int(rng.integers(1, 200)), d))
    m = obstacle_map("c", "c", "points", pts, 0.0, 0.1, 0.0)
    p = rng.uniform(-2, 2, (100, d))
    true = np.linalg.norm(p[:, None] - pts[None], axis=2).min(axis=1)
    assert np.allclose(m.distance(p), true, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([2, 3]), st.floats(0.05, 1.0))
def test_an_occupancy_grids_clearance_never_exceeds_the_distance_to_its_cells(seed, d, res):
    """The grid's obstacle is the union of its occupied cells (boxes of side ``resolution``)."""
    rng = np.random.default_rng(seed)
    occ = rng.random((6,) * d) < 0.15
    occ.flat[0] = True
    origin = rng.uniform(-1, 1, d)
    buf = io.BytesIO()
    np.savez(buf, occupancy=occ, origin=origin, resolution=res)
    data = read_map(buf.getvalue(), "g.npz", "g", d)
    m = obstacle_map("g", "g", "occupancy", data.points, data.slack, res, 0.0)
    p = origin + rng.uniform(-1, 7, (200, d)) * res
    lo = origin + np.argwhere(occ) * res
    gap = np.maximum(np.maximum(lo[None] - p[:, None], p[:, None] - (lo[None] + res)), 0.0)
    true = np.linalg.norm(gap, axis=2).min(axis=1)
    assert np.all(m.distance(p) <= true + 1e-12)


def test_a_meshs_triangles_crossing_z_range_are_kept_whole_and_a_cropped_solid_is_a_surface():
    mesh = trimesh.creation.box(extents=(1.0, 1.0, 4.0))
    data = MapData(np.asarray(mesh.vertices), "mesh", 0.0, np.asarray(mesh.faces), True)
    points, tri, solid = place(data, 3, np.zeros(3), 0.0, [1.0, 1.5], "m")
    assert not solid and len(tri) == 8  # the four walls' triangles reach across z in [1, 1.5]
    with pytest.raises(MissionError, match=r"m: no triangle reaches into z_range = \[5.0, 6.0\]"):
        place(data, 3, np.zeros(3), 0.0, [5.0, 6.0], "m")


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([0.1, 0.3]))
def test_the_grid_never_reads_a_point_farther_from_a_mesh_than_it_is(seed, resolution):
    from rhf_opt.mission._grid import distance_grid, grid_distance

    rng = np.random.default_rng(seed)
    size = rng.uniform(0.1, 1.5, 3)
    mesh = trimesh.creation.box(extents=size)
    mesh.apply_translation(rng.uniform(0.5, 1.5, 3))
    m = _mesh_map(mesh, resolution)
    grid, origin, step = distance_grid([m], np.zeros(3) - 0.5, np.full(3, 2.5), cap=1.0)
    probe = rng.uniform(-0.4, 2.4, (500, 3))
    exact, read = m.distance(probe), np.asarray(grid_distance(grid, origin, step, probe))
    assert np.all(read <= exact + 1e-9)
