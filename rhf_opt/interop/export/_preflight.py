"""What an export checks before it writes anything a vehicle will fly.

1. The run folder is one record: a planned folder's ``trajectories.csv`` is its ``plan.json``'s
   rollout (to the file's rounding); a flown folder's (``simulate``) is the file its run wrote
   (:func:`rhf_opt.interop.read_run` checks plan.json's digest of it).
2. The run is feasible: the hard check (:func:`rhf_opt.score.violations`) of its trajectories.
3. The written curves, sampled as the vehicle evaluates them (a Crazyflie's polynomials in
   float32, PX4's setpoints as streamed), keep the mission's separation (downwash included),
   clearance and vehicle limits (:func:`rhf_opt.score.flight_violations`).
4. Every coordinate written is representable in float32 (the vehicles' arithmetic) to a tenth of
   the position error the export allows.

A violation of 2 or 3 raises :class:`rhf_opt.errors.UnsafeExport` (exit 3) unless the caller
allows an infeasible export, which then writes and records it in ``export.json``.
"""

from __future__ import annotations

import hashlib
import types

import numpy as np

from ...errors import MissionError, UnsafeExport
from ...score._safety import describe, flight_violations, violations
from ...simulation._rollout import rollout
from .._run_folder import RunFolder

#: m: how far a planned folder's trajectories.csv may lie from its plan's rollout (5 decimals
#: per coordinate are written; anything more is an edit).
RECORD_TOLERANCE = 1e-4
#: The fly scripts' file checks, written beside them.
CHECKS_SCRIPT = "fly_checks.py"
#: How a written trajectory's yaw is set: constant 0, or the direction of flight.
YAW_MODES = ("zero", "heading")
#: Violations an export.json lists (the worst first).
LISTED = 20
#: How far a written curve's speed and acceleration may pass the vehicle's limits: a fitted
#: polynomial's second derivative differs from the plan's by a few percent at sharp turns (measured:
#: 2.6% on paper_sim3d's fixed plan at a 2 cm fit); separation and clearance get no such allowance.
WRITTEN_LIMIT_TOLERANCE = 0.05


def check_flight_options(altitude: float, yaw: str = "zero") -> None:
    """Refuse an export's altitude (m, of a 2D mission) or yaw mode that makes no sense."""
    if not (isinstance(altitude, (int, float)) and np.isfinite(altitude) and altitude > 0):
        raise MissionError(f"altitude = {altitude!r}: must be a positive height in metres")
    if yaw not in YAW_MODES:
        raise MissionError(f"yaw = {yaw!r}: expected one of {', '.join(YAW_MODES)}")


def default_tolerance(mission) -> float:
    """The position error an export allows by default: a fifth of the safety margin (two
    neighbours each that far off keep three fifths of it), at least 1 mm."""
    return max(mission.vehicle.safety_margin / 5, 1e-3)


def check_record(run: RunFolder) -> None:
    """A planned run folder's trajectories are its plan's rollout (see the module doc, 1)."""
    if run.metrics is not None and "controller" in run.metrics:
        return  # a closed-loop flight: its file is checked against the digest its run recorded
    mission, csv = run.mission, run.trajectories["positions"][..., : run.mission.d]
    planned = np.asarray(rollout(mission, run.plan).positions)
    if planned.shape != csv.shape:
        raise MissionError(
            f"{run.path / 'trajectories.csv'}: {csv.shape[0]} samples, plan.json's rollout has {planned.shape[0]}: "
            "the two files disagree"
        )
    dev = np.linalg.norm(csv - planned, axis=-1)
    if dev.max() > RECORD_TOLERANCE:
        k, i = np.unravel_index(int(dev.argmax()), dev.shape)
        when = run.trajectories["t"][k]
        raise MissionError(
            f"{run.path / 'trajectories.csv'}: agent {i} at t = {when:.2f} s lies {dev[k, i]:.4g} m from plan.json's "
            "rollout: the two files disagree (edited?); export a run folder as rhf-opt wrote it"
        )


def run_violations(run: RunFolder) -> list[dict]:
    """The hard check of the run folder's trajectories (see the module doc, 2)."""
    d, data = run.mission.d, run.trajectories
    traj = types.SimpleNamespace(
        t=data["t"], **{k: data[k][..., :d] for k in ("positions", "velocities", "accelerations")}
    )
    return violations(run.mission, run.plan, traj)


def curve_violations(mission, t, pos, vel, acc) -> list[dict]:
    """The written curves' violations (see the module doc, 3): states (T, n, 3) as flown at t (T,)."""
    d = mission.d
    return flight_violations(
        mission, t, pos[..., :d], vel[..., :d], acc[..., :d], limit_tolerance=WRITTEN_LIMIT_TOLERANCE
    )


def curve_peaks(vel, acc) -> dict:
    """export.json's peaks of the written curves: speed (m/s) and acceleration (m/s^2)."""
    return {
        "written_max_speed_mps": float(np.linalg.norm(vel, axis=-1).max()),
        "written_max_accel_mps2": float(np.linalg.norm(acc, axis=-1).max()),
    }


def check_float32(pos: np.ndarray, error: float, what: str) -> None:
    """Refuse coordinates (..., 3) whose float32 steps exceed a tenth of ``error`` (m)."""
    largest = float(np.abs(pos).max())
    step = float(np.spacing(np.float32(largest)))
    if step / 2 > error / 10:
        fits = 2.0 ** np.floor(np.log2(error / 10 * 2 / 2.0**-23))  # where half a float32 step is error / 10
        raise MissionError(
            f"{what}: a coordinate reaches {largest:.6g} m, where the vehicle's float32 arithmetic steps by "
            f"{step:.3g} m, more than a tenth of the {error:g} m position error allowed; keep every "
            f"coordinate (altitude and offsets included) within {fits:.6g} m, or allow at least {5 * step:.3g} m"
        )


def verdict(found: dict[str, list[dict]], what: str, *, allow_infeasible: bool) -> dict:
    """export.json's record of the checks: ``{"feasible", "allow_infeasible", "violations"}``;
    raises :class:`UnsafeExport` naming the worst violation when any was found and the export
    is not allowed to be infeasible.

    Arguments:
        found: violations by where they were found (``"plan"``: the run's trajectories,
            ``"written"``: the curves as flown).
        allow_infeasible: write anyway (the record says so).
        what: the export's name for messages.
    """
    listed = [{**v, "found_in": where} for where, vs in found.items() for v in vs]
    if listed and not allow_infeasible:
        worst = listed[0]
        raise UnsafeExport(
            f"{what}: refused: {len(listed)} violated safety constraints; the worst ({worst['found_in']}): "
            f"{describe(worst)} (pass --allow-infeasible to write it anyway)",
            listed,
        )
    return {"feasible": not listed, "allow_infeasible": bool(allow_infeasible), "violations": listed[:LISTED]}


def flight_files(texts: dict[str, str], positions: np.ndarray, pad: float) -> dict:
    """export.json's record of what a fly script may send (fly_checks.py verifies it): each
    file's SHA-256, and the box (m, the mission's frame) of the written curves' ``positions``
    (..., 3) grown by ``pad``."""
    flat = positions.reshape(-1, 3)
    return {
        "files": {name: hashlib.sha256(text.encode("utf-8")).hexdigest() for name, text in sorted(texts.items())},
        "bounds": {"min": (flat.min(axis=0) - pad).tolist(), "max": (flat.max(axis=0) + pad).tolist()},
    }
