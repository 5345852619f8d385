"""Benchmark: modes and Campbell diagram of a pair with Timoshenko shafts (issue 14 targets:
'modes of a 2-shaft pair with 20 elements a shaft in milliseconds, a 200-point Campbell diagram
under a second').

Case: examples/spur_pair_shafts.toml (20 elements a shaft, 252 DOF), with the CLI's defaults
(`gearbox modes`; `gearbox campbell`: 200 speeds, 12 modes, basis max(3 x 12, 30) = 36).
Baseline measured in the same run: the same pair with massless "fe" shafts (12 DOF), whose
`gearbox modes` is what the project has always done. Best of 5 (the machine is shared).
Asserts the results first (ROSS's first frequency, crossings found). Writes
benchmarks/results/rotor.txt.

    python benchmarks/bench_rotor.py
"""
from __future__ import annotations

import time
import tomllib
from pathlib import Path

import numpy as np

from gearbox.io.description_file import load
from gearbox.model.validation import transmission_from_dict
from gearbox.solve.campbell import campbell
from gearbox.solve.modes import modal_analysis

ROOT = Path(__file__).parents[1]
EXAMPLE = ROOT / "examples" / "spur_pair_shafts.toml"


def best(f, n=5):
    """Best wall-clock and best CPU time of n runs (single-threaded BLAS: CPU time is what the
    job costs; wall time also counts the other jobs on a shared machine)."""
    wall, cpu = [], []
    for _ in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        r = f()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(cpu), r, min(wall)


def main():
    tx = load(EXAMPLE)
    d = tomllib.loads(EXAMPLE.read_text())
    for s in d["shafts"]:
        s["model"] = "fe"
    tx_fe = transmission_from_dict(d)
    t_base, r0, w_base = best(lambda: modal_analysis(tx_fe))
    t_modes, r, w_modes = best(lambda: modal_analysis(tx))
    assert abs(r.frequencies_hz[r.rigid_modes] - 483.6) < 0.1
    t_camp, c, w_camp = best(lambda: campbell(tx, 0.0, 30000.0, 200), n=3)
    assert c.crossings
    t_camp_fe, _, w_camp_fe = best(lambda: campbell(tx_fe, 0.0, 30000.0, 200), n=3)
    lines = [
        "CPU time, best of 5 (3 for the diagrams); wall-clock best in brackets",
        f"baseline: modes of the massless pair ({len(r0.dof_names)} DOF): {t_base * 1e3:8.2f} ms ({w_base * 1e3:.2f})",
        f"modes, Timoshenko shafts, 20 elements a shaft ({len(r.dof_names)} DOF): "
        f"{t_modes * 1e3:8.2f} ms ({w_modes * 1e3:.2f}) = {t_modes / t_base:6.1f} x baseline",
        f"Campbell diagram, 200 speeds, 12 modes, basis {c.basis}: {t_camp * 1e3:8.1f} ms ({w_camp * 1e3:.1f}) = "
        f"{t_camp / t_base:6.1f} x baseline ({t_camp / t_modes:.1f} x the modes)",
        f"Campbell diagram of the massless pair: "
        f"{t_camp_fe * 1e3:8.1f} ms ({w_camp_fe * 1e3:.1f}) = {t_camp_fe / t_base:6.1f} x baseline",
    ]
    # LTV speed map (harmonic balance, the CLI's default GMRES tolerance) on the Craig-Bampton
    # reduced model (default cut-off) against the massless pair with the same mesh functions
    from gearbox.core.fourier import FourierSeries
    from gearbox.model.assembly import build_system, mesh_base_orders
    from gearbox.model.reduction import build_reduced_system
    from gearbox.solve.harmonic_balance import response_rms
    base = mesh_base_orders(tx)["mesh"]
    N, k = base["period_revs"], base["mesh"]
    G = FourierSeries.from_cosines([(k, 0.003, 0.0)], N, mean=0.01)
    mf = {"mesh": (G, FourierSeries.constant(0.0, N), FourierSeries.from_cosines([(k, 1e-6, 0.0)], N))}
    H = [k, 2 * k, 3 * k, 4 * k]
    speeds = np.linspace(5.0, 200.0, 200)
    sys_fe, sys_red = build_system(tx_fe, mf), build_reduced_system(tx, mf)
    t_map_fe, _, w_map_fe = best(lambda: response_rms(sys_fe, speeds, H, "gear.y"), n=3)
    t_map_red, _, w_map_red = best(lambda: response_rms(sys_red, speeds, H, "gear.y"), n=3)
    lines += [
        f"LTV speed map, 200 speeds, 4 mesh harmonics, massless pair ({sys_fe.n_dof} DOF): "
        f"{t_map_fe * 1e3:8.1f} ms ({w_map_fe * 1e3:.1f})",
        f"LTV speed map, same, Craig-Bampton reduced Timoshenko pair ({sys_red.n_dof} DOF): "
        f"{t_map_red * 1e3:8.1f} ms ({w_map_red * 1e3:.1f}) = {t_map_red / t_map_fe:.2f} x the "
        f"massless pair",
    ]
    text = "\n".join(lines)
    print(text)
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "rotor.txt").write_text(text + "\n")


if __name__ == "__main__":
    main()
