"""Human-readable reports of results: the comparison table and the constraint violations."""

from __future__ import annotations

import sys

from ._safety import describe

#: Violations printed per result (all of them are in metrics.json).
PRINTED_VIOLATIONS = 5


TABLE_ROWS = [
    ("Path length (m)", "path_length_m"),
    ("Mean speed (m/s)", "mean_speed_mps"),
]


def compare_table(results: dict) -> str:
    """Markdown in the layout of the paper's Tables I and II, one row per method."""
    n = len(next(iter(results.values()))["path_length_m"])
    lines = []
    for title, key in TABLE_ROWS:
        lines.append(f"| {title} | " + " | ".join(f"Drone {i}" for i in range(n)) + " | spread |")
        lines.append("|---" * (n + 2) + "|")
        for method, met in results.items():
            vals = met[key]
            lines.append(f"| {method} | " + " | ".join(f"{v:.2f}" for v in vals) + f" | {max(vals) - min(vals):.2f} |")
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
