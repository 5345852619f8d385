"""Run-up of configuration 1 through the gearbox FMU, driven by the signal-source FMU under fmpy.

The experiment itself is :func:`gearbox.reports.fmu_runup.run` (the main job runs it too); this
script is its command line:

    python examples/fmu_runup.py [--quick] [--show] [--out DIR]
"""
from __future__ import annotations

import argparse

from gearbox.reports.fmu_runup import run

__all__ = ["run"]

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/fmu_runup")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--show", action="store_true")
    args = parser.parse_args()
    run(args.out, show=args.show, quick=args.quick)
