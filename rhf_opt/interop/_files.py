"""Files a run writes and reads: plan.json, metrics.json, trajectories.csv, a copy of the mission.

Output folders are never overwritten without ``force=True`` (``--force`` on the command line).
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ..errors import MissionError
from ..mission import load_mission
from ..plan import Plan, check_plan

CSV_COLUMNS = ["t", "agent", "role", "slot", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az"]


#: Every file a run folder gets (``optimize``, ``simulate``, each method of ``compare``).
RUN_FILES = ("plan.json", "metrics.json", "trajectories.csv", "mission.toml", "trajectories.png", "speeds.png")


def check_output(out, force: bool = False, files=RUN_FILES) -> Path:
    """Refuse ``out`` before any work is done: it is a file, lies under a file, cannot be
    written, or already holds one of ``files`` (unless ``force``)."""
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise MissionError(f"--out {path}: exists and is not a folder")
    clash = [f for f in files if (path / f).exists()]
    if clash and not force:
        raise MissionError(f"--out {path}: already holds {', '.join(clash)}; pass --force to overwrite")
    base = path
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise MissionError(f"--out {path}: {base} is a file, not a folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise MissionError(f"--out {path}: {base} is not writable")
    return path


def prepare_output(out, force: bool = False, files=RUN_FILES) -> Path:
    """:func:`check_output`, then create the folder."""
    path = check_output(out, force, files)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MissionError(f"--out {path}: cannot create the folder ({exc.strerror})") from None
    return path


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it over ``path``: a reader
    (or a run killed mid-write) sees the old file or the new one, never half of one."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path, data) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, allow_nan=False, default=_jsonable) + "\n")


def _jsonable(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serializable: {type(x).__name__}")


def clean_metrics(metrics: dict) -> dict:
    """Metrics with non-finite numbers (e.g. clearance with no obstacles) as None, for JSON."""

    def fix(v):
        if isinstance(v, float) and not np.isfinite(v):
            return None
        if isinstance(v, list):
            return [fix(x) for x in v]
        return v

    return {k: fix(v) for k, v in metrics.items()}


def write_run(out: Path, mission, plan: Plan, trajectory, metrics: dict, extra: dict | None = None) -> None:
    """plan.json, metrics.json, trajectories.csv and mission.toml (a copy of the source) in ``out``."""
    data = {"mission": mission.name, **plan.to_dict(), **(extra or {})}
    write_json(out / "plan.json", data)
    write_json(out / "metrics.json", clean_metrics(metrics))
    write_trajectories(out / "trajectories.csv", trajectory)
    src = Path(mission.source)
    if src.is_file() and src.resolve() != (out / "mission.toml").resolve():
        shutil.copyfile(src, out / "mission.toml")


def write_trajectories(path, traj) -> None:
    """One row per (time step, agent): t, agent, role (leader/follower), slot, position,
    velocity, acceleration; 2D missions leave z at 0."""
    t = np.asarray(traj.t)
    pos, vel, acc = (np.asarray(x) for x in (traj.positions, traj.velocities, traj.accelerations))
    lead, slots = np.asarray(traj.leader_mask) > 0.5, np.asarray(traj.slots)
    steps, n, d = pos.shape
    pad = lambda x: np.concatenate([x, np.zeros((steps, n, 3 - d))], -1) if d == 2 else x  # noqa: E731
    pos, vel, acc = pad(pos), pad(vel), pad(acc)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(CSV_COLUMNS)
    for k in range(steps):
        for i in range(n):
            w.writerow(
                [
                    f"{t[k]:.4f}",
                    i,
                    "leader" if lead[k, i] else "follower",
                    int(slots[k, i]),
                    *(f"{v:.5f}" for v in (*pos[k, i], *vel[k, i], *acc[k, i])),
                ]
            )
    atomic_write_text(path, buf.getvalue())


def read_trajectories(path) -> dict:
    """trajectories.csv back as arrays: t (T,), positions/velocities/accelerations (T, n, 3), leader (T, n)."""
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise MissionError(f"{path}: cannot read ({exc.strerror})") from None
    if not rows or set(CSV_COLUMNS) - set(rows[0]):
        raise MissionError(f"{path}: not a trajectories.csv written by rhf-opt (columns {CSV_COLUMNS})")
    n = max(int(r["agent"]) for r in rows) + 1
    steps = len(rows) // n
    num = np.array([[float(r[c]) for c in CSV_COLUMNS[4:]] for r in rows]).reshape(steps, n, 9)
    return {
        "t": np.array([float(rows[k * n]["t"]) for k in range(steps)]),
        "positions": num[..., 0:3],
        "velocities": num[..., 3:6],
        "accelerations": num[..., 6:9],
        "leader": np.array([r["role"] == "leader" for r in rows]).reshape(steps, n),
    }


def read_plan(path, mission=None) -> Plan:
    """A plan written by ``plan.json``; segments without a blend time take ``mission.transition``."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise MissionError(f"{path}: cannot read the plan ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise MissionError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise MissionError(f"{path}: not a plan (expected a JSON object as written to plan.json)")
    if mission is not None and data.get("mission", mission.name) != mission.name:
        raise MissionError(
            f"{path}: a plan for mission {data['mission']!r}, not for {mission.name!r} ({mission.source})"
        )
    try:
        plan = Plan.from_dict(data, None if mission is None else mission.transition)
        return plan if mission is None else check_plan(mission, plan)
    except MissionError as exc:
        raise MissionError(f"{path}: {exc}") from None


def read_run(run_dir) -> tuple:
    """(mission, trajectories) of a run folder written by ``optimize`` or ``simulate``: its copy
    of the mission and :func:`read_trajectories` of its ``trajectories.csv``."""
    run = Path(run_dir)
    if not run.is_dir():
        raise MissionError(f"{run}: not a run folder (expected plan.json, trajectories.csv, mission.toml)")
    missing = [f for f in ("plan.json", "trajectories.csv", "mission.toml") if not (run / f).is_file()]
    if missing:
        raise MissionError(f"{run}: not a complete run folder, missing {', '.join(missing)}")
    return load_mission(run / "mission.toml"), read_trajectories(run / "trajectories.csv")


def flight_samples(mission, data: dict, altitude: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Planned positions, velocities, accelerations (T, n, 3) as flown: a 2D mission at ``altitude``."""
    pos, vel, acc = (np.array(data[k], dtype=np.float64) for k in ("positions", "velocities", "accelerations"))
    if mission.d == 2:
        pos[..., 2], vel[..., 2], acc[..., 2] = altitude, 0.0, 0.0
    return pos, vel, acc
