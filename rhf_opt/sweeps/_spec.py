"""Sweep specs: which missions, plans, controllers and failure kinds, how many scenarios each
(a TOML file validated like a mission: every error names the file, the key and the value)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from pathlib import Path

from .._reading import read_utf8
from ..errors import MissionError
from ..flight._montecarlo import BACKENDS, MONTE_CARLO_DISTURBANCE, SCENARIO_KINDS
from ..flight._settings import FlightSettings
from ..mission._disturbance import MAX_INITIAL_ERROR, MAX_NOISE, MAX_WIND
from ..mission._load import load_mission
from ..mission._tables import TableReader
from ..planning._options import FitSettings
from ..planning._solve import METHODS as PLAN_METHODS

MAX_SEEDS = 1_000_000


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A validated sweep. Paths are resolved against the spec file's folder."""

    missions: tuple[str, ...]  # mission files
    plans: tuple[str, ...]  # per mission: a method name or a plan.json path
    controllers: tuple[str, ...]
    failures: tuple[str, ...]
    seeds: int
    seed: int = 0
    chunk: int = 16
    iterations: int = FitSettings().iterations  # optimizer iterations when a plan is a method
    horizon: int = FlightSettings().horizon  # MPC horizon (steps)
    initial_error: float = MONTE_CARLO_DISTURBANCE.initial_error
    wind: float = MONTE_CARLO_DISTURBANCE.wind
    noise: float = MONTE_CARLO_DISTURBANCE.noise
    source: str = "<dict>"

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("source")
        return d

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


def load_sweep(path) -> SweepSpec:
    """Read and validate a sweep spec; errors name the file, the key and the value."""
    path = Path(path)
    try:
        data = tomllib.loads(read_utf8(path))
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(f"{path}: not valid TOML ({exc})") from None
    return sweep_from_dict(data, str(path), path.parent)


def _default(key: str):
    """The spec's default of ``key`` (written once, in :class:`SweepSpec`)."""
    return SweepSpec.__dataclass_fields__[key].default


def _names(rd: TableReader, key: str, allowed: tuple, default) -> tuple[str, ...]:
    v = rd.get(key, default)
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
        raise rd.fail(key, f"expected a non-empty list of names from {', '.join(allowed)}, got {v!r}")
    for x in v:
        if x not in allowed:
            raise rd.fail(key, f"{x!r} is not one of {', '.join(allowed)}")
    if len(set(v)) != len(v):
        raise rd.fail(key, f"lists a name twice: {v!r}")
    return tuple(v)


def sweep_from_dict(data, source: str = "<dict>", root: Path | None = None) -> SweepSpec:
    """Validate a sweep spec given as a dict (the TOML's tables)."""
    root = Path.cwd() if root is None else Path(root)
    top = TableReader(data, source)
    sw = top.table("sweep")
    if "sweep" not in data:
        raise top.fail("sweep", "is required (a [sweep] table)")
    missions = sw.get("missions")
    if not isinstance(missions, list) or not missions or not all(isinstance(m, str) for m in missions):
        raise sw.fail("missions", f"expected a non-empty list of mission files, got {missions!r}")
    resolved = []
    for k, m in enumerate(missions):
        p = (root / m).resolve() if not Path(m).is_absolute() else Path(m)
        if not p.is_file():
            raise sw.fail("missions", f"entry {k} = {m!r}: no such file ({p})")
        resolved.append(str(p))
    plan = sw.get("plan", "optimized")
    if isinstance(plan, str) and plan in PLAN_METHODS:
        plans = (plan,) * len(resolved)
    elif isinstance(plan, list) and len(plan) == len(resolved) and all(isinstance(p, str) for p in plan):
        plans = []
        for k, p in enumerate(plan):
            if p in PLAN_METHODS:
                plans.append(p)
                continue
            f = (root / p).resolve() if not Path(p).is_absolute() else Path(p)
            if not f.is_file():
                raise sw.fail("plan", f"entry {k} = {p!r}: no such plan file ({f})")
            plans.append(str(f))
        plans = tuple(plans)
    else:
        raise sw.fail(
            "plan",
            f"expected one of {', '.join(PLAN_METHODS)} or a list of one plan.json (or method) "
            f"per mission ({len(resolved)}), got {plan!r}",
        )
    controllers = _names(sw, "controllers", BACKENDS, ["rollout"])
    failures = _names(sw, "failures", SCENARIO_KINDS, ["leader"])
    seeds = sw.number("seeds", 64, positive=True, integer=True)
    if seeds > MAX_SEEDS:
        raise sw.fail("seeds", f"= {seeds} is more than {MAX_SEEDS} scenarios per cell")
    spec = dict(
        seed=sw.number("seed", _default("seed"), nonneg=True, integer=True),
        **{k: sw.number(k, _default(k), positive=True, integer=True) for k in ("chunk", "iterations", "horizon")},
    )
    sw.check_unknown()
    pt = top.table("perturb")
    perturb = {}
    for key, top_value in (("initial_error", MAX_INITIAL_ERROR), ("wind", MAX_WIND), ("noise", MAX_NOISE)):
        v = pt.number(key, _default(key), nonneg=True)
        if v > top_value:
            raise pt.fail(key, f"= {v} is beyond a physical magnitude (at most {top_value})")
        perturb[key] = v
    pt.check_unknown()
    top.check_unknown({"sweep", "perturb"})
    if perturb["noise"] > 0 and "rollout" in controllers:
        raise sw.fail(
            "controllers",
            "'rollout' has no measurement model: perturb.noise applies to closed-loop "
            "controllers only; sweep the rollout without noise",
        )
    for m in resolved:
        load_mission(m)  # fail now, naming the file, not inside a worker
    return SweepSpec(tuple(resolved), plans, controllers, failures, seeds, source=source, **spec, **perturb)
