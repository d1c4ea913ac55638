"""PX4 export: each drone's planned path as offboard setpoints in PX4's local NED frame.

A mission's frame is x east, y north, z up (ENU); PX4's local frame is x north, y east, z down
(NED), so ``(x, y, z)_NED = (y, x, -z)_ENU``, the same for velocities and accelerations, and a
yaw measured clockwise from north. The setpoints are the plan resampled at ``rate`` Hz by cubic
Hermite interpolation of positions and velocities (accelerations linearly), written as
``px4_<agent>.csv`` (``t,x,y,z,vx,vy,vz,ax,ay,az,yaw``: s, m, m/s, m/s^2, yaw in degrees as
MAVSDK's ``yaw_deg``). ``fly_px4.py`` beside them streams them with MAVSDK-Python's offboard
``set_position_velocity_acceleration_ned``. Positions are in the mission's world frame; the
script moves them into each vehicle's own local frame, whose origin is where the vehicle's
estimator started (its spawn point, by default the ground point below its first setpoint).
The error reported is that of the file read back: its setpoints, linearly interpolated as a
vehicle sees them between ticks, against every sample of the plan.
"""

from __future__ import annotations

import io
import time
from importlib import resources

import numpy as np
import scipy.interpolate

from ... import interrupts
from ...errors import MissionError
from .._output import Output, atomic_write_text, write_json
from .._run_folder import flight_samples, read_run
from ._crazyswarm2 import heading_yaw
from ._preflight import (
    CHECKS_SCRIPT,
    check_flight_options,
    check_float32,
    check_record,
    curve_peaks,
    curve_violations,
    default_tolerance,
    flight_files,
    run_violations,
    verdict,
)

PX4_HEADER = "t,x,y,z,vx,vy,vz,ax,ay,az,yaw"
RATE_MIN, RATE_MAX = 20.0, 250.0  # PX4 wants > 2 Hz; above 250 Hz MAVLink links saturate
FLY_SCRIPT = "fly_px4.py"


def enu_to_ned(x: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) from the mission's ENU frame to PX4's NED frame."""
    return np.stack([x[..., 1], x[..., 0], -x[..., 2]], axis=-1)


def setpoints(t: np.ndarray, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, rate: float, yaw: str) -> np.ndarray:
    """One drone's setpoints (K, 11) at ``rate`` Hz, columns as :data:`PX4_HEADER`, from its
    planned samples ``pos``, ``vel``, ``acc`` (T, 3) in ENU at times ``t`` (T,)."""
    tt = t - t[0]
    ticks = np.arange(0.0, tt[-1], 1.0 / rate)
    ticks = np.append(ticks, tt[-1]) if tt[-1] - ticks[-1] > 1e-9 else ticks
    p = scipy.interpolate.CubicHermiteSpline(tt, pos, vel, axis=0)(ticks)
    v = scipy.interpolate.CubicHermiteSpline(tt, vel, acc, axis=0)(ticks)
    a = np.column_stack([np.interp(ticks, tt, acc[:, k]) for k in range(3)])
    # ENU yaw (counter-clockwise from east) -> NED yaw (clockwise from north), degrees
    psi = 90.0 - np.degrees(heading_yaw(v)) if yaw == "heading" else np.zeros(len(ticks))
    return np.column_stack([ticks, enu_to_ned(p), enu_to_ned(v), enu_to_ned(a), psi])


def csv_text(rows: np.ndarray) -> str:
    buf = io.StringIO()
    np.savetxt(buf, rows, delimiter=",", fmt="%.6f", header=PX4_HEADER, comments="")
    return buf.getvalue()


def read_setpoints(text: str) -> np.ndarray:
    """A ``px4_<agent>.csv`` file's setpoints (K, 11)."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != PX4_HEADER:
        raise MissionError(f"not a PX4 setpoint file: the header must be {PX4_HEADER!r}")
    return np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2)


def _checked(agent: int, name: str, rows: np.ndarray, t: np.ndarray, pos: np.ndarray) -> dict:
    tt = t - t[0]
    back = np.column_stack([np.interp(tt, rows[:, 0], rows[:, k]) for k in (1, 2, 3)])
    err = np.linalg.norm(back - enu_to_ned(pos), axis=1)
    start = enu_to_ned(pos[0])
    return {
        "agent": agent,
        "file": name,
        "setpoints": int(len(rows)),
        "duration_s": float(rows[-1, 0]),
        "start_ned": [float(x) for x in start],
        "spawn_ned": [float(start[0]), float(start[1]), 0.0],
        "max_position_error_m": float(err.max()),
    }


def export_px4(
    run_dir,
    out,
    *,
    rate: float = 50.0,
    altitude: float = 1.0,
    yaw: str = "zero",
    allow_infeasible: bool = False,
    force: bool = False,
) -> dict:
    """Write ``px4_<agent>.csv`` per drone, ``export.json`` and ``fly_px4.py`` into ``out``.

    Args:
        run_dir: a run folder (``plan.json``, ``trajectories.csv``, ``mission.toml``), planned or flown.
        out: output folder (refused if it already holds an export, unless ``force``).
        rate: setpoints per second, 20 to 250.
        altitude: flight height (m) of a 2D mission.
        yaw: "zero" (facing north) or "heading" (the drone's direction of flight).
        allow_infeasible: write even if the plan, or the setpoints as streamed, break a safety
            constraint (export.json records it); otherwise :class:`rhf_opt.errors.UnsafeExport`
            names the worst and nothing is written (see :mod:`._preflight`).

    Returns:
        The content of ``export.json``: per drone its file, setpoint count, start and spawn
        point (NED, world frame) and the largest distance (m) of its setpoints from the plan.
    """
    if not (isinstance(rate, (int, float)) and np.isfinite(rate) and RATE_MIN <= rate <= RATE_MAX):
        raise MissionError(f"rate = {rate!r}: must be from {RATE_MIN:g} to {RATE_MAX:g} setpoints per second")
    check_flight_options(altitude, yaw)
    t0 = time.perf_counter()
    run = read_run(run_dir)
    mission, data = run.mission, run.trajectories
    n = data["positions"].shape[1]
    names = [f"px4_{i}.csv" for i in range(n)]
    files = (*names, "export.json", FLY_SCRIPT, CHECKS_SCRIPT)
    with interrupts.stop_requests(), Output(out, files, force=force, command="export") as out:
        t = data["t"]
        pos, vel, acc = flight_samples(mission, data, altitude)
        check_float32(pos, default_tolerance(mission), f"{run_dir}: export at --altitude {altitude:g}")
        check_record(run)
        found = {"plan": run_violations(run)}
        texts, drones, streamed = [], [], []
        for i in range(n):
            interrupts.check()  # between drones: a signal stops the export, nothing written
            texts.append(csv_text(setpoints(t, pos[:, i], vel[:, i], acc[:, i], float(rate), yaw)))
            streamed.append(read_setpoints(texts[-1]))
            drones.append(_checked(i, names[i], streamed[-1], t, pos[:, i]))
        rows = np.stack(streamed, axis=1)  # (K, n, 11): every drone streams on the same ticks
        states = [enu_to_ned(rows[..., k : k + 3]) for k in (1, 4, 7)]  # NED <-> ENU is its own inverse
        found["written"] = curve_violations(mission, t[0] + rows[:, 0, 0], *states)
        result = {
            "format": "px4",
            "frame": "local NED (x north, y east, z down), the mission's world origin",
            "mission": mission.name,
            "rate_hz": float(rate),
            "yaw": yaw,
            "altitude_m": altitude if mission.d == 2 else None,
            **verdict(found, f"export of {run_dir}", allow_infeasible=allow_infeasible),
            **curve_peaks(*states[1:]),
            **flight_files(dict(zip(names, texts)), states[0], default_tolerance(mission)),
            "drones": drones,
            "max_position_error_m": max(d["max_position_error_m"] for d in drones),
            "wall_time_s": time.perf_counter() - t0,
        }
        for name, text in zip(names, texts):
            atomic_write_text(out / name, text)
        for script in (FLY_SCRIPT, CHECKS_SCRIPT):
            atomic_write_text(out / script, resources.files(__package__).joinpath(script).read_text("utf-8"))
        write_json(out / "export.json", result)
    return result
