"""The report page: one self-contained HTML file (plotly's JavaScript, the page's own script and
every number inlined; no request to any host when opened)."""

from __future__ import annotations

import json
import time
from html import escape
from importlib import resources
from pathlib import Path

from ... import __version__
from ...errors import MissionError
from .._output import atomic_write_text, check_output
from .._run_folder import read_metrics, read_run
from ._panel import FOLLOWER, HIGHLIGHT, LEADER, frame_indices, panel_data
from ._tables import measures_table, paper_tables, search_table

#: The report's file name in a run folder (``rhf-opt report``, and ``optimize``/``compare``/
#: ``simulate`` unless ``--no-figures``).
REPORT = "report.html"
#: Violations listed under a panel (all of them are in its metrics.json and on its timeline).
LISTED_VIOLATIONS = 200

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.2em; color: #222; }
h1 { font-size: 1.4em; margin: 0 0 .2em; } h2 { font-size: 1.15em; margin: .3em 0; }
.panels { display: grid; grid-template-columns: repeat(auto-fit, minmax(460px, 1fr)); gap: 1em; }
.panel { border: 1px solid #ddd; border-radius: 6px; padding: .6em; }
.badge { font-size: .8em; padding: .1em .5em; border-radius: 4px; color: white; }
.ok { background: #2ca02c; } .bad { background: #d62728; }
.controls { display: flex; gap: .6em; align-items: center; } .slider { flex: 1; }
.violations { max-height: 12em; overflow-y: auto; font-size: .85em; }
.violation { display: block; width: 100%; text-align: left; border: 0; background: none; cursor: pointer;
  color: #a50f15; padding: .1em .2em; font: inherit; }
.violation:hover, .violation.selected { background: #fee0d2; }
table { border-collapse: collapse; margin: .6em 1em .6em 0; font-size: .85em; display: inline-table; }
td, th { border: 1px solid #ddd; padding: .2em .5em; text-align: right; } caption { font-weight: bold; }
.measures th, .search th { text-align: left; }
"""


def _panel_html(p: int, panel: dict, metrics: dict) -> str:
    if panel["feasible"] is None:
        badge = ""
    elif panel["feasible"]:
        badge = "<span class='badge ok'>feasible</span>"
    else:
        badge = f"<span class='badge bad'>infeasible: {metrics.get('n_violations', '?')} violations</span>"
    items = panel["timeline"]["violations"]
    listed = "".join(
        f"<button class='violation' data-index='{i}'>t = {v['time_s']:.2f} s: {escape(v['text'])}</button>"
        for i, v in enumerate(items[:LISTED_VIOLATIONS])
    )
    if len(items) > LISTED_VIOLATIONS:
        listed += f"<p>and {len(items) - LISTED_VIOLATIONS} more (metrics.json, the timeline)</p>"
    return f"""<section class="panel" id="panel-{p}">
<h2>{escape(panel["label"])} {badge}</h2>
<div class="plot"></div>
<div class="controls"><button class="play">play</button><input class="slider" type="range" min="0" value="0">
<span class="clock">t = 0.00 s</span></div>
<div class="timeline"></div>
<div class="violations">{listed}</div>
</section>"""


def report_html(title: str, description: str, runs) -> str:
    """The page of ``runs``, ``[(label, RunFolder), ...]`` (one panel each, side by side).

    Returns:
        The HTML text, self-contained.
    """
    # plotly is imported here, not with the package: every other command starts 0.15 s sooner
    from plotly.offline import get_plotlyjs
    from plotly.utils import PlotlyJSONEncoder

    panels = [panel_data(label, run) for label, run in runs]
    metrics = {label: run.metrics or {} for label, run in runs}
    data = {"panels": panels, "colors": {"leader": LEADER, "follower": FOLLOWER, "highlight": HIGHLIGHT}}
    # "</" inside a script element would end it; JSON reads "<\/" as "</"
    payload = json.dumps(data, cls=PlotlyJSONEncoder, allow_nan=False, separators=(",", ":")).replace("</", "<\\/")
    script = resources.files(__package__).joinpath("page.js").read_text(encoding="utf-8")
    body = "\n".join(_panel_html(p, panel, metrics[panel["label"]]) for p, panel in enumerate(panels))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{escape(title)}</title>
<meta name="generator" content="rhf-opt {__version__}"><style>{_STYLE}</style>
<script>{get_plotlyjs()}</script></head>
<body><h1>{escape(title)}</h1><p>{escape(description)}</p>
<div class="panels">{body}</div>
<h2>Measures</h2>{paper_tables(metrics)}<br>{measures_table(metrics)}{search_table(metrics)}
<script type="application/json" id="rhf-data">{payload}</script>
<script>{script}</script>
</body></html>
"""


def write_report(path, title: str, description: str, runs, *, force: bool = False) -> Path:
    """:func:`report_html` written (atomically) to ``path``; an existing file only with ``force``."""
    path = Path(path)
    if path.is_dir():
        raise MissionError(f"--out {path}: is a folder; name the report's file (e.g. {path / REPORT})")
    if path.exists() and not force:
        raise MissionError(f"{path}: exists; pass --force to overwrite it")
    check_output(path.parent)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, report_html(title, description, runs))
    return path


def _runs(folder: Path) -> tuple[str, list]:
    """The runs of a run folder (one) or of a compare folder (one per method, compare.json's order)."""
    compare = folder / "compare.json"
    if not compare.is_file():
        run = read_run(folder)
        metrics = run.metrics or {}
        return run.mission.name, [(str(metrics.get("method") or metrics.get("controller") or folder.name), run)]
    methods = read_metrics(compare).get("methods")
    if not isinstance(methods, dict) or not methods:
        raise MissionError(f"{compare}: methods = {methods!r}, expected an object of each method's metrics")
    runs = [(str(m), read_run(folder / str(m))) for m in methods]
    return runs[0][1].mission.name, runs


def report(run_dir, out=None, *, force: bool = False) -> dict:
    """``rhf-opt report``: the page of a run folder (optimize, simulate) or a compare folder (its
    methods side by side), every file validated as every command reads a run folder.

    Arguments:
        run_dir: the folder.
        out: the HTML file (default ``run_dir/report.html``).
        force: overwrite an existing report.

    Returns:
        ``{"file", "bytes", "panels", "drones", "frames", "wall_time_s"}``.
    """
    t0 = time.perf_counter()
    folder = Path(run_dir)
    if not folder.is_dir():
        raise MissionError(f"{folder}: not a run folder (expected plan.json, trajectories.csv, mission.toml)")
    target = Path(out) if out is not None else folder / REPORT
    if target.exists() and not force and not target.is_dir():  # before the reading: refuse at once
        raise MissionError(f"{target}: exists; pass --force to overwrite it")
    name, runs = _runs(folder)
    mission = runs[0][1].mission
    title = f"{name}: {', '.join(label for label, _ in runs)}"
    path = write_report(target, title, mission.description, runs, force=force)
    steps = len(runs[0][1].trajectories["t"])
    return {"file": str(path), "bytes": path.stat().st_size, "panels": len(runs), "drones": mission.n,
            "frames": len(frame_indices(steps, mission.n)), "wall_time_s": time.perf_counter() - t0}  # fmt: skip
