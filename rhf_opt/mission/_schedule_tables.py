"""The ``[maneuver]`` and ``[reorganization]`` tables of a mission file: the shape keyframes, the
relabelling blend and the prescribed switch schedule, each read into the Mission fields it sets."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..geometry._affine import affine_rank
from ._mission import Keyframe
from ._schema import default, keys
from ._shape_checks import blend_issue, keyframe_issue
from ._tables import TableReader


def _keyframes(m: TableReader, d: int, horizon: float) -> list[Keyframe]:
    keyframes: list[Keyframe] = []
    for kr in m.tables("keyframes", "{ t = ..., A = [[...]] }"):
        mat = kr.array("A", f"a {d}x{d} matrix")
        if mat is None or mat.shape != (d, d):
            raise kr.fail("A", f"expected a {d}x{d} matrix")
        issue = keyframe_issue(mat)
        if issue:
            raise kr.fail("A", f"= {mat.tolist()} {issue}")
        time = kr.number("t", nonneg=True)
        if time > horizon:
            raise kr.fail("t", f"= {time} s is beyond time.horizon = {horizon} s")
        if keyframes and time <= keyframes[-1].time:
            raise kr.fail("t", f"= {time} must be after the previous keyframe's {keyframes[-1].time}")
        if keyframes:
            issue = blend_issue(keyframes[-1].matrix, mat)
            if issue:
                raise kr.fail("A", f"= {mat.tolist()} after {keyframes[-1].matrix.tolist()}: {issue}")
        kr.check_unknown({"A", "t"})
        keyframes.append(Keyframe(time, mat))
    return keyframes


class _ManeuverTable(NamedTuple):
    """``[maneuver]`` as read: the Mission fields it sets."""

    maneuver: str
    transition: float
    keyframes: tuple[Keyframe, ...]
    optimize_shape: bool
    scale: tuple[float, float]


class _ReorganizationTable(NamedTuple):
    """``[reorganization]`` as read: the Mission fields it sets."""

    max_reorganizations: int
    switch_times: tuple[float, ...]
    leader_schedule: tuple[tuple[int, ...], ...]
    comm_range: float
    formation_error_threshold: float
    heartbeat_timeout: float


def read_maneuver(rd: TableReader, d: int, horizon: float) -> _ManeuverTable:
    m = rd.table("maneuver")
    kind = m.get("kind", default("maneuver", "kind"))
    if kind not in ("heading", "free"):
        raise m.fail("kind", f"= {kind!r}: expected 'heading' (A = R(psi) S) or 'free'")
    transition = m.number("transition", default("maneuver", "transition"), positive=True)
    if transition > horizon / 2:
        raise m.fail(
            "transition",
            f"= {transition} s: a relabelling blend cannot take more than half the horizon ({horizon} s)",
        )
    keyframes = _keyframes(m, d, horizon)
    optimize_shape = m.get("optimize_shape", not keyframes)
    if not isinstance(optimize_shape, bool):
        raise m.fail("optimize_shape", f"= {optimize_shape!r}: expected true or false")
    scale = m.array("scale", "[min, max] singular values of a shape keyframe", default("maneuver", "scale"), ndim=1)
    if scale.shape != (2,) or not 0 < scale[0] <= 1 <= scale[1] <= 10:
        raise m.fail("scale", f"= {scale.tolist()}: expected [min, max] with 0 < min <= 1 <= max <= 10")
    if optimize_shape:
        for k, key in enumerate(keyframes):
            sv = np.linalg.svd(key.matrix, compute_uv=False)
            det = np.linalg.det(key.matrix)
            if det <= 0 or sv.min() < scale[0] - 1e-9 or sv.max() > scale[1] + 1e-9:
                raise m.fail(
                    f"keyframes[{k}].A",
                    f"has singular values {np.round(sv, 4).tolist()} (det {det:.3g}) outside maneuver.scale = "
                    f"{scale.tolist()}; the optimizer keeps each keyframe a rotation-scaling within the scale "
                    "(or set optimize_shape = false)",
                )
    m.check_unknown(keys("maneuver"))
    return _ManeuverTable(kind, transition, tuple(keyframes), optimize_shape, (float(scale[0]), float(scale[1])))


def read_reorganization(rd: TableReader, nominal: np.ndarray, n_l: int, horizon: float) -> _ReorganizationTable:
    n, d = nominal.shape
    ro = rd.table("reorganization")
    max_reorg = ro.number("max", default("reorganization", "max"), integer=True, nonneg=True)
    switch = ro.get("switch_times", [])
    if not isinstance(switch, list) or not all(isinstance(s, (int, float)) and not isinstance(s, bool) for s in switch):
        raise ro.fail("switch_times", f"expected a list of times, got {switch!r}")
    if any(not 0 < s < horizon for s in switch) or any(b <= a for a, b in zip(switch, switch[1:])):
        raise ro.fail("switch_times", f"= {switch}: must increase strictly within (0, {horizon})")
    if len(switch) > max_reorg:
        raise ro.fail("switch_times", f"has {len(switch)} switches, more than reorganization.max = {max_reorg}")
    schedule = ro.get("leaders", [])
    if not isinstance(schedule, list):
        raise ro.fail("leaders", f"= {schedule!r}: expected a list of leader sets, one per segment (e.g. [[0, 1, 2]])")
    if schedule and len(schedule) != len(switch) + 1:
        raise ro.fail("leaders", f"expected {len(switch) + 1} leader sets (one per segment), got {len(schedule)}")
    for k, s in enumerate(schedule):
        agents = isinstance(s, list) and all(isinstance(i, int) and 0 <= i < n for i in s)
        if not agents or len(s) != n_l or len(set(s)) != n_l:
            raise ro.fail(f"leaders[{k}]", f"= {s!r}: expected {n_l} distinct agent indices in 0..{n - 1}")
        if affine_rank(nominal[s]) < d + 1:
            raise ro.fail(f"leaders[{k}]", f"= {s}: the slots do not affinely span R^{d}")
    out = _ReorganizationTable(
        max_reorg,
        tuple(float(s) for s in switch),
        tuple(tuple(s) for s in schedule),
        *(ro.number(k, default("reorganization", k), positive=True)
          for k in ("comm_range", "formation_error_threshold", "heartbeat_timeout")),
    )  # fmt: skip
    ro.check_unknown(keys("reorganization"))
    return out
