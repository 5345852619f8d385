"""The Python side of studies: run a study file, read a study's results as a DataFrame.

>>> from gearbox.study import run, results
>>> df = run("examples/studies/helix_sweep.toml", "out/helix")          # doctest: +SKIP
>>> df.plot.scatter("gears.pinion.helix_angle_deg", "peak_rms:pinion.y")  # doctest: +SKIP

Why pandas: it is what dask and pyarrow already bring, every plotting and statistics library
takes it, and a study's results are one table of scalars per sample (an xarray Dataset adds
labelled n-dimensional arrays the study does not keep).
"""
from __future__ import annotations

from pathlib import Path

from . import runner, store
from .spec import Study, load_study


def read(study_file) -> Study:
    """The validated study of a file (raises SpecError listing every problem)."""
    return load_study(study_file)


def run(study, out, *, scheduler: str | None = None, client=None, resume: bool = False,
        serial: bool = False, workers: int | None = None, batch_size: int | None = None,
        progress: bool = False, echo=None):
    """Run a study (a file path or a :class:`Study`) into folder ``out`` and return its
    results as a pandas DataFrame, one row per sample in sample order (see
    :func:`gearbox.study.runner.run_study` for the options)."""
    s = study if isinstance(study, Study) else load_study(study)
    return runner.run_study(s, Path(out), scheduler=scheduler, client=client, resume=resume,
                            serial=serial, workers=workers, batch_size=batch_size,
                            progress=progress, echo=echo)


def results(out):
    """Results of a study folder or results file as a pandas DataFrame (``attrs``: the study
    text, the description text, the package versions)."""
    return store.load(out)
