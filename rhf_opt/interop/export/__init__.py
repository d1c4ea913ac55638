"""Exporters: a run folder as files that flight stacks and viewers load (Crazyswarm2, PX4 offboard
setpoints, ROS 2 MCAP logs)."""

from ...errors import ExportError as ExportError
from ._crazyswarm2 import PiecewisePolynomial as PiecewisePolynomial
from ._crazyswarm2 import export_crazyswarm2 as export_crazyswarm2
from ._crazyswarm2 import fit_trajectory as fit_trajectory
from ._crazyswarm2 import read_csv as read_csv
from ._mcap import export_mcap as export_mcap
from ._px4 import export_px4 as export_px4
from ._px4 import read_setpoints as read_setpoints
from ._px4 import setpoints as setpoints

FORMATS = ("crazyswarm2", "px4", "mcap")

__all__ = [
    "ExportError",
    "FORMATS",
    "PiecewisePolynomial",
    "export_crazyswarm2",
    "export_mcap",
    "export_px4",
    "fit_trajectory",
    "read_csv",
    "read_setpoints",
    "setpoints",
]
