"""Crazyswarm2 export: each drone's planned path as piecewise 7th-degree polynomials.

Crazyswarm2's ``uploadTrajectory`` reads the ``uav_trajectories`` CSV layout: one header line,
then one row per piece holding its duration and 8 coefficients each for x, y, z and yaw, in
ascending powers of the time local to the piece. The Crazyflie firmware evaluates them in float32
and keeps at most 31 pieces (its 4 KB trajectory memory, 132 bytes a piece).

The fit is a least-squares fit of the planned positions, velocities and accelerations by a
degree-7 B-spline whose interior knots have multiplicity 4, i.e. exactly the piecewise
polynomials with position, velocity, acceleration and jerk continuous at the knots; each piece's
coefficients are then its Taylor coefficients at the piece's start. The knots start uniform and
are then moved to equidistribute the local error density ``(e_m / h_m^8)^(1/8)`` of a degree-7
fit (error ~ h^8 |p^(8)|), keeping the best knot set. Every error reported is measured by reading
the written file back and evaluating it in float32 at each sample of ``trajectories.csv``, as the
firmware would.
"""

from __future__ import annotations

import dataclasses
import io
import math
import time
from importlib import resources
from pathlib import Path

import numpy as np
import scipy.interpolate
import scipy.linalg
import scipy.sparse

from ... import interrupts
from ..._arguments import integer
from ...errors import ExportError, MissionError
from .._output import Output, atomic_write_text, check_output, write_json
from .._run_folder import flight_samples, read_run
from ._chunks import CHUNK_OWN, CHUNK_PIECES, CHUNKS_MAX, Chunk, chunk_count, chunk_entries, cut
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

DEGREE = 7
PIECES_MIN, PIECES_MAX = 2, 31  # Crazyswarm2's reader needs 2 rows; the firmware holds 31
AXES = ("x", "y", "z", "yaw")
HEADER = "duration," + ",".join(f"{a}^{k}" for a in AXES for k in range(DEGREE + 1))
_KNOT_PASSES = 6  # refinements of the knot placement; the best of them is kept
FLY_SCRIPT = "fly_crazyswarm2.py"
_CHUNK_TRIES = 4  # chunked fits tried per drone, each with more pieces, before giving up


@dataclasses.dataclass(frozen=True)
class PiecewisePolynomial:
    """A Crazyswarm2 trajectory: ``durations`` (M,) s and ``coefficients`` (M, 4, 8), ascending
    powers of the local time for x, y, z (m) and yaw (rad)."""

    durations: np.ndarray
    coefficients: np.ndarray

    def evaluate(self, t: np.ndarray, derivative: int = 0, dtype=np.float32) -> np.ndarray:
        """Values (T, 4) at times ``t`` (clamped to the trajectory), evaluated like the firmware:
        piece by cumulative duration, Horner's rule in ``dtype``."""
        dur = self.durations.astype(dtype)
        starts = np.concatenate([[0], np.cumsum(dur)[:-1]]).astype(dtype)
        t = np.clip(np.asarray(t, dtype), 0, np.sum(dur, dtype=dtype))
        k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(dur) - 1)
        tau = (t - starts[k]).astype(dtype)
        c = self.coefficients.astype(dtype)[k]  # (T, 4, 8)
        powers = np.arange(DEGREE + 1)
        for _ in range(derivative):  # d/dtau of sum c_j tau^j
            c = c[..., 1:] * powers[1 : c.shape[-1]].astype(dtype)
        out = np.zeros(c.shape[:2], dtype)
        for j in range(c.shape[-1] - 1, -1, -1):
            out = out * tau[:, None] + c[..., j]
        return out


def csv_text(poly: PiecewisePolynomial) -> str:
    """The ``uav_trajectories`` CSV (17 significant digits: float32 rounding happens on board)."""
    rows = [HEADER]
    for h, c in zip(poly.durations, poly.coefficients):
        rows.append(",".join(f"{v:.17g}" for v in (h, *c.reshape(-1))))
    return "\n".join(rows) + "\n"


def write_csv(path, poly: PiecewisePolynomial) -> None:
    """:func:`csv_text` written atomically to ``path``."""
    atomic_write_text(path, csv_text(poly))


def read_csv(source) -> PiecewisePolynomial:
    """A trajectory file (a path or its text) read the way Crazyswarm2 does
    (``np.loadtxt(..., skiprows=1)``)."""
    if isinstance(source, str) and "\n" in source:
        source = io.StringIO(source)
    data = np.loadtxt(source, delimiter=",", skiprows=1, usecols=range(1 + 4 * (DEGREE + 1)), ndmin=2)
    return PiecewisePolynomial(data[:, 0], data[:, 1:].reshape(-1, 4, DEGREE + 1))


def _spline_knots(breaks: np.ndarray) -> np.ndarray:
    """B-spline knot vector of degree 7 whose pieces meet C3 at ``breaks`` (multiplicity 4)."""
    inner = np.repeat(breaks[1:-1], DEGREE - 3)
    return np.concatenate([np.full(DEGREE + 1, breaks[0]), inner, np.full(DEGREE + 1, breaks[-1])])


def _fit(t: np.ndarray, samples: np.ndarray, breaks: np.ndarray) -> scipy.interpolate.BSpline:
    """Least-squares C3 degree-7 spline through ``samples`` (3, T, C): values and their first and
    second derivatives of C channels. Derivative rows are weighted by a time scale (the mean
    piece over the degree) so that a velocity error counts like the position error it causes."""
    knots = _spline_knots(breaks)
    nb = len(knots) - DEGREE - 1
    unit = scipy.interpolate.BSpline(knots, np.eye(nb), DEGREE)
    scale = float(np.mean(np.diff(breaks))) / DEGREE
    # each row has at most DEGREE + 1 nonzeros: the normal equations are cheap in sparse form
    design = scipy.sparse.csr_array(np.concatenate([scale**r * unit(t, nu=r) for r in range(3)]))
    target = np.concatenate([scale**r * samples[r] for r in range(3)])
    normal = (design.T @ design).toarray()
    coef = scipy.linalg.cho_solve(scipy.linalg.cho_factor(normal), design.T @ target)
    return scipy.interpolate.BSpline(knots, coef, DEGREE)


def _piecewise(spline: scipy.interpolate.BSpline, breaks: np.ndarray) -> np.ndarray:
    """Coefficients (M, C, 8) in ascending powers of the local time: the Taylor coefficients
    p^(j)(start) / j! of each piece (exact: a piece is one polynomial)."""
    starts = breaks[:-1]
    taylor = [spline(starts, nu=j) / math.factorial(j) for j in range(DEGREE + 1)]  # each (M, C)
    return np.stack(taylor, axis=-1)


def _piece_errors(t, values, spline, breaks) -> tuple[float, np.ndarray]:
    piece = np.clip(np.searchsorted(breaks, t, side="right") - 1, 0, len(breaks) - 2)
    err = np.linalg.norm(spline(t)[:, :3] - values[:, :3], axis=1)
    per_piece = np.zeros(len(breaks) - 1)
    np.maximum.at(per_piece, piece, err)
    return float(err.max()), per_piece


def fit_trajectory(
    t: np.ndarray,
    positions: np.ndarray,
    velocities: np.ndarray,
    accelerations: np.ndarray,
    yaw: np.ndarray | None = None,
    pieces: int = PIECES_MAX,
) -> PiecewisePolynomial:
    """Fit ``pieces`` C3-continuous degree-7 pieces to one drone's samples.

    Args:
        t: (T,) sample times from 0.
        positions, velocities, accelerations: (T, 3).
        yaw: (T,) unwrapped yaw (rad), or None for a constant 0.
        pieces: number of pieces, 2 or more (one Crazyflie load holds 31).
    """
    t = np.asarray(t, dtype=np.float64)
    t = t - t[0]
    yaw = np.zeros_like(t) if yaw is None else np.asarray(yaw, dtype=np.float64)
    dt = float(np.median(np.diff(t)))
    yaw_rate = np.gradient(yaw, t)
    samples = np.stack(
        [
            np.column_stack([positions, yaw]),
            np.column_stack([velocities, yaw_rate]),
            np.column_stack([accelerations, np.gradient(yaw_rate, t)]),
        ]
    )
    end = t[-1]
    h_min = max(4 * dt, end / (8 * pieces))  # every piece keeps a few samples
    breaks = np.linspace(0.0, end, pieces + 1)
    best = None
    for _ in range(_KNOT_PASSES):
        spline = _fit(t, samples, breaks)
        err, per_piece = _piece_errors(t, samples[0], spline, breaks)
        if best is None or err < best[0]:
            best = (err, spline, breaks)
        # equidistribute the error density of a degree-7 fit, damped by averaging with the old breaks
        h = np.diff(breaks)
        density = np.maximum(per_piece, 1e-9) ** (1 / (DEGREE + 1)) / h
        cum = np.concatenate([[0.0], np.cumsum(density * h)])
        new = np.interp(np.linspace(0, cum[-1], pieces + 1), cum, breaks)
        breaks = _with_min_spacing(0.5 * (breaks + new), h_min)
    _, spline, breaks = best
    coeffs = _piecewise(spline, breaks)
    if not np.any(yaw):
        coeffs[:, 3] = 0.0
    return PiecewisePolynomial(np.diff(breaks), coeffs)


def _with_min_spacing(knots: np.ndarray, h_min: float) -> np.ndarray:
    """Breaks (ends fixed) with every interval at least ``h_min`` (pushed forward, then back)."""
    k = knots.copy()
    for i in range(1, len(k) - 1):
        k[i] = max(k[i], k[i - 1] + h_min)
    for i in range(len(k) - 2, 0, -1):
        k[i] = min(k[i], k[i + 1] - h_min)
    return k


def heading_yaw(velocities: np.ndarray, min_speed: float = 0.05) -> np.ndarray:
    """The direction of flight (rad, unwrapped), held while the drone is slower than ``min_speed``."""
    speed = np.linalg.norm(velocities[:, :2], axis=1)
    raw = np.arctan2(velocities[:, 1], velocities[:, 0])
    moving = speed >= min_speed
    if not moving.any():
        return np.zeros(len(velocities))
    idx = np.where(moving, np.arange(len(raw)), 0)
    idx = np.maximum.accumulate(idx)
    idx[: np.argmax(moving)] = np.argmax(moving)  # before the first motion: the first heading
    return np.unwrap(raw[idx])


def _yaml_fragment(mission_name: str, starts: list[list[float]]) -> str:
    lines = [
        f"# Crazyswarm2 robots for the rhf-opt plan of mission {mission_name!r}.",
        "# Merge into crazyflie/config/crazyflies.yaml; set each uri to that drone's radio address.",
        "# initial_position is the ground point below the drone's first planned position: take off,",
        "# go_to(start) and startTrajectory(..., relative=False) (see the README).",
        "robots:",
    ]
    for i, (x, y, _) in enumerate(starts):
        lines += [
            f"  cf{i}:",
            "    enabled: true",
            f"    uri: radio://0/80/2M/E7E7E7E7{i:02X}",
            f"    initial_position: [{x:.4f}, {y:.4f}, 0.0]",
            "    type: cf21",
        ]
    return "\n".join(lines) + "\n"


def export_crazyswarm2(
    run_dir,
    out,
    *,
    pieces: int = PIECES_MAX,
    tolerance: float | None = None,
    altitude: float = 1.0,
    yaw: str = "zero",
    allow_infeasible: bool = False,
    force: bool = False,
) -> dict:
    """Write each drone's trajectory, ``export.json``, ``crazyflies.yaml`` and
    ``fly_crazyswarm2.py`` into ``out``.

    A drone whose flight fits ``pieces`` pieces within ``tolerance`` gets one file,
    ``drone_<agent>.csv``; a longer one is fitted with as many pieces as the tolerance needs and
    cut into chunks of at most 15 pieces flown from a double buffer (``drone_<agent>_<k>.csv``,
    see :mod:`rhf_opt.interop.export._chunks`). Each drone's ``"chunks"`` in ``export.json`` say
    which file starts when, in which trajectory id and at which piece offset.

    Args:
        run_dir: a run folder (``plan.json``, ``trajectories.csv``, ``mission.toml``).
        out: output folder (refused if it already holds an export, unless ``force``).
        pieces: polynomial pieces of a single-load flight, 2 to 31.
        tolerance: largest position error (m) allowed anywhere (default: a fifth of the
            mission's safety margin); if even the chunked fit cannot meet it, nothing is written
            and :class:`ExportError` names the drone and the error.
        altitude: flight height (m) of a 2D mission.
        yaw: "zero" (constant 0) or "heading" (the drone's direction of flight).
        allow_infeasible: write even if the plan, or the written polynomials evaluated in
            float32 as the firmware does, break a safety constraint (export.json records it);
            otherwise :class:`rhf_opt.errors.UnsafeExport` names the worst and nothing is written
            (see :mod:`._preflight`).

    Returns:
        The content of ``export.json``.
    """
    integer("pieces", pieces, PIECES_MIN, PIECES_MAX)  # Crazyswarm2 reads 2 rows or more; the firmware holds 31
    if tolerance is not None and not (np.isfinite(tolerance) and tolerance > 0):
        raise MissionError(f"tolerance = {tolerance!r}: must be a positive number of metres")
    check_flight_options(altitude, yaw)
    t0 = time.perf_counter()
    run = read_run(run_dir)
    mission, data = run.mission, run.trajectories
    tolerance = default_tolerance(mission) if tolerance is None else float(tolerance)
    n = data["positions"].shape[1]
    # every file an export may leave here: an older export's chunks are checked and replaced too
    fixed = ("export.json", "crazyflies.yaml", FLY_SCRIPT, CHECKS_SCRIPT)
    old = sorted(p.name for p in Path(out).glob("drone_*.csv")) if Path(out).is_dir() else []
    files = sorted({*fixed, *(f"drone_{i}.csv" for i in range(n)), *old})
    check_output(out, force=force, files=files)
    with interrupts.stop_requests():
        t = data["t"]
        pos, vel, acc = flight_samples(mission, data, altitude)
        check_float32(pos, tolerance, f"{run_dir}: export at --altitude {altitude:g}")
        check_record(run)
        found = {"plan": run_violations(run)}
        drones, texts, flown = [], {}, []
        for i in range(n):
            interrupts.check()  # between drones: a signal stops the export, nothing written
            yaw_i = heading_yaw(vel[:, i]) if yaw == "heading" else None
            entry, written, states = _drone(i, t, pos[:, i], vel[:, i], acc[:, i], yaw_i, pieces, tolerance)
            if entry["max_position_error_m"] > tolerance:
                raise ExportError(
                    f"{run_dir}: drone {i} cannot be fitted within --tolerance {tolerance:g} m "
                    f"(error reached {entry['max_position_error_m']:.3g} m over {entry['duration_s']:.1f} s "
                    f"with {entry['pieces']} pieces); raise --tolerance or stream setpoints instead"
                )
            drones.append(entry)
            texts.update(written)
            flown.append(states)
        ts, states = flown[0][0], [np.stack([f[1][k] for f in flown], axis=1) for k in range(3)]
        found["written"] = curve_violations(mission, t[0] + ts, *states)
        record = verdict(found, f"export of {run_dir}", allow_infeasible=allow_infeasible) | curve_peaks(*states[1:])
        record |= flight_files(texts, states[0], tolerance)
        result = {
            "format": "crazyswarm2",
            "mission": mission.name,
            "pieces_max": PIECES_MAX,
            "chunk_pieces_max": CHUNK_PIECES,
            "yaw": yaw,
            "altitude_m": altitude if mission.d == 2 else None,
            "tolerance_m": tolerance,
            **record,
            "drones": drones,
            "max_position_error_m": max(r["max_position_error_m"] for r in drones),
            "max_velocity_error_mps": max(r["max_velocity_error_mps"] for r in drones),
            "wall_time_s": time.perf_counter() - t0,
        }
        with Output(out, sorted({*files, *texts}), force=force, writes={*fixed, *texts}, command="export") as out:
            for name, text in texts.items():
                atomic_write_text(out / name, text)
            atomic_write_text(out / "crazyflies.yaml", _yaml_fragment(mission.name, [r["start"] for r in drones]))
            for script in (FLY_SCRIPT, CHECKS_SCRIPT):
                atomic_write_text(out / script, resources.files(__package__).joinpath(script).read_text("utf-8"))
            write_json(out / "export.json", result)
    return result


def _drone(i, t, pos, vel, acc, yaw, pieces, tolerance) -> tuple[dict, dict[str, str], tuple]:
    """One drone's export.json entry and files: one load if ``pieces`` meet the tolerance, else
    chunks of a fit with the pieces a degree-7 error (~ h^8) needs, one more chunk at a time; and
    its flight as the written files fly it (:func:`_flown`): times (S,) and states (S, 3)."""
    tt = t - t[0]
    ts = np.sort(np.concatenate([tt, (tt[1:] + tt[:-1]) / 2]))  # the samples and their midpoints
    poly = fit_trajectory(t, pos, vel, acc, yaw, pieces)
    text = csv_text(poly)
    states = _flown([(0.0, read_csv(text))], ts)
    p_err, v_err = _errors(states, pos, vel)
    entry = {"agent": i, "file": f"drone_{i}.csv", "pieces": int(len(poly.durations))}
    files, chunks = {entry["file"]: text}, [Chunk(0, 0, len(poly.durations), 0.0, float(tt[-1]))]
    count = _chunks_needed(pieces, p_err.max(), tolerance)
    most = max(2, int(tt[-1] / (4 * float(np.median(np.diff(tt))))) - 1)  # every piece keeps a few samples
    for _ in range(_CHUNK_TRIES):
        if p_err.max() <= tolerance or count > CHUNKS_MAX or len(poly.durations) >= most:
            break
        interrupts.check()
        poly = fit_trajectory(t, pos, vel, acc, yaw, min(count * CHUNK_OWN, most))
        chunks = cut(poly.durations)
        files = {f"drone_{i}_{c.index}.csv": csv_text(_piece_range(poly, c.first, c.pieces)) for c in chunks}
        states = _flown([(c.start_s, read_csv(text)) for c, text in zip(chunks, files.values())], ts)
        p_err, v_err = _errors(states, pos, vel)
        entry = {"agent": i, "file": f"drone_{i}_0.csv", "pieces": int(len(poly.durations))}
        count = max(count + 1, _chunks_needed(len(poly.durations), p_err.max(), tolerance))
    names = list(files)
    entry.update(
        chunks=[{**e, "file": f} for e, f in zip(chunk_entries(chunks, f"drone_{i}"), names)],
        duration_s=float(tt[-1]),
        start=[float(v) for v in pos[0]],
        max_position_error_m=float(p_err.max()),
        max_velocity_error_mps=float(v_err.max()),
    )
    return entry, files, (ts, states)


def _chunks_needed(pieces: int, error: float, tolerance: float) -> int:
    """Chunks for the pieces a degree-7 fit needs to bring ``error`` to ``tolerance`` (error ~ h^8)."""
    return chunk_count(int(pieces * (max(error, 1e-12) / tolerance) ** (1 / (DEGREE + 1))) + 1)


def _piece_range(poly: PiecewisePolynomial, first: int, count: int) -> PiecewisePolynomial:
    return PiecewisePolynomial(poly.durations[first : first + count], poly.coefficients[first : first + count])


def _flown(loads, ts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities, accelerations (S, 3) at times ``ts`` (S,) of the loads
    ``[(start_s, read-back trajectory)]``, each flown from its start until the next one starts,
    evaluated in float32 on the chunk's own clock (as the firmware does after startTrajectory)."""
    out = [np.empty((len(ts), 3)) for _ in range(3)]
    bounds = [s for s, _ in loads[1:]] + [np.inf]
    for (start, back), stop in zip(loads, bounds):
        k = (ts >= start - 1e-9) & (ts < stop - 1e-9) if np.isfinite(stop) else ts >= start - 1e-9
        for derivative, x in enumerate(out):
            x[k] = back.evaluate(ts[k] - start, derivative)[:, :3]
    return tuple(out)


def _errors(states, pos, vel) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity errors (T,) of flown states at the samples (every other of :func:`_flown`'s)."""
    return np.linalg.norm(states[0][::2] - pos, axis=1), np.linalg.norm(states[1][::2] - vel, axis=1)
