"""A finished sweep's report: one row per scenario, one cell per (mission, controller, failure),
the Markdown table and the success-rate figure."""

from __future__ import annotations

import csv
import io

import numpy as np

from ..flight._montecarlo import wilson_interval
from ..interop._output import atomic_write_text, write_json
from ..result import Result

ROW_COLUMNS = [
    "mission",
    "controller",
    "failure",
    "scenario",
    "agent",
    "failure_time_s",
    "success",
    "collision",
    "waypoints",
    "settled",
    "landed",
    "recovery_time_s",
    "max_formation_error_m",
    "error",
]


def report(spec, names, chunks, results, out, engine, workers, wall) -> Result:
    """The sweep's :class:`rhf_opt.Result` from the finished chunks (``record()`` is sweep.json);
    with ``out``, the sweep's files too."""
    rows = []
    for ch in chunks:
        for r in results[ch.key]:
            rows.append({"mission": ch.cell[0], "controller": ch.cell[1], "failure": ch.cell[2], **r})
    cells = []
    for mission in names:
        for controller in spec.controllers:
            for kind in spec.failures:
                sel = [r for r in rows if (r["mission"], r["controller"], r["failure"]) == (mission, controller, kind)]
                ok = sum(r["success"] for r in sel)
                rec = [r["recovery_time_s"] for r in sel if r["settled"] and r["recovery_time_s"] is not None]
                fe = [r["max_formation_error_m"] for r in sel if r["max_formation_error_m"] is not None]
                cells.append(
                    {
                        "mission": mission,
                        "controller": controller,
                        "failure": kind,
                        "runs": len(sel),
                        "success_rate": ok / len(sel),
                        "ci95": list(wilson_interval(ok, len(sel))),
                        "median_recovery_s": float(np.median(rec)) if rec else None,
                        "collisions": sum(r["collision"] for r in sel),
                        "max_formation_error_m": max(fe) if fe else None,
                        "landed": sum(r["landed"] for r in sel),
                        "errors": sum(r["error"] is not None for r in sel),
                    }
                )
    stats = {
        "spec": {"source": spec.source, **spec.to_dict()},
        "wall_time_s": wall,
        "workers": workers,
        "engine": engine,
        "interrupted_in": None,  # a stopped sweep raises, its finished chunks kept for --resume
    }
    result = Result(None, None, {"cells": cells, "runs": len(rows)}, stats)
    if out is not None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=ROW_COLUMNS)
        w.writeheader()
        w.writerows(rows)
        atomic_write_text(out / "runs.csv", buf.getvalue())
        atomic_write_text(out / "sweep.md", summary_table(result))
        _figure(out / "sweep.png", cells)
        write_json(out / "sweep.json", result.record())
    return result


def summary_table(result: Result) -> str:
    """Markdown: one row per cell of a sweep's result."""
    lines = [
        "| mission | controller | failure | runs | success | 95% CI | median recovery (s) | collisions | "
        "max formation error (m) | landed | errors |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in result.metrics["cells"]:
        rec = "n/a" if c["median_recovery_s"] is None else f"{c['median_recovery_s']:.2f}"
        fe = "n/a" if c["max_formation_error_m"] is None else f"{c['max_formation_error_m']:.3f}"
        lines.append(
            f"| {c['mission']} | {c['controller']} | {c['failure']} | {c['runs']} | "
            f"{100 * c['success_rate']:.1f}% | {100 * c['ci95'][0]:.1f}-{100 * c['ci95'][1]:.1f}% | {rec} | "
            f"{c['collisions']} | {fe} | {c['landed']} | {c['errors']} |"
        )
    return "\n".join(lines) + "\n"


def _figure(path, cells) -> None:
    from ..interop._plotting import figure, save_figure

    labels = [f"{c['mission']}\n{c['controller']} / {c['failure']}" for c in cells]
    rate = np.array([c["success_rate"] for c in cells])
    lo = np.maximum(rate - np.array([c["ci95"][0] for c in cells]), 0)  # rounding can cross the rate
    hi = np.maximum(np.array([c["ci95"][1] for c in cells]) - rate, 0)
    fig = figure(figsize=(max(6, 0.9 * len(cells)), 4))
    ax = fig.subplots()
    ax.bar(range(len(cells)), 100 * rate, yerr=100 * np.stack([lo, hi]), capsize=3, color="tab:blue")
    ax.set_xticks(range(len(cells)), labels, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 105)
    ax.set_title("sweep: success rate per cell (95% Wilson interval)")
    save_figure(fig, path, dpi=110)
