"""Exporters: a run folder as files that flight stacks and viewers load (Crazyswarm2, PX4 offboard
setpoints, ROS 2 MCAP logs)."""

from ...errors import ExportError
from ._crazyswarm2 import (
    DEGREE,
    HEADER,
    PIECES_MAX,
    PIECES_MIN,
    PiecewisePolynomial,
    export_crazyswarm2,
    fit_trajectory,
    heading_yaw,
    read_csv,
    write_csv,
)
from ._mcap import SCHEMAS, export_mcap
from ._preflight import YAW_MODES
from ._px4 import PX4_HEADER, enu_to_ned, export_px4, read_setpoints, setpoints

FORMATS = ("crazyswarm2", "px4", "mcap")

__all__ = [
    "DEGREE",
    "FORMATS",
    "HEADER",
    "PIECES_MAX",
    "PIECES_MIN",
    "PX4_HEADER",
    "SCHEMAS",
    "YAW_MODES",
    "ExportError",
    "PiecewisePolynomial",
    "enu_to_ned",
    "export_crazyswarm2",
    "export_mcap",
    "export_px4",
    "fit_trajectory",
    "heading_yaw",
    "read_csv",
    "read_setpoints",
    "setpoints",
    "write_csv",
]
