"""The report's tables as HTML: the paper's Tables I/II (per-drone path lengths and speeds, one
row per run), every scalar measure side by side, and the search's summary."""

from __future__ import annotations

from html import escape

import numpy as np

from ...score._report import TABLE_DRONES, TABLE_ROWS


def _cell(v) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return escape(str(v))


def paper_tables(metrics: dict[str, dict]) -> str:
    """Path length and mean speed per drone, one row per run, the extremes of each row in bold
    (the paper's layout); above :data:`TABLE_DRONES` drones, the smallest, median and largest."""
    parts = []
    for title, key in TABLE_ROWS:
        rows = {label: np.asarray(m[key], dtype=float) for label, m in metrics.items() if m.get(key)}
        if not rows:
            continue
        n = len(next(iter(rows.values())))
        heads = [f"Drone {i}" for i in range(n)] if n <= TABLE_DRONES else ["min (drone)", "median", "max (drone)"]
        html = [f"<table class='paper'><caption>{escape(title)}</caption><tr><th></th>"]
        html += [f"<th>{h}</th>" for h in heads] + ["<th>spread</th></tr>"]
        for label, vals in rows.items():
            lo, hi = int(np.argmin(vals)), int(np.argmax(vals))
            if n <= TABLE_DRONES:
                cells = [f"<b>{v:.2f}</b>" if i in (lo, hi) else f"{v:.2f}" for i, v in enumerate(vals)]
            else:
                cells = [f"{vals[lo]:.2f} ({lo})", f"{np.median(vals):.2f}", f"{vals[hi]:.2f} ({hi})"]
            html.append(f"<tr><th>{escape(label)}</th>" + "".join(f"<td>{c}</td>" for c in cells))
            html.append(f"<td>{vals[hi] - vals[lo]:.2f}</td></tr>")
        parts.append("".join(html) + "</table>")
    return "\n".join(parts)


def measures_table(metrics: dict[str, dict]) -> str:
    """Every scalar measure (numbers, flags, names) of each run, side by side, in the order the
    runs wrote them."""
    keys: list[str] = []
    for m in metrics.values():
        keys += [k for k, v in m.items() if k not in keys and (v is None or isinstance(v, (bool, int, float, str)))]
    html = ["<table class='measures'><tr><th>measure</th>"] + [f"<th>{escape(lab)}</th>" for lab in metrics]
    html.append("</tr>")
    for k in keys:
        html.append(f"<tr><th>{escape(k)}</th>" + "".join(f"<td>{_cell(m.get(k))}</td>" for m in metrics.values()))
        html.append("</tr>")
    return "".join(html) + "</table>"


def search_table(metrics: dict[str, dict]) -> str:
    """The optimizer's summary where a run has one: the search's counts and each start's result."""
    parts = []
    for label, m in metrics.items():
        search, candidates = m.get("search"), m.get("candidates")
        if not isinstance(search, dict):
            continue
        flat = {}
        for k, v in search.items():  # one level of nesting: the phases' seconds
            flat |= {f"{k}: {sub} (s)": x for sub, x in v.items()} if isinstance(v, dict) else {k: v}
        rows = "".join(f"<tr><th>{escape(str(k))}</th><td>{_cell(v)}</td></tr>" for k, v in flat.items())
        if m.get("start") is not None:
            rows += f"<tr><th>best start</th><td>{_cell(m['start'])}</td></tr>"
        for c in candidates if isinstance(candidates, list) else []:
            if isinstance(c, dict):
                what = f"{_cell(c.get('objective'))}{'' if c.get('feasible') else ' (infeasible)'}"
                rows += f"<tr><th>start {_cell(c.get('start'))}</th><td>objective {what}</td></tr>"
        parts.append(f"<table class='search'><caption>search ({escape(label)})</caption>{rows}</table>")
    return "\n".join(parts)
