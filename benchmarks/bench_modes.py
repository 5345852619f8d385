"""Benchmark: assemble and solve the modes of a long gear chain (issue: 'a 200-gear chain
assembles and solves its modes in seconds, not minutes').

Prints, for chains of 2, 50 and 200 gears, the assembly and modal-analysis times and their ratio
to the 2-gear baseline measured in the same run; asserts the results are valid first (one rigid
rotation, K positive semi-definite, frequencies ascending). Writes benchmarks/results/modes.txt.

    python benchmarks/bench_modes.py
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from gearbox.model.assembly import assemble_mass, assemble_stiffness
from gearbox.model.validation import transmission_from_dict
from gearbox.solve.modes import modal_analysis


def chain(n_gears: int) -> dict:
    gears, shafts, meshes = [], [], []
    for k in range(n_gears):
        z = 27 if k % 2 == 0 else 34
        gears.append({"name": f"g{k}", "teeth": z, "module": 0.002, "face_width": 0.02})
        shafts.append({"name": f"s{k}", "length": 0.2, "outer_diameter": 0.025,
                       "gears": [{"gear": f"g{k}", "position": 0.08}],
                       "bearings": [{"position": 0.0, "stiffness": [1e9, 1e9, 1e9]},
                                    {"position": 0.2, "stiffness": [1e9, 1e9, 1e9]}]})
        if k:
            # zig-zag layout, as a real chain of idlers would be packaged
            meshes.append({"gears": [f"g{k - 1}", f"g{k}"], "angle_deg": 30.0 if k % 2 else -30.0,
                           "stiffness_per_length": 1e10, "contact_length": 0.03})
    return {"name": f"chain{n_gears}", "gears": gears, "shafts": shafts, "meshes": meshes}


def measure(n: int):
    t0 = time.perf_counter()
    tx = transmission_from_dict(chain(n))
    M, K = assemble_mass(tx), assemble_stiffness(tx)
    t1 = time.perf_counter()
    res = modal_analysis(tx)
    t2 = time.perf_counter()
    f = res.frequencies_hz
    assert res.rigid_modes == 1 and np.all(np.diff(f) >= 0) and f[1] > 0
    assert np.linalg.eigvalsh(K).min() >= -1e-9 * np.abs(K).max()
    return t1 - t0, t2 - t1, f


def main():
    lines = []
    base = None
    for n in (2, 50, 200):
        ta, tm, f = measure(n)
        if base is None:
            base = ta + tm
        lines.append(f"{n:>4} gears ({6 * n:>5} DOF): validate+assemble {ta:7.3f} s, modal analysis "
                     f"{tm:7.3f} s, total {ta + tm:7.3f} s = {(ta + tm) / base:8.1f} x the 2-gear "
                     f"baseline; f_2 = {f[1]:.1f} Hz, f_max = {f[-1]:.0f} Hz")
        print(lines[-1], flush=True)
    out = Path(__file__).parent / "results" / "modes.txt"
    out.parent.mkdir(exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print(f"written {out}")


if __name__ == "__main__":
    main()
