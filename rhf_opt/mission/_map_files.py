"""Reading map files from their bytes: point clouds, meshes and occupancy grids.

Every reader takes the bytes the mission snapshot holds (never the path again), checks what the
file says of itself (a PLY header's counts, a PCD's field names, an array's dtype) and refuses a
file that would be read as something other than what it says, in one line naming it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import re
import warnings
import zipfile
from pathlib import PurePath

import numpy as np

from ..errors import MissionError

#: File suffixes read as rows of coordinates, by trimesh, by pypcd4, as an occupancy grid.
TABLE_SUFFIXES = (".xyz", ".csv", ".npy")
TRIMESH_SUFFIXES = (".ply", ".obj", ".stl")
SUFFIXES = (*TABLE_SUFFIXES, *TRIMESH_SUFFIXES, ".pcd", ".npz")
#: The most points (or mesh vertices, or occupied cells) a map may hold: a 1 GB-class scan; more
#: is a sign of the wrong units or file.
MAX_POINTS = 20_000_000
#: The most triangles a mesh file may hold.
MAX_FACES = 4_000_000


@dataclasses.dataclass(frozen=True)
class MapData:
    """What a map file holds, in its own frame."""

    points: np.ndarray  # (N, 2 or 3): cloud points, mesh vertices or occupied cell centres
    kind: str  # "points", "mesh" or "occupancy"
    slack: float  # m: how much closer than its nearest point the obstacle may be
    faces: np.ndarray | None = None  # (F, 3) vertex indices of a mesh's triangles
    watertight: bool = False  # a mesh that closes a solid


def _fail(label: str, message: str) -> MissionError:
    return MissionError(f"{label}: {message}")


def _numeric(array: np.ndarray, name: str, label: str) -> np.ndarray:
    """A real-valued array as float64, or a one-line refusal (structured, complex, text, objects)."""
    if array.dtype.names is not None:
        raise _fail(label, f"{name} is a structured array (fields {', '.join(array.dtype.names)}): save plain numbers")
    if not (np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)):
        raise _fail(label, f"{name} holds {array.dtype} values, expected real numbers")
    return array.astype(np.float64)


def _table(data: bytes, name: str, suffix: str, label: str) -> np.ndarray:
    if suffix == ".npy":
        try:
            array = np.load(io.BytesIO(data), allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:
            raise _fail(label, f"cannot read {name} as a NumPy array ({exc})") from None
        return _numeric(np.asarray(array), name, label)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _fail(label, f"{name} is not UTF-8 text (byte {exc.start}); expected rows of coordinates") from None
    rows = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise _fail(label, f"{name} holds no points")
    first = rows[0]
    delimiter = "," if "," in first else None
    header = any(c.isalpha() and c not in "eE" for c in first)  # one header line of names is allowed
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # an empty table is an error here, not a warning
            return np.loadtxt(io.StringIO("\n".join(rows[int(header) :])), delimiter=delimiter, ndmin=2)
    except (ValueError, UserWarning) as exc:
        raise _fail(label, f"cannot read {name} as rows of coordinates ({exc})") from None


def _ply_counts(data: bytes, name: str, label: str) -> None:
    """An ASCII PLY file's rows must be exactly as many as its header declares."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise _fail(label, f"{name} is not a PLY file (no 'ply' ... 'end_header' header)")
    header = data[:end].decode("ascii", errors="replace")
    if not re.search(r"^format\s+ascii", header, flags=re.M):
        return  # binary PLY: trimesh checks the byte count against the header
    declared = {m[0]: int(m[1]) for m in re.findall(r"^element\s+(\S+)\s+(\d+)", header, flags=re.M)}
    body = data[end:].split(b"\n", 1)[1] if b"\n" in data[end:] else b""
    rows = sum(1 for line in body.splitlines() if line.strip())
    if rows != sum(declared.values()):
        counts = ", ".join(f"{v} {k}" for k, v in declared.items())
        raise _fail(label, f"{name}: the header declares {counts} ({sum(declared.values())} rows), the file has {rows}")


def _trimesh(data: bytes, name: str, suffix: str, label: str) -> MapData:
    import trimesh  # only when a mesh or PLY file is read

    if suffix == ".ply":
        _ply_counts(data, name, label)
    try:
        # trimesh logs (not raises) some damage; a quiet logger keeps stderr to our one line
        with contextlib.redirect_stderr(io.StringIO()):
            geometry = trimesh.load(io.BytesIO(data), file_type=suffix[1:], process=False)
    except Exception as exc:  # trimesh raises many kinds on a damaged file
        raise _fail(label, f"cannot read {name} ({type(exc).__name__}: {exc})") from None
    if isinstance(geometry, trimesh.Scene):
        geometry = geometry.to_geometry() if geometry.geometry else None
    vertices = getattr(geometry, "vertices", None)
    if vertices is None or len(vertices) == 0:
        raise _fail(label, f"{name} holds no points or faces")
    vertices = _numeric(np.asarray(vertices), name, label)
    faces = np.asarray(getattr(geometry, "faces", np.zeros((0, 3))), dtype=np.int64)
    if not isinstance(geometry, trimesh.Trimesh) or len(faces) == 0:
        return MapData(vertices, "points", 0.0)
    if len(faces) > MAX_FACES:
        raise _fail(label, f"{name} holds {len(faces)} triangles, more than {MAX_FACES}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise _fail(label, f"{name}: a face names vertex {int(faces.max())} of {len(vertices)}")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():  # checked here: a mesh's vertices are its triangles' corners
        k = int(np.argmax(bad))
        raise _fail(label, f"{name}: vertex {k} is {vertices[k].tolist()} (not finite); {int(bad.sum())} such")
    # merged duplicate corners tell whether the triangles close a solid (the triangles stay as read)
    watertight = bool(trimesh.Trimesh(vertices, faces, process=True).is_watertight)
    return MapData(vertices, "mesh", 0.0, faces, watertight)


def _pcd(data: bytes, name: str, label: str, d: int) -> np.ndarray:
    try:
        from pypcd4 import PointCloud
    except ImportError:
        raise _fail(label, "reading .pcd files needs pypcd4: pip install -e '.[maps]'") from None
    try:
        cloud = PointCloud.from_fileobj(io.BytesIO(data))
    except Exception as exc:  # pypcd4 raises many kinds on a damaged file
        raise _fail(label, f"cannot read {name} as a PCD file ({type(exc).__name__}: {exc})") from None
    needed = ("x", "y", "z")[:d]
    missing = [f for f in needed if f not in cloud.fields]
    if missing:
        raise _fail(
            label,
            f"{name} has FIELDS {' '.join(cloud.fields)}, without {', '.join(missing)} "
            f"(a {d}D mission reads {', '.join(needed)} by name)",
        )
    read = [f for f in ("x", "y", "z") if f in cloud.fields]  # z too in 2D, where z_range crops by it
    return _numeric(np.asarray(cloud.numpy(read)), name, label)


def _occupancy(data: bytes, name: str, label: str) -> MapData:
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            missing = [k for k in ("occupancy", "origin", "resolution") if k not in npz]
            if missing:
                raise _fail(
                    label, f"{name} lacks {', '.join(missing)} (an occupancy grid has occupancy, origin, resolution)"
                )
            occ, origin, res = (np.asarray(npz[k]) for k in ("occupancy", "origin", "resolution"))
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # an npz is a zip: a damaged one
        raise _fail(label, f"cannot read {name} as an occupancy grid ({exc})") from None
    if res.size != 1 or not (np.issubdtype(res.dtype, np.integer) or np.issubdtype(res.dtype, np.floating)):
        raise _fail(label, f"{name}: resolution = {res.tolist()!r}, expected one positive number of metres")
    res = float(res.reshape(-1)[0])
    origin = _numeric(origin, f"{name}: origin", label)
    if occ.dtype != bool:
        occ = _numeric(occ, f"{name}: occupancy", label)
        if not np.isfinite(occ).all() or not np.isin(occ, (0.0, 1.0)).all():
            raise _fail(label, f"{name}: occupancy must hold 0/1 or true/false cells (found other values)")
    if occ.ndim not in (2, 3) or origin.shape != (occ.ndim,) or not (math.isfinite(res) and res > 0):
        raise _fail(
            label,
            f"{name}: occupancy must be a 2D or 3D array with origin of as many numbers and a positive "
            f"resolution (got occupancy {occ.shape}, origin {origin.shape}, resolution {res})",
        )
    if not np.isfinite(origin).all():
        raise _fail(label, f"{name}: origin = {origin.tolist()} is not finite")
    cells = np.argwhere(occ.astype(bool))
    if len(cells) > MAX_POINTS:
        raise _fail(label, f"{name} has {len(cells)} occupied cells, more than {MAX_POINTS}")
    return MapData(origin + (cells + 0.5) * res, "occupancy", res * math.sqrt(occ.ndim) / 2)


def read_map(data: bytes, name: str, label: str, d: int) -> MapData:
    """What the map file ``name`` (its suffix tells the format) holds, from its bytes ``data``,
    validated: rows of 2 or 3 finite coordinates, at least one, at most :data:`MAX_POINTS`."""
    suffix = PurePath(name).suffix.lower()
    if suffix in TABLE_SUFFIXES:
        out = MapData(_table(data, name, suffix, label), "points", 0.0)
    elif suffix == ".pcd":
        out = MapData(_pcd(data, name, label, d), "points", 0.0)
    elif suffix == ".npz":
        out = _occupancy(data, name, label)
    else:
        out = _trimesh(data, name, suffix, label)
    points = out.points
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise _fail(label, f"{name}: expected rows of 2 or 3 coordinates, got shape {points.shape}")
    if len(points) == 0:
        raise _fail(label, f"{name} holds no points")
    if len(points) > MAX_POINTS:
        raise _fail(label, f"{name} holds {len(points)} points, more than {MAX_POINTS}")
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        raise _fail(label, f"{name}: point {k} is {points[k].tolist()} (not finite); {int(bad.sum())} such")
    return out
