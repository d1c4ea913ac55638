"""Validation in crazyflow: the plan flown by an independent quadrotor simulator.

crazyflow (``pip install -e '.[sim]'``) simulates Crazyflies with first-principles rotor dynamics
and re-implements the firmware's Mellinger controller. Every drone's planned position, velocity
and acceleration are sent as its state command at 100 Hz (linearly interpolated between the
plan's samples), after a 2 s hover at its planned start; the flight is compared with the plan at
the plan's sample times.

crazyflow refuses to import after SciPy and pins its own JAX, so it runs in a subprocess
(``rhf_opt/interop/_crazyflow_worker.py``, by default with this interpreter, or any Python that has
crazyflow) that reads and writes plain ``.npz`` files.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .. import interrupts
from .._arguments import integer
from ..errors import MissionError, SimulatorError
from ..mission._clearance import exact_distances
from ..mission._disturbance import gusts, initial_offsets
from ..score._measures import distance, pair_distances
from ._output import Output, atomic_write_text, write_json
from ._run_folder import flight_samples, read_run

SIMULATORS = ("crazyflow",)
DRONES = ("cf2x_L250", "cf2x_P250", "cf2x_T350", "cf21B_500")
CONTROL_HZ, PHYSICS_HZ = 100, 500
HOVER_S = 2.0
WIND_TIME_S = 2.0  # correlation time of the Ornstein-Uhlenbeck gusts, as in the closed loop
GROUND_CLEARANCE_M = 0.1  # an initial error never starts a drone lower than this
FLOOR_M = 0.02  # a drone this close to the ground while its plan is in the air has crashed
FLOWN_COLUMNS = ["t", "agent", "x", "y", "z", "vx", "vy", "vz"]
_WORKER = Path(__file__).with_name("_crazyflow_worker.py")


def _references(t: np.ndarray, pos, vel, acc) -> tuple[np.ndarray, np.ndarray]:
    """Tick times and state commands (K, n, 16) at CONTROL_HZ, identity attitude (qw = 1: an
    all-zero quaternion makes crazyflow's positions NaN)."""
    ticks = np.arange(int(np.floor(t[-1] * CONTROL_HZ + 1e-9)) + 1) / CONTROL_HZ + t[0]
    ref = np.zeros((len(ticks), pos.shape[1], 16))
    for c, x in enumerate((pos, vel, acc)):
        flat = x.reshape(len(t), -1)
        ref[..., 3 * c : 3 * c + 3] = np.stack([np.interp(ticks, t, col) for col in flat.T], -1).reshape(
            len(ticks), *x.shape[1:]
        )
    ref[..., 12] = 1.0
    return ticks, ref


def _affine_residual(planned: np.ndarray, flown: np.ndarray) -> np.ndarray:
    """Per sample and drone (..., T, n): distance of the flown positions from their best affine
    image of the planned formation at that sample (least squares over A, b)."""
    design = np.concatenate([planned, np.ones(planned.shape[:-1] + (1,))], -1)  # (T, n, 4)
    pinv = np.linalg.pinv(design)  # (T, 4, n): minimum norm where the plan is flat (2D)
    fit = design @ (pinv @ flown)  # broadcasts over worlds
    return np.linalg.norm(flown - fit, axis=-1)


def _run_worker(python: str, payload: dict) -> dict:
    """Fly ``payload`` in a crazyflow subprocess. The child runs in a session of its own (a
    terminal's Ctrl-C reaches this process, which decides) and dies with this process (the worker
    asks the kernel for that); a stop request kills it and raises :class:`rhf_opt.interrupts.Interrupted`."""
    with tempfile.TemporaryDirectory(prefix="rhf-crazyflow-") as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(src, **payload)
        env = {**os.environ, "SCIPY_ARRAY_API": "1"}
        # in the temporary folder: MuJoCo drops a MUJOCO_LOG.TXT into the working directory
        proc = subprocess.Popen(
            [python, str(_WORKER), str(src), str(dst)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=tmp,
            start_new_session=True,
        )
        try:
            while True:
                try:
                    _, stderr = proc.communicate(timeout=0.2)
                    break
                except subprocess.TimeoutExpired:
                    interrupts.check()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        if proc.returncode != 0:
            err = stderr.strip().splitlines()
            if any("No module named 'crazyflow'" in line for line in err):
                raise SimulatorError(
                    f"crazyflow is not installed for {python}: pip install -e '.[sim]' "
                    "(or pass --python with an interpreter that has it)"
                )
            raise SimulatorError(f"crazyflow run failed (exit {proc.returncode}): {err[-1] if err else 'no output'}")
        with np.load(dst) as f:
            return {k: f[k] for k in f.files}


@dataclasses.dataclass(frozen=True)
class ValidationSettings:
    """How :func:`validate` flies a plan in the independent simulator; the defaults are the CLI's.

    Arguments:
        sim: the simulator; "crazyflow".
        drone: crazyflow's drone model.
        worlds: independent worlds flown in one batched JAX call, each with its own initial
            position noise and gusts (seeded); the statistics are over all worlds (1-4096).
        wind: standard deviation (m/s^2) of the Ornstein-Uhlenbeck gusts (correlation time 2 s).
        initial_error: standard deviation (m) of each drone's initial position error per axis
            (it is flown out during the hover).
        altitude: flight height (m) of a 2D mission.
        seed: seed of the noise and the gusts.
        python: interpreter that has crazyflow (default: this one).
    """

    sim: str = "crazyflow"
    drone: str = "cf2x_L250"
    worlds: int = 1
    wind: float = 0.0
    initial_error: float = 0.02
    altitude: float = 1.0
    seed: int = 0
    python: str | None = None

    def __post_init__(self):
        if self.sim not in SIMULATORS:
            raise MissionError(f"sim = {self.sim!r}: expected one of {', '.join(SIMULATORS)}")
        if self.drone not in DRONES:
            raise MissionError(f"drone = {self.drone!r}: expected one of {', '.join(DRONES)}")
        integer("worlds", self.worlds, 1, 4096)
        for name, top in (("wind", 20.0), ("initial_error", 1.0)):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0 <= value <= top):
                raise MissionError(f"{name} = {value!r}: must be a number from 0 to {top}")
        if not (np.isfinite(self.altitude) and self.altitude > 0):
            raise MissionError(f"altitude = {self.altitude!r}: must be a positive height in metres")
        integer("seed", self.seed, 0)


def validate(run_dir, out, *, settings: ValidationSettings | None = None, force: bool = False) -> dict:
    """Fly a run folder's plan in crazyflow; write ``validate.json``, ``flown.csv``, ``validate.png``.

    Args:
        run_dir: a run folder (``plan.json``, ``trajectories.csv``, ``mission.toml``).
        out: output folder (refused if it already holds a validation, unless ``force``).
        settings: the simulator, drone model, worlds, wind, initial error, 2D altitude, seed and
            interpreter (:class:`ValidationSettings`; default its defaults).

    Returns:
        The content of ``validate.json``; ``flown.csv`` holds world 0.
    """
    settings = ValidationSettings() if settings is None else settings
    if not isinstance(settings, ValidationSettings):
        raise TypeError(f"settings: expected rhf_opt.interop.ValidationSettings, got {type(settings).__name__}")
    t0 = time.perf_counter()
    run = read_run(run_dir)
    with interrupts.stop_requests():
        files = ("validate.json", "flown.csv", "validate.png")
        with Output(out, files, force=force, command="rhf-opt validate") as folder:
            return _validate(run, folder, settings, t0)


def _validate(run, out, settings: ValidationSettings, t0: float) -> dict:
    mission, data = run.mission, run.trajectories
    sim, drone, worlds, wind, altitude = settings.sim, settings.drone, settings.worlds, settings.wind, settings.altitude
    initial_error, seed, python = settings.initial_error, settings.seed, settings.python
    t = data["t"]
    pos, vel, acc = flight_samples(mission, data, altitude)
    n = pos.shape[1]
    ticks, ref = _references(t, pos, vel, acc)
    rng = np.random.default_rng(seed)
    starts = np.broadcast_to(pos[0], (worlds, n, 3))
    start = starts + initial_offsets(rng, starts, initial_error, GROUND_CLEARANCE_M)
    payload = dict(
        ref=ref,
        start=start,
        gust=gusts(rng, (len(ticks), worlds, n, 3), 1.0 / CONTROL_HZ, wind, WIND_TIME_S),
        drone=drone,
        control_hz=CONTROL_HZ,
        physics_hz=PHYSICS_HZ,
        hover_ticks=int(HOVER_S * CONTROL_HZ),
    )
    res = _run_worker(python or sys.executable, payload)
    # the flight at the plan's sample times: (W, T, n, 3)
    flown_p, flown_v = (_at(t, ticks, res[key]) for key in ("pos", "vel"))
    finite = np.isfinite(flown_p).all(axis=(1, 2, 3))
    err = distance(flown_p - pos[None])  # (W, T, n)
    grounded = (flown_p[..., 2] < FLOOR_M) & (pos[None, ..., 2] > 10 * FLOOR_M)
    crashed_worlds = ~finite | grounded.any(axis=(1, 2))
    # flown in 3D: a 2D mission's downwash is 1
    sep = (
        pair_distances(flown_p, metric=np.array([1.0, 1.0, 1.0 / mission.vehicle.downwash]))
        - 2 * mission.vehicle.radius
    )
    # clearance of the flown path to every obstacle, maps measured to their points (a 2D mission's
    # flight in its plane)
    ok = flown_p[finite]
    gaps = exact_distances(mission, ok[..., : mission.d]).min(axis=-1) - mission.vehicle.radius  # (W', T, n)
    clearance = float(gaps.min()) if gaps.size and np.isfinite(gaps.min()) else None
    # bodies that touched: each pair, and each drone against an obstacle, counted once over the worlds
    touched = int(np.sum(np.nan_to_num(sep, nan=np.inf).min(axis=(0, 1)) < 0)) if n > 1 else 0
    touched += int(np.sum(gaps.min(axis=(0, 1)) < 0)) if gaps.size else 0
    result = {
        "simulator": sim,
        "simulator_version": str(res["version"]),
        "drone": drone,
        "mission": mission.name,
        "worlds": int(worlds),
        "wind_mps2": float(wind),
        "initial_error_m": float(initial_error),
        "tracking_error_mean_m": float(np.nanmean(err)),
        "tracking_error_max_m": float(np.nanmax(err)),
        "vertical_bias_m": float(np.nanmean(flown_p[..., 2] - pos[None, ..., 2])),
        "formation_error_max_m": float(np.nanmax(_affine_residual(pos, flown_p))),
        "min_separation_m": float(np.nanmin(sep)) if n > 1 else None,
        "min_clearance_m": clearance,
        "safety_margin_m": mission.vehicle.safety_margin,
        "collisions": touched,
        "crashed": bool(crashed_worlds.any()),
        "crashed_worlds": int(crashed_worlds.sum()),
        "wall_time_s": time.perf_counter() - t0,
    }
    _write_flown(out / "flown.csv", t, flown_p[0], flown_v[0])
    _figure(out / "validate.png", t, pos, flown_p[0], mission.name)
    write_json(out / "validate.json", result)
    return result


def _at(t: np.ndarray, ticks: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Tick samples (K, W, n, 3) at the plan's times ``t``: (W, T, n, 3)."""
    flat = x.reshape(len(ticks), -1)
    out = np.stack([np.interp(t, ticks, col) for col in flat.T], -1).reshape(len(t), *x.shape[1:])
    return out.transpose(1, 0, 2, 3)


def _write_flown(path, t, p, v) -> None:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(FLOWN_COLUMNS)
    for k in range(len(t)):
        for i in range(p.shape[1]):
            w.writerow([f"{t[k]:.4f}", i, *(f"{x:.5f}" for x in (*p[k, i], *v[k, i]))])
    atomic_write_text(path, buf.getvalue())


def _figure(path, t, planned, flown, name) -> None:
    from ._plotting import agent_colors, figure, save_figure

    fig = figure(figsize=(11, 4.5))
    top, side = fig.subplots(1, 2)
    colors = agent_colors(planned.shape[1])
    for i, c in enumerate(colors):
        top.plot(planned[:, i, 0], planned[:, i, 1], color=c, lw=2.5, alpha=0.35)
        top.plot(flown[:, i, 0], flown[:, i, 1], color=c, lw=0.8, label=f"drone {i}")
        side.plot(t, planned[:, i, 2], color=c, lw=2.5, alpha=0.35)
        side.plot(t, flown[:, i, 2], color=c, lw=0.8)
    top.set_aspect("equal")
    top.set(xlabel="x (m)", ylabel="y (m)", title=f"{name}: planned (wide) vs crazyflow (thin)")
    side.set(xlabel="t (s)", ylabel="z (m)", title="altitude")
    top.legend(fontsize=7)
    save_figure(fig, path, dpi=110)
