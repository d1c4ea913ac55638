"""The file-borne cases of fuzz_cli.py: damaged run folders, map files of every format with lies
and damage, export inputs (infeasible, edited and damaged run folders, odd options) and the fly
scripts' dry runs over damaged export folders.

Each ``*_case`` returns a case for fuzz_cli's runner: ``{"kind", "argv"}`` for ``rhf-opt`` or
``{"kind", "cmd"}`` for another program (the fly scripts), with ``"what"`` naming the damage.
"""

from __future__ import annotations

import json
import math
import random
import shutil
import sys
from pathlib import Path

import numpy as np

MAP_FORMATS = (".npy", ".csv", ".xyz", ".ply", ".pcd", ".obj", ".stl", ".npz")
MAP_DAMAGE = ("none", "truncate", "garbage", "nan", "empty", "lie", "fields", "dtype", "keys", "resolution")
#: A 3D mission around a post 2 m beside its route; its map entry is filled in per case.
MAP_MISSION = """name = "fuzz_map"
[formation]
shape = "pyramid"
size = 0.8
leaders = 4
[time]
dt = 0.05
horizon = 30.0
[route]
waypoints = [[0.0, 0.0, 1.0], [8.0, 0.0, 1.0]]
speed = 1.0
"""


def damaged_run(rng: random.Random, run: Path, dst: Path) -> str:
    """A copy of a run folder with one file damaged as a killed copy, an editor or a disk leaves it."""
    shutil.copytree(run, dst)
    name = rng.choice(["trajectories.csv", "trajectories.csv", "plan.json", "metrics.json", "mission.toml"])
    path = dst / name
    how = rng.choice(["truncate", "nan", "empty", "delete", "garbage"])
    data = path.read_bytes()
    if how == "truncate":
        path.write_bytes(data[: rng.randrange(1, max(2, len(data)))])
    elif how == "nan":
        text = data.decode()
        cut = rng.randrange(len(text))
        i = text.find(".", cut)
        path.write_text(text if i < 0 else text[: i - 1] + "nan" + text[i + 2 :])
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "delete":
        path.unlink()
    else:
        _garble(rng, path)
    return f"{name}:{how}"


def _garble(rng: random.Random, path: Path) -> None:
    raw = bytearray(path.read_bytes())
    for _ in range(rng.randint(1, 8)):
        if raw:
            raw[rng.randrange(len(raw))] = rng.randrange(256)
    path.write_bytes(bytes(raw))


def _post(rng: random.Random) -> np.ndarray:
    """Surface points of a post of radius 0.25 m at (4, 2), 3 m tall."""
    a = np.linspace(0, 2 * math.pi, rng.randint(8, 60), endpoint=False)
    ring = np.stack([4 + 0.25 * np.cos(a), 2 + 0.25 * np.sin(a)], -1)
    return np.concatenate([np.column_stack([ring, np.full(len(ring), z)]) for z in np.linspace(0, 3, 6)])


def _write_map(rng: random.Random, path: Path, damage: str) -> None:
    import trimesh

    pts = _post(rng)
    suffix = path.suffix
    if suffix == ".npy":
        arr = pts
        if damage == "dtype":
            arr = rng.choice([pts.astype(complex), np.zeros(3, dtype=[("x", "f8"), ("y", "f8")]), pts.astype(str)])
        np.save(path, arr)
    elif suffix in (".csv", ".xyz"):
        sep = "," if suffix == ".csv" else " "
        rows = [sep.join(f"{v:.4f}" for v in p) for p in pts]
        if damage == "fields":
            rows = [sep.join(r.split(sep)[:2]) for r in rows]
        path.write_text(("x,y,z\n" if suffix == ".csv" else "") + "\n".join(rows) + "\n")
    elif suffix == ".ply":
        ascii_ = rng.random() < 0.5
        declared = len(pts) + (rng.choice([-5, 7, 1000]) if damage == "lie" else 0)
        if ascii_:
            body = "\n".join(" ".join(f"{v:.4f}" for v in p) for p in pts)
            head = f"ply\nformat ascii 1.0\nelement vertex {declared}\nproperty float x\nproperty float y\n"
            path.write_text(head + "property float z\nend_header\n" + body + "\n")
        else:
            trimesh.PointCloud(pts).export(str(path), file_type="ply")
            if damage == "lie":
                data = path.read_bytes().replace(
                    f"element vertex {len(pts)}".encode(), f"element vertex {declared}".encode()
                )
                path.write_bytes(data)
    elif suffix == ".pcd":
        fields = rng.choice(["x y z", "x z", "y z intensity", "z y x"]) if damage == "fields" else "x y z"
        k = len(fields.split())
        count = len(pts) + (rng.choice([-3, 9]) if damage == "lie" else 0)
        ones = lambda c: " ".join([c] * k)  # noqa: E731
        head = (
            f"# .PCD v0.7\nVERSION 0.7\nFIELDS {fields}\nSIZE {ones('4')}\nTYPE {ones('F')}\nCOUNT {ones('1')}\n"
            f"WIDTH {count}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {count}\nDATA ascii\n"
        )
        path.write_text(head + "\n".join(" ".join(f"{v:.4f}" for v in p[:k]) for p in pts) + "\n")
    elif suffix in (".obj", ".stl"):
        box = trimesh.creation.box(extents=rng.choice([(0.2, 0.2, 3.25), (0.5, 0.5, 2.0), (2.0, 0.1, 2.0)]))
        box.apply_translation([4.0, 2.0, 1.5])
        if damage == "nan" and suffix == ".obj":
            box.vertices[rng.randrange(len(box.vertices))] = np.nan
        box.export(str(path))
    else:  # .npz occupancy grid
        occ = np.zeros((40, 20, 8), bool)
        occ[18:22, 8:12, :] = True
        res = {"resolution": 0.2}
        if damage == "resolution":
            res = {"resolution": rng.choice(["abc", np.array([0.1, 5.0]), -1.0, np.nan, 0.0])}
        keys = {"occupancy": occ, "origin": np.array([0.0, 0.0, 0.0]), **res}
        if damage == "keys":
            keys.pop(rng.choice(list(keys)))
        if damage == "dtype":
            keys["occupancy"] = rng.choice([occ.astype(float) * np.nan, occ.astype(complex), occ.astype(float) * 3])
        np.savez(path, **keys)
    if damage == "truncate" and path.stat().st_size > 1:
        path.write_bytes(path.read_bytes()[: rng.randrange(1, path.stat().st_size)])
    elif damage == "garbage":
        _garble(rng, path)
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "nan" and suffix in (".csv", ".xyz", ".pcd", ".ply") and path.read_bytes()[:1] != b"\x00":
        text = path.read_text(errors="replace")
        path.write_text(text.replace("0.2500", "nan", 1).replace("4.2500", "nan", 1))


def map_case(rng: random.Random, tmp: Path, k: int) -> dict:
    """``rhf-opt check`` of a mission whose map file is of a random format, damaged or lying."""
    folder = tmp / f"map{k}"
    folder.mkdir()
    suffix = rng.choice(MAP_FORMATS)
    damage = rng.choice(MAP_DAMAGE)
    target = folder / f"post{suffix}"
    entry = {"file": target.name, "extent": "[[-2.0, -3.0, 0.0], [10.0, 4.0, 4.0]]"}
    if damage == "keys" and suffix != ".npz":  # another obstacle type's key on a map
        entry[rng.choice(["center", "radius", "size", "width"])] = "1.0"
    entry["resolution"] = rng.choice(["0.1", "0.5", "2.0", "0.005", "0.0", "-1", "1e9"])
    if rng.random() < 0.15:
        target.mkdir()  # a directory named like a map
    else:
        _write_map(rng, target, damage)
    lines = "".join(f"{key} = {value if key != 'file' else json.dumps(value)}\n" for key, value in entry.items())
    (folder / "m.toml").write_text(MAP_MISSION + '\n[[obstacles]]\ntype = "map"\n' + lines)
    return {"kind": "map", "argv": ["check", str(folder / "m.toml")], "what": f"{suffix}:{damage}"}


EXPORT_OPTIONS = [
    [],
    ["--allow-infeasible"],
    ["--altitude", "1e6"],
    ["--altitude", "5000"],
    ["--tolerance", "1e-9"],
    ["--tolerance", "0.5"],
    ["--rate", "30"],
    ["--pieces", "2"],
    ["--yaw", "heading"],
]


def export_case(rng: random.Random, tmp: Path, k: int) -> dict:
    """``rhf-opt export`` of a feasible, infeasible, edited or damaged run folder, odd options."""
    src = rng.choice(["run", "infeasible", "run"])
    dst = tmp / f"e{k}"
    how = rng.choice(["as_written", "edited_csv", "edited_plan", "damaged"])
    if how == "damaged":
        what = damaged_run(rng, tmp / src, dst)
    else:
        shutil.copytree(tmp / src, dst)
        what = how
        if how == "edited_csv":
            path = dst / "trajectories.csv"
            lines = path.read_text().splitlines()
            i = rng.randrange(1, len(lines))
            row = lines[i].split(",")
            row[4] = f"{float(row[4]) + rng.choice([5.0, 1e-3, -0.3]):.5f}"
            lines[i] = ",".join(row)
            path.write_text("\n".join(lines) + "\n")
        elif how == "edited_plan":
            plan = json.loads((dst / "plan.json").read_text())
            plan["waypoint_times"][-1] *= rng.choice([0.9, 1.1])
            (dst / "plan.json").write_text(json.dumps(plan))
    fmt = rng.choice(["crazyswarm2", "px4", "mcap"])
    argv = ["export", str(dst), "--format", fmt, "--out", str(tmp / f"eo{k}"), *rng.choice(EXPORT_OPTIONS)]
    return {"kind": "export", "argv": argv, "what": f"{src}:{what}"}


def dry_run_case(rng: random.Random, tmp: Path, k: int) -> dict:
    """A fly script's ``--dry-run`` over a copy of an export with one of its files damaged."""
    fmt = rng.choice(["cs2", "px4"])
    dst = shutil.copytree(tmp / f"export_{fmt}", tmp / f"d{k}")
    files = sorted(p.name for p in dst.glob("*.csv")) + ["export.json"]
    name = rng.choice(files)
    how = rng.choice(["delete", "truncate", "nan", "garbage", "empty", "none"])
    path = dst / name
    if how == "delete":
        path.unlink()
    elif how == "truncate":
        path.write_bytes(path.read_bytes()[: rng.randrange(1, path.stat().st_size)])
    elif how == "nan":
        text = path.read_text()
        i = text.find(".", rng.randrange(len(text)))
        path.write_text(text if i < 1 else text[: i - 1] + "nan" + text[i + 1 :])
    elif how == "garbage":
        _garble(rng, path)
    elif how == "empty":
        path.write_bytes(b"")
    script = "fly_crazyswarm2.py" if fmt == "cs2" else "fly_px4.py"
    extra = []
    if fmt == "px4" and rng.random() < 0.3:
        spawn = tmp / f"spawn{k}.json"
        if rng.random() < 0.5:
            spawn.write_text(rng.choice(["[[0, 0, 0]]", "nope", "[[0, 0, NaN]]", "[]"]))
        extra = ["--spawn", str(spawn)]
    return {"kind": "dry_run", "cmd": [sys.executable, "-I", str(dst / script), "--dry-run", *extra],
            "what": f"{fmt}:{name}:{how}"}  # fmt: skip
