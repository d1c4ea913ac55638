"""Human-readable reports of results: the comparison table and the constraint violations."""

from __future__ import annotations

import sys

import numpy as np

from ._safety import describe

#: Violations printed per result (all of them are in metrics.json).
PRINTED_VIOLATIONS = 5


#: Up to this many drones the table has a column per drone; a larger swarm's shows the smallest,
#: median and largest value (the per-drone values stay in each method's metrics.json).
TABLE_DRONES = 12

TABLE_ROWS = [
    ("Path length (m)", "path_length_m"),
    ("Mean speed (m/s)", "mean_speed_mps"),
]


def compare_table(results: dict) -> str:
    """Markdown in the layout of the paper's Tables I and II, one row per method."""
    n = len(next(iter(results.values()))["path_length_m"])
    lines = []
    for title, key in TABLE_ROWS:
        heads = [f"Drone {i}" for i in range(n)] if n <= TABLE_DRONES else ["min (drone)", "median", "max (drone)"]
        lines.append(f"| {title} | " + " | ".join(heads) + " | spread |")
        lines.append("|---" * (len(heads) + 2) + "|")
        for method, met in results.items():
            vals = np.asarray(met[key], dtype=float)
            if n <= TABLE_DRONES:
                cells = [f"{v:.2f}" for v in vals]
            else:
                lo, hi = int(np.argmin(vals)), int(np.argmax(vals))
                cells = [f"{vals[lo]:.2f} ({lo})", f"{np.median(vals):.2f}", f"{vals[hi]:.2f} ({hi})"]
            lines.append(f"| {method} | " + " | ".join(cells) + f" | {vals.max() - vals.min():.2f} |")
        lines.append("")
    lines.append(
        "| method | objective | feasible | mission time (s) | collisions | min clearance (m) | min separation (m) "
        "| reorganizations | all waypoints |"
    )
    lines.append("|---|---|---|---|---|---|---|---|---|")
    for method, met in results.items():
        clear = "n/a" if met["min_clearance_m"] is None else f"{met['min_clearance_m']:.2f}"
        ok = "yes" if met["feasible"] else f"no ({met['n_violations']} violations)"
        lines.append(
            f"| {method} | {met['objective']:.4f} | {ok} | {met['mission_time_s']:.2f} | {met['collisions']} "
            f"| {clear} | {met['min_separation_m']:.2f} | {met['n_reorganizations']} | {met['reached_all_waypoints']} |"
        )
    return "\n".join(lines) + "\n"


def report_violations(name: str, metrics: dict, file=None) -> None:
    """Print why a result is infeasible: one line per violation, the most severe first, at most
    ``PRINTED_VIOLATIONS``."""
    file = sys.stderr if file is None else file
    found = metrics["violations"]
    total = metrics["n_violations"]
    print(
        f"rhf-opt: {name}: infeasible, {total} constraint violation{'s' * (total != 1)} "
        f"(safety margin {metrics['safety_margin_m']} m):",
        file=file,
    )
    for v in found[:PRINTED_VIOLATIONS]:
        print(f"  {describe(v)}", file=file)
    if total > PRINTED_VIOLATIONS:
        print(f"  ... and {total - PRINTED_VIOLATIONS} more in metrics.json", file=file)
