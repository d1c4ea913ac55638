"""Exporters: a run folder as files that flight stacks load."""

from ._crazyswarm2 import (
    DEGREE,
    HEADER,
    PIECES_MAX,
    PIECES_MIN,
    YAW_MODES,
    ExportError,
    PiecewisePolynomial,
    export_crazyswarm2,
    fit_trajectory,
    heading_yaw,
    read_csv,
    write_csv,
)

__all__ = [
    "DEGREE",
    "HEADER",
    "PIECES_MAX",
    "PIECES_MIN",
    "YAW_MODES",
    "ExportError",
    "PiecewisePolynomial",
    "export_crazyswarm2",
    "fit_trajectory",
    "heading_yaw",
    "read_csv",
    "write_csv",
]
