"""Parameter studies: designs, tolerances and Monte Carlo over a transmission description,
run on Dask (every core of this machine, or an existing cluster) into Parquet (docs/study.md).

This package sits at the top of the dependency rule, with :mod:`gearbox.cli` and
:mod:`gearbox.reports`; only the CLI imports it. Dask, pyarrow and pandas are imported when a
study runs, not on import.
"""
from .api import read, results, run

__all__ = ["read", "results", "run"]
