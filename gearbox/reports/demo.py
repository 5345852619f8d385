"""The main job, end to end on the embedded default (the paper's configuration 1).

Stage 1: the paper's eigen results (Tables 2-4 side by side, Fig. 5). Stage 2: the forced
response (harmonic balance against time integration at 30 Hz, LTI/LTV speed maps of the four
Table 5 cases with stability flags, Table 6), every run logged to MCAP. Stage "fmu": build
``Gearbox.fmu`` and run a run-up through it under fmpy, driven by the signal-source FMU
(:mod:`gearbox.reports.fmu_runup`: plot and MCAP log). Each stage adds to the same folder and prints
where its files went.
"""
from __future__ import annotations

from pathlib import Path

from . import paper as paper_report
from . import response as response_report


def run(out: Path, quick: bool = False, progress=None) -> dict:
    """Run the three stages into ``out``; ``progress(done, 3)`` is called after each."""
    out = Path(out)
    written = {}
    tick = progress or (lambda done, total: None)
    tick(0, 3)
    print("== modes: the paper's Tables 2-4 and Fig. 5 ==")
    written.update(paper_report.run(out / "modes", quick=quick))
    tick(1, 3)
    print("\n== forced response: Figs. 10-13 and 16-17, Table 6 (logged to MCAP) ==")
    written.update(response_report.run(out / "response", quick=quick))
    tick(2, 3)
    print("\n== FMU: build Gearbox.fmu, run-up through it under fmpy ==")
    written.update(fmu_stage(out / "fmu", quick=quick))
    tick(3, 3)
    print(f"\nall results in {out.resolve()}")
    return written


def fmu_stage(out: Path, quick: bool = False) -> dict:
    """Build the FMU and run the run-up through it (:func:`gearbox.reports.fmu_runup.run`)."""
    from ..fmi.build import build_fmu
    from .fmu_runup import run as run_up

    fmu = build_fmu(out)
    print(f"built {fmu}")
    result = run_up(out, quick=quick, fmu=fmu)
    return {"fmu": fmu, "fmu_runup_plot": result["plot"], "fmu_runup_log": result["log"]}
