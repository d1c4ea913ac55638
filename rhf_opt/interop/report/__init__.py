"""One self-contained HTML page per run (``rhf-opt report``): the paths and the world in 3D (2D
flat), a time slider and play button moving the formation (roles, topology, affine shape), a
timeline of leader sets, switches, blends, events and violations, and the measures. Drawn with
plotly, its JavaScript inlined: the page opens anywhere, with no network."""

from ._page import REPORT as REPORT
from ._page import report as report
from ._page import write_report as write_report

__all__ = ["REPORT", "report", "write_report"]
