"""Sweeps: missions x controllers x failure kinds x seeds, on a local process pool or a Dask cluster.

A sweep spec (TOML, validated like a mission file) names the missions, how to plan them, the
controllers ("rollout" is the batched JAX loop; osqp, casadi, casadi_rti, pd fly in closed loop),
the failure kinds and how many scenarios each (mission, controller, failure) cell flies. Every
scenario is drawn by :func:`rhf_opt.flight.sample_scenarios` from its own seed sequence, so a cell of a sweep
gives the numbers of ``montecarlo`` with the same seed, and ``sweep.json`` is the same for one
worker, many workers or a cluster (apart from its timings).

Work is cut into tasks of ``chunk`` scenarios of one cell. Each mission is planned once (one
task per mission, first) and its plan is shipped with every task. A task that raises, or whose
worker dies, is retried once and then recorded as error rows; every finished chunk is written
atomically under ``OUT/chunks/``, so an interrupted sweep resumes where it stopped.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import dataclasses
import json
import multiprocessing
import os
import time
from collections.abc import Mapping
from pathlib import Path

from .. import _sweep_worker, interrupts
from .._arguments import integer
from ..errors import MissionError
from ..interop._output import Output, write_json
from ..interop._run_folder import read_metrics, read_plan
from ._report import report
from ._spec import PLAN_METHODS, SweepSpec, load_sweep, sweep_from_dict

OUTPUTS = ("sweep.json", "runs.csv", "sweep.md", "sweep.png", "spec.json")


@dataclasses.dataclass(frozen=True)
class _Chunk:
    cell: tuple[str, str, str]  # (mission name, controller, failure)
    mission: int
    start: int
    stop: int

    @property
    def key(self) -> str:
        return f"{self.mission}-{self.cell[1]}-{self.cell[2]}-{self.start:07d}"


def _error_rows(chunk: _Chunk, message: str) -> list[dict]:
    return [
        {
            "scenario": k,
            "agent": None,
            "failure_time_s": None,
            "success": False,
            "collision": False,
            "waypoints": False,
            "settled": False,
            "landed": False,
            "recovery_time_s": None,
            "max_formation_error_m": None,
            "error": message,
        }
        for k in range(chunk.start, chunk.stop)
    ]


def _engine(executor) -> str:
    name = type(executor).__module__
    return (
        "dask"
        if name.startswith("distributed")
        else ("process-pool" if isinstance(executor, cf.ProcessPoolExecutor) else type(executor).__name__)
    )


def _local_pool(workers: int) -> cf.ProcessPoolExecutor:
    # spawn: a forked JAX runtime is not safe to use in the child
    return cf.ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_sweep_worker.setup
    )


def sweep(
    spec,
    executor: cf.Executor | None = None,
    *,
    out=None,
    workers: int | None = None,
    resume: bool = False,
    force: bool = False,
    progress: bool = False,
    on_chunk=None,
) -> dict:
    """Run a sweep; returns a :class:`rhf_opt.Result` (``metrics``: ``cells``, one summary per
    mission x controller x failure kind, and ``runs``; ``stats``: the spec, ``wall_time_s``,
    ``workers``, ``engine``; ``record()`` is sweep.json) and, with ``out``, writes the sweep's files.

    Args:
        spec: a :class:`SweepSpec`, or the path of a spec TOML.
        executor: any ``concurrent.futures.Executor``, e.g. a Dask ``Client(...).get_executor()``;
            default: a local process pool (spawn) of ``workers`` processes (default: the cores).
        out: output folder (``sweep.json``, ``runs.csv``, ``sweep.md``, ``sweep.png`` and the
            finished chunks under ``chunks/``); None keeps everything in memory.
        resume: skip the chunks already written in ``out`` by the same spec.
        force: overwrite a finished sweep in ``out``.
        progress: a progress bar over chunks on stderr.
        on_chunk: called as ``on_chunk(done, total)`` after each finished chunk.
    """
    spec = _as_spec(spec)
    if workers is not None:
        integer("workers", workers, 1, 1024)
    with interrupts.stop_requests():
        if out is None:
            return _run(spec, executor, None, workers, resume, progress, on_chunk)
        out = Path(out)
        if resume:
            _check_resumable(out, spec)
        files = OUTPUTS + ("chunks", "plans")
        with Output(out, () if resume else files, force=force, command="rhf-opt sweep") as folder:
            (folder / "chunks").mkdir(exist_ok=True)
            (folder / "plans").mkdir(exist_ok=True)
            write_json(folder / "spec.json", {"digest": spec.digest(), "source": spec.source, "spec": spec.to_dict()})
            return _run(spec, executor, folder, workers, resume, progress, on_chunk)


def _as_spec(spec) -> SweepSpec:
    """A :class:`SweepSpec` from a spec, a spec file's path or a spec document (a dict)."""
    if isinstance(spec, SweepSpec):
        return spec
    if isinstance(spec, (str, os.PathLike)):
        return load_sweep(spec)
    if isinstance(spec, Mapping):
        return sweep_from_dict(spec)
    raise TypeError(f"spec: expected a SweepSpec, a spec file's path or a spec dict, got {type(spec).__name__}")


def _check_resumable(out: Path, spec: SweepSpec) -> None:
    """``out`` holds a sweep of the same spec (``spec.json`` whole and matching)."""
    path = out / "spec.json"
    if not path.is_file():
        raise MissionError(f"--resume: {out} holds no sweep to resume (no spec.json)")
    old = read_metrics(path)  # any JSON object, validated on read
    if old.get("digest") != spec.digest():
        raise MissionError(
            f"--resume: {out} was started with another spec ({old.get('source')}); use a new --out or the same spec"
        )


def _run(spec: SweepSpec, executor, out: Path | None, workers, resume: bool, progress: bool, on_chunk) -> dict:
    t0 = time.perf_counter()
    chunks_dir = None if out is None else out / "chunks"
    stop_requested = interrupts.requested
    names = [_sweep_worker.cached_mission(m).name for m in spec.missions]
    if len(set(names)) != len(names):
        raise MissionError(f"{spec.source}: sweep.missions: two missions share a name ({names}); names key the results")
    own = executor is None
    n_workers = workers or os.cpu_count() or 1
    if own:
        executor = _local_pool(n_workers)
    engine = _engine(executor)
    chunks = [
        _Chunk((names[mi], c, f), mi, s, min(s + spec.chunk, spec.seeds))
        for mi in range(len(names))
        for c in spec.controllers
        for f in spec.failures
        for s in range(0, spec.seeds, spec.chunk)
    ]
    results: dict[str, list[dict]] = {}
    if chunks_dir is not None and resume:
        for ch in chunks:
            f = chunks_dir / f"{ch.key}.json"
            if f.is_file():
                results[ch.key] = _read_chunk(f, ch)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(chunks), initial=len(results), desc="sweep chunks", unit="chunk")
    try:
        plans = _plans(spec, executor, names, out, stop_requested)
        executor = _drain(
            spec,
            executor,
            own,
            n_workers,
            chunks,
            plans,
            results,
            chunks_dir,
            lambda: (bar.update(1) if bar else None, on_chunk and on_chunk(len(results), len(chunks))),
            stop_requested,
        )
    finally:
        if bar is not None:
            bar.close()
        if own:
            _stop_pool(executor, wait=not stop_requested())
    interrupts.check()  # stopped: the finished chunks are on disk for --resume
    return report(spec, names, chunks, results, out, engine, n_workers if own else None, time.perf_counter() - t0)


def _read_chunk(path: Path, ch: _Chunk) -> list[dict]:
    """A finished chunk's rows, validated: one row per scenario of the chunk, in order."""
    try:
        rows = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise MissionError(f"{path}: not a finished chunk ({exc}); delete it to fly that chunk again") from None
    want = list(range(ch.start, ch.stop))
    if not isinstance(rows, list) or [r.get("scenario") if isinstance(r, dict) else None for r in rows] != want:
        raise MissionError(
            f"{path}: expected the rows of scenarios {ch.start} to {ch.stop - 1}; delete it to fly that chunk again"
        )
    return rows


def _wait(futures, stop_requested, return_when=cf.FIRST_COMPLETED):
    """``cf.wait`` that returns early (with nothing done) once a stop was requested, cancelling
    what has not started."""
    while True:
        done, pending = cf.wait(futures, timeout=0.25, return_when=return_when)
        if done or not pending:
            return done
        if stop_requested():
            for fut in pending:
                fut.cancel()
            interrupts.check()


def _stop_pool(executor: cf.ProcessPoolExecutor, wait: bool) -> None:
    """Shut a local pool down; after a stop request its workers are ended at once (a running task
    would otherwise keep the process alive to its end)."""
    if not wait:
        for proc in list(getattr(executor, "_processes", {}).values()):  # CPython's pool keeps them here
            proc.terminate()
    executor.shutdown(wait=wait, cancel_futures=True)


def _plans(spec: SweepSpec, executor, names, out, stop_requested) -> list[dict]:
    """One plan per mission: read from a plan.json, reused from ``out/plans`` or planned on a worker."""
    plans: list = [None] * len(names)
    futures = {}
    for mi, how in enumerate(spec.plans):
        saved = None if out is None else out / "plans" / f"{names[mi]}.json"
        if how not in PLAN_METHODS:
            p = read_plan(how, _sweep_worker.cached_mission(spec.missions[mi]))
            plans[mi] = {"mission": names[mi], **p.to_dict()}
        elif saved is not None and saved.is_file():
            p = read_plan(saved, _sweep_worker.cached_mission(spec.missions[mi]))
            plans[mi] = {"mission": names[mi], **p.to_dict()}
        else:
            futures[executor.submit(_sweep_worker.plan_task, spec.missions[mi], how, spec.iterations, spec.seed)] = mi
    remaining = set(futures)
    while remaining:
        for fut in _wait(remaining, stop_requested):
            remaining.discard(fut)
            mi = futures[fut]
            plans[mi] = fut.result()  # a mission that cannot be planned stops the sweep, naming it
            if out is not None:
                write_json(out / "plans" / f"{names[mi]}.json", plans[mi])
    return plans


def _drain(spec, executor, own, n_workers, chunks, plans, results, chunks_dir, tick, stop_requested):
    """Run the chunks not in ``results``, at most two per worker in flight; retry each once;
    rebuild a broken local pool (every chunk in flight then counts one attempt)."""
    todo = collections.deque(ch for ch in chunks if ch.key not in results)
    attempts = collections.Counter()
    spec_d = spec.to_dict()
    running: dict = {}

    def finish(ch, rows):
        results[ch.key] = rows
        if chunks_dir is not None:
            write_json(chunks_dir / f"{ch.key}.json", rows)
        tick()

    def retry(ch, message):
        attempts[ch.key] += 1
        if attempts[ch.key] >= 2:
            finish(ch, _error_rows(ch, message))
        else:
            todo.append(ch)

    while todo or running:
        while todo and len(running) < 2 * n_workers:
            ch = todo.popleft()
            running[
                executor.submit(
                    _sweep_worker.chunk_task,
                    spec.missions[ch.mission],
                    plans[ch.mission],
                    ch.cell[1],
                    ch.cell[2],
                    ch.start,
                    ch.stop,
                    spec_d,
                )
            ] = ch
        done = _wait(running, stop_requested)
        broken = False
        for fut in done:
            ch = running.pop(fut)
            try:
                finish(ch, fut.result())
            except cf.process.BrokenProcessPool:
                broken = True
                retry(ch, "its worker process died")
            except Exception as exc:  # noqa: BLE001 - a failed task is retried, then recorded
                retry(ch, f"{type(exc).__name__}: {exc}")
        if broken and stop_requested():  # the workers died with a signal to the whole group
            interrupts.check()
        if broken:
            if not own:
                raise MissionError("the executor's worker pool broke; rerun with --resume")
            for ch in running.values():
                retry(ch, "its worker process died")
            running = {}
            _stop_pool(executor, wait=False)
            executor = _local_pool(n_workers)
    return executor
