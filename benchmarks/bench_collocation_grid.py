"""The Floquet scan of the default map, cases III and IV, with the collocation node grid made
once per scan against made at each exact evaluation, in the same process.

Over the common period the sub-step count of `CollocationShooting` does not depend on the
speed, so the mesh functions at the nodes (an FFT over the period) are made once and reused by
every exact evaluation (119 in cases III/IV); the baseline makes them at each evaluation, as
before. CPU time (`time.process_time`) of `FloquetScanner.scan` over the default grid (2000
points 1-1800 Hz), alternating, twice each; the bisected unstable ranges of both must agree.

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_collocation_grid.py
(results in benchmarks/results/collocation_grid.txt; about a minute)
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings, build
from gearbox.solve import collocation_shooting as cs
from gearbox.solve.stability import FloquetScanner

REPEATS = 2


def per_speed(self, n_sub):
    """The baseline: the node grid made anew at each evaluation."""
    return self.table.values_on_grid(n_sub, self.nodes)


def main() -> None:
    lines = []

    def out(s):
        print(s, flush=True)
        lines.append(s)

    speeds = np.geomspace(1.0, 1800.0, 2000)
    tx = load("config1")
    shared = cs.CollocationShooting._grid
    out(f"Floquet scan of the default map (2000 points 1-1800 Hz), configuration 1, CPU time; "
        f"1-minute load {os.getloadavg()[0]:.2f}, OPENBLAS_NUM_THREADS="
        f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}, {REPEATS} alternating runs each")
    try:
        for case in ("III", "IV"):
            system = build(tx, ModelSettings(case=case))
            times = {"grid per evaluation": [], "grid once": []}
            ranges = {}
            for _ in range(REPEATS):
                for name, grid in (("grid per evaluation", per_speed), ("grid once", shared)):
                    cs.CollocationShooting._grid = grid
                    scanner = FloquetScanner(system, method="collocation")
                    t0 = time.process_time()
                    fs = scanner.scan(speeds, tolerance=1e-6, resolution=1e-4)
                    times[name].append(time.process_time() - t0)
                    ranges[name] = np.array(fs.ranges)
            same = np.array_equal(ranges["grid per evaluation"], ranges["grid once"])
            a, b = np.median(times["grid per evaluation"]), np.median(times["grid once"])
            out(f"case {case:3s} grid per evaluation {a:5.2f} s, grid once {b:5.2f} s "
                f"(ratio {b / a:.2f}); {fs.evaluations} exact evaluations; bisected ranges "
                f"{'identical' if same else 'DIFFER'}")
    finally:
        cs.CollocationShooting._grid = shared
    Path(__file__).with_name("results").joinpath("collocation_grid.txt").write_text(
        "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
