"""The Floquet part of `gearbox speedmap config1 --case X` at the CLI's defaults (2000 points
1-1800 Hz, geometric), before and after, in the same process.

- baseline: :meth:`FloquetScanner.max_multiplier` speed by speed (what the speed map did: one
  collocation monodromy over one mesh cycle of the whole system; for shaft-order stiffness the
  mesh-periodic part only);
- now: :meth:`FloquetScanner.scan` (what the speed map does: batched mesh-cycle pass per
  uncoupled class, exact whole-period multipliers where the flag can differ, bisected edges).

Printed: wall times, their ratio, the unstable map points of both, the exact evaluations and
the bisected ranges. Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_floquet_scan.py
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np

from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings, build
from gearbox.solve.stability import FloquetScanner


def main(cases) -> None:
    speeds = np.geomspace(1.0, 1800.0, 2000)
    tx = load("config1")
    print(f"Floquet part of the default map (2000 points 1-1800 Hz), configuration 1; "
          f"1-minute load {os.getloadavg()[0]:.2f}, OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    for case in cases:
        system = build(tx, ModelSettings(case=case))
        t0 = time.perf_counter()
        old_scanner = FloquetScanner(system)
        old = np.array([old_scanner.max_multiplier(float(f)) for f in speeds])
        t_old = time.perf_counter() - t0
        t0 = time.perf_counter()
        r = FloquetScanner(system).scan(speeds)
        t_new = time.perf_counter() - t0
        old_bad = speeds[old > 1.0 + 1e-6]
        new_bad = speeds[r.stable == 0.0]
        print(f"case {case:<3} baseline {t_old:6.2f} s ({old_bad.size} unstable points"
              f"{'; mesh-periodic part' if old_scanner.approximation else ''})  now {t_new:6.2f} s"
              f" ({new_bad.size} unstable points, {r.evaluations} exact evaluations, "
              f"{r.predicted} predicted tongues)  ratio now/baseline {t_new / t_old:.2f}")
        only_old = np.setdiff1d(old_bad, new_bad)
        only_new = np.setdiff1d(new_bad, old_bad)
        if only_old.size or only_new.size:
            print(f"         flagged only by the baseline: {np.round(only_old, 2).tolist()}; "
                  f"only now: {np.round(only_new, 2).tolist()}")
        print("         ranges [Hz]: " + ", ".join(f"{a:.5g}-{b:.5g}" for a, b in r.ranges))


if __name__ == "__main__":
    main(sys.argv[1:] or ["I", "II", "III", "IV"])
