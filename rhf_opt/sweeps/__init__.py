"""Sweeps of missions x controllers x failure kinds x seeds on a local process pool or a Dask
cluster (docs/sweeps.md): the spec (:class:`SweepSpec`, :func:`load_sweep`), the run
(:func:`sweep`) and its summary table."""

from ._report import ROW_COLUMNS as ROW_COLUMNS
from ._report import summary_table as summary_table
from ._spec import SweepSpec as SweepSpec
from ._spec import load_sweep as load_sweep
from ._spec import sweep_from_dict as sweep_from_dict
from ._sweep import sweep as sweep

__all__ = ["ROW_COLUMNS", "SweepSpec", "load_sweep", "summary_table", "sweep", "sweep_from_dict"]
