"""Run folders: plan.json, metrics.json, trajectories.csv and a copy of the mission, written by
``optimize``, ``compare`` and ``simulate`` and read, validated, by every command that takes one.

A damaged file (truncated, edited, NaN) is refused with one line naming the file, the line and the
field (:class:`rhf_opt.MissionError`), never a traceback.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .._reading import read_utf8
from ..errors import MissionError
from ..mission._load import load_mission
from ..plan._check import check_plan
from ..plan._plan import Plan
from ._output import atomic_write_bytes, atomic_write_text, write_json

CSV_COLUMNS = ["t", "agent", "role", "slot", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az"]
#: The files of a run folder (``optimize``, ``simulate``, each method of ``compare``): what
#: ``write_run`` writes, the figures, and the animation ``rhf-opt animate`` adds.
RUN_FILES = ("plan.json", "metrics.json", "trajectories.csv", "mission.toml", "trajectories.png", "speeds.png")
FIGURES = ("trajectories.png", "speeds.png")
ANIMATION = "animation.gif"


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
    """plan.json, metrics.json, trajectories.csv and mission.toml in ``out``: the mission file and
    its map files as they were read when the mission was loaded (not as they are now), their
    SHA-256 digests in plan.json's ``"inputs"``, and trajectories.csv's in its ``"outputs"`` (both
    checked by :func:`read_run`)."""
    csv_text = trajectories_text(trajectory)
    outputs = {"trajectories.csv": hashlib.sha256(csv_text.encode()).hexdigest()}
    data = {"mission": mission.name, **plan.to_dict(), "inputs": input_digests(mission), "outputs": outputs}
    write_json(out / "plan.json", data | (extra or {}))
    write_json(out / "metrics.json", clean_metrics(metrics))
    atomic_write_text(out / "trajectories.csv", csv_text)
    if not mission.text:  # a mission built in Python has no file to record
        return
    src = Path(mission.source)
    if not (src.exists() and src.resolve() == (out / "mission.toml").resolve()):
        atomic_write_bytes(out / "mission.toml", mission.text)
    for name in map_files(mission):  # beside the copy, where its mission.toml looks for them
        if not ((src.parent / name).exists() and (src.parent / name).resolve() == (out / name).resolve()):
            (out / name).parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(out / name, mission.files[name])


def input_digests(mission) -> dict[str, str]:
    """SHA-256 of the mission file (as ``"mission.toml"``) and of each map file (by its name in
    the mission) as read when the mission was loaded."""
    out = {"mission.toml": hashlib.sha256(mission.text).hexdigest()} if mission.text else {}
    return out | {name: hashlib.sha256(data).hexdigest() for name, data in mission.files.items()}


def changed_inputs(mission, plan_path) -> list[str]:
    """The inputs (the mission file, its map files) whose bytes differ from those plan.json's
    ``"inputs"`` recorded when the plan was made, as paths; empty if they agree or none were
    recorded (a plan.json written without digests)."""
    recorded = json.loads(Path(plan_path).read_text(encoding="utf-8")).get("inputs")
    if recorded is None:
        return []
    if not isinstance(recorded, dict) or not all(isinstance(v, str) for v in recorded.values()):
        raise MissionError(f"{plan_path}: inputs = {recorded!r}, expected an object of SHA-256 digests")
    now, base = input_digests(mission), Path(mission.source).parent
    return [
        str(Path(mission.source) if name == "mission.toml" else base / name)
        for name, digest in recorded.items()
        if now.get(name) != digest
    ]


def map_files(mission) -> tuple[str, ...]:
    """The map files a run folder copies with its mission.toml: those given relative to the
    mission file (an absolute path is found from anywhere; plan.json's digests tell if it changed)."""
    return tuple(m.file for m in mission.maps if not Path(m.file).is_absolute())


def write_trajectories(path, traj) -> None:
    """:func:`trajectories_text` written to ``path``."""
    atomic_write_text(path, trajectories_text(traj))


def trajectories_text(traj) -> str:
    """trajectories.csv: one row per (time step, agent): t, agent, role (leader/follower), slot,
    position, velocity, acceleration; 2D missions leave z at 0."""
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
    return buf.getvalue()


def read_trajectories(path, mission=None) -> dict:
    """trajectories.csv back as arrays: t (T,), positions / velocities / accelerations (T, n, 3),
    leader (T, n) bool, slots (T, n) int. Validated (header, whole samples of every agent in order,
    finite numbers, times on one grid; with ``mission``, its agent count and time step)."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise MissionError(f"{path}: cannot read ({exc.strerror})") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise MissionError(f"{path}: not a trajectories.csv written by rhf-opt ({exc})") from None
    if not rows or rows[0] != CSV_COLUMNS:
        raise MissionError(f"{path}: line 1: expected the header {','.join(CSV_COLUMNS)}")
    data = rows[1:]
    if not data:
        raise MissionError(f"{path}: holds no samples")
    for k, row in enumerate(data):
        if len(row) != len(CSV_COLUMNS):
            raise MissionError(f"{path}: line {k + 2}: {len(row)} fields, expected {len(CSV_COLUMNS)} (a cut file?)")
    n = mission.n if mission is not None else next((k for k, r in enumerate(data) if r[0] != data[0][0]), len(data))
    if len(data) % n:
        raise MissionError(
            f"{path}: line {len(data) + 1}: the file ends inside a sample ({len(data) % n} of {n} agents; a cut file?)"
        )
    table = np.array(data, dtype=object)
    steps = len(data) // n
    numbers = _numbers(path, table, [c for c in CSV_COLUMNS if c not in ("agent", "role", "slot")])
    agents = _integers(path, table, "agent", n)
    slots = _integers(path, table, "slot", n)
    expected = np.tile(np.arange(n), steps)
    if np.any(agents != expected):
        k = int(np.argmax(agents != expected))
        raise MissionError(
            f"{path}: line {k + 2}: agent = {agents[k]}, expected {expected[k]} (rows run agent by agent)"
        )
    roles = table[:, CSV_COLUMNS.index("role")]
    bad = ~np.isin(roles, ("leader", "follower"))
    if bad.any():
        k = int(np.argmax(bad))
        raise MissionError(f"{path}: line {k + 2}: role = {roles[k]!r}, expected leader or follower")
    t = numbers["t"].reshape(steps, n)
    if np.any(np.abs(t - t[:, :1]) > 1e-9):
        k = int(np.argmax(np.any(np.abs(t - t[:, :1]) > 1e-9, axis=1)))
        raise MissionError(f"{path}: line {k * n + 2}: the agents of one sample have different times")
    t = t[:, 0]
    dt = mission.dt if mission is not None else (t[1] - t[0] if steps > 1 else 1.0)
    off = np.abs(t - (t[0] + dt * np.arange(steps)))
    if steps > 1 and (dt <= 0 or off.max() > 1e-3):
        k = int(np.argmax(off > 1e-3)) if dt > 0 else 1
        raise MissionError(f"{path}: line {k * n + 2}: t = {t[k]} is off the grid of step {dt:g} s")
    if mission is not None and steps > mission.steps + 1:
        raise MissionError(f"{path}: {steps} samples, more than the mission's {mission.steps + 1}")
    num = np.stack([numbers[c] for c in CSV_COLUMNS[4:]], -1).reshape(steps, n, 9)
    return {
        "t": t,
        "positions": num[..., 0:3],
        "velocities": num[..., 3:6],
        "accelerations": num[..., 6:9],
        "leader": (roles == "leader").reshape(steps, n),
        "slots": slots.reshape(steps, n),
    }


def _numbers(path, table, columns) -> dict:
    """The named columns as finite floats; the first bad entry names its line and field."""
    out = {}
    for c in columns:
        col = table[:, CSV_COLUMNS.index(c)]
        try:
            values = col.astype(np.float64)
        except ValueError:
            values = None
        if values is None or not np.all(np.isfinite(values)):
            for k, v in enumerate(col):
                try:
                    ok = math.isfinite(float(v))
                except ValueError:
                    ok = False
                if not ok:
                    raise MissionError(f"{path}: line {k + 2}: {c} = {v!r} is not a finite number") from None
        out[c] = values
    return out


def _integers(path, table, column: str, n: int) -> np.ndarray:
    """A column of agent or slot indices in 0..n-1; the first bad entry names its line."""
    col = table[:, CSV_COLUMNS.index(column)]
    try:
        values = col.astype(np.int64)
    except ValueError:
        values = None
    if values is None or np.any((values < 0) | (values >= n)):
        for k, v in enumerate(col):
            if not (v.isdigit() and int(v) < n):
                raise MissionError(f"{path}: line {k + 2}: {column} = {v!r}, expected an index in 0..{n - 1}")
    return values


def read_plan(path, mission=None) -> Plan:
    """A plan written by ``plan.json``; segments without a blend time take ``mission.transition``."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise MissionError(f"{path}: cannot read the plan ({exc.strerror})") from None
    except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError is a ValueError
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


class RunFolder(NamedTuple):
    """A run folder as read and validated by :func:`read_run`."""

    path: Path
    mission: object
    plan: Plan
    trajectories: dict
    metrics: dict | None


def read_metrics(path) -> dict:
    """metrics.json back, validated: a JSON object (non-finite numbers are written as null)."""
    path = Path(path)
    try:
        data = json.loads(read_utf8(path))
    except ValueError as exc:
        raise MissionError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise MissionError(f"{path}: expected a JSON object as rhf-opt writes it")
    return data


def read_run(run_dir) -> RunFolder:
    """A run folder written by ``optimize``, ``compare`` or ``simulate``, every file validated:
    its copy of the mission, ``plan.json`` against that mission, ``trajectories.csv`` against
    both (agents, time step), ``metrics.json`` where present."""
    run = Path(run_dir)
    if not run.is_dir():
        raise MissionError(f"{run}: not a run folder (expected plan.json, trajectories.csv, mission.toml)")
    missing = [f for f in ("plan.json", "trajectories.csv", "mission.toml") if not (run / f).is_file()]
    if missing:
        raise MissionError(f"{run}: not a complete run folder, missing {', '.join(missing)}")
    mission = load_mission(run / "mission.toml")
    plan = read_plan(run / "plan.json", mission)
    changed = changed_inputs(mission, run / "plan.json")
    if changed:
        raise MissionError(
            f"{changed[0]}: not the file this run was made with (its SHA-256 differs from plan.json's inputs); "
            "the run's results do not hold for it"
        )
    data = read_trajectories(run / "trajectories.csv", mission)
    recorded = json.loads((run / "plan.json").read_text(encoding="utf-8")).get("outputs", {})
    digest = recorded.get("trajectories.csv") if isinstance(recorded, dict) else None
    if digest is not None and hashlib.sha256((run / "trajectories.csv").read_bytes()).hexdigest() != digest:
        raise MissionError(
            f"{run / 'trajectories.csv'}: not the file this run wrote (its SHA-256 differs from plan.json's outputs; "
            "edited?)"
        )
    metrics = read_metrics(run / "metrics.json") if (run / "metrics.json").is_file() else None
    return RunFolder(run, mission, plan, data, metrics)


def flight_samples(mission, data: dict, altitude: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Planned positions, velocities, accelerations (T, n, 3) as flown: a 2D mission at ``altitude``."""
    pos, vel, acc = (np.array(data[k], dtype=np.float64) for k in ("positions", "velocities", "accelerations"))
    if mission.d == 2:
        pos[..., 2], vel[..., 2], acc[..., 2] = altitude, 0.0, 0.0
    return pos, vel, acc
