"""Harmonic balance speed on paper configuration 1 (27/34 spur pair, 12 DOF, one rigid mode).

Measures, in one run:
- the 2000-point LTV r.m.s. speed map of Y1 (pinion.y), 1-1800 Hz, paper set eq. (38) with
  n_m = 4 and n_s = 2, 4, for Table 5 excitation cases I and II (mesh-order stiffness), and for
  III and IV (shaft-order stiffness: one coupled harmonic class) by preconditioned GMRES against
  LU (measured on every 20th speed in the same run);
- harmonic balance time per speed against scipy RK45 run from rest to steady state (14 / (zeta_1
  omega_1) plus one mesh cycle, docs/model.md §5) at a few speeds, with the agreement of the two;
- shooting (one mesh cycle, DOP853 rtol 1e-12) time per speed.
Results are asserted valid before they are timed and written to benchmarks/results/.

NOT the CLI's defaults: this times the solver on the paper's fixed sets (4, 2) and (4, 4)
without the excitation orders, which are 33-96 % off the exact response in cases III/IV
(docs/forced_response.md). The map the CLI runs by default (sets chosen per speed for an
r.m.s. tolerance of 1e-3, Floquet flags) is timed by benchmarks/bench_speed_map.py.

Run: /work/venv/bin/python benchmarks/bench_harmonic_balance.py
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import scipy.linalg
from scipy.integrate import solve_ivp

from gearbox.excitation import functions as ex
from gearbox.excitation.paper_cases import paper_case
from gearbox.io.description_file import load
from gearbox.model.assembly import build_system, mesh_base_orders
from gearbox.model.settings import mesh_kinematics
from gearbox.solve import harmonic_balance as hb
from gearbox.solve import shooting as sh


def config1(case: str):
    tx = load("config1")
    mesh = tx.meshes[0]
    kin = mesh_kinematics(tx, mesh)
    f = ex.mesh_functions(paper_case(case, kin), kin)
    return build_system(tx, {mesh.name: (f.contact_length, f.offset, f.ste)}), \
        mesh_base_orders(tx)[mesh.name]


def rk45_steady(system, speed_hz, dof, cycles_after=1):
    """RK45 from rest over 14/(zeta_1 w_1) plus one mesh cycle; r.m.s. over the last cycle."""
    prep = hb.prepare(system)
    w1 = np.sqrt(prep.omega2.min())
    zeta1 = system.meshes[0].damping * w1 / 2
    Tm = 1.0 / (speed_hz * 27)
    t_end = np.ceil(14 / (zeta1 * w1) / Tm) * Tm + cycles_after * Tm
    n, Minv, W = system.n_dof, np.linalg.inv(system.M), 2 * np.pi * speed_hz

    def rhs(t, y):
        th = W * t
        acc = Minv @ (system.ste_force(th) - system.damping(th) @ y[n:]
                      - system.stiffness(th) @ y[:n])
        return np.concatenate([y[n:], acc])

    t_eval = t_end - Tm + np.arange(64) * Tm / 64
    sol = solve_ivp(rhs, (0, t_end), np.zeros(2 * n), method="RK45", rtol=1e-8, atol=1e-14,
                    t_eval=t_eval)
    return np.std(sol.y[dof]), sol.nfev


def main():
    lines = []

    def out(s):
        print(s)
        lines.append(s)

    speeds = np.linspace(1.0, 1800.0, 2000)
    out("configuration 1 (examples/config1.toml), response pinion.y, speeds 1-1800 Hz")
    out("load average at start (1, 5, 15 min): " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    for case in ("I", "II"):
        system, o = config1(case)
        for ns in (2, 4):
            H = hb.HarmonicSet.paper(4, ns, o["mesh"], (o["shaft_i"], o["shaft_j"]))
            rms = hb.response_rms(system, speeds, H, "pinion.y")
            assert np.all(np.isfinite(rms)) and rms.max() > 0
            check = hb.solve(system, speeds[777], H).rms("pinion.y")
            assert abs(rms[777] - check) < 1e-10 * check
            best = min(_timed(lambda: hb.response_rms(system, speeds, H, "pinion.y"))
                       for _ in range(3))
            out(f"case {case:3s} n_m=4 n_s={ns}: |H|={len(H):4d}  2000-point LTV map "
                f"{best:.3f} s  ({1e3 * best / 2000:.3f} ms/speed)")
    for case in ("III", "IV"):
        system, o = config1(case)
        H = hb.HarmonicSet.paper(4, 2, o["mesh"], (o["shaft_i"], o["shaft_j"]))
        few = speeds[::20]
        exact = hb.response_rms(system, few, H, "pinion.y", tolerance=None)
        t_lu = _timed(lambda: hb.response_rms(system, few, H, "pinion.y", tolerance=None))
        stats = {}
        t_it = _timed(lambda: hb.response_rms(system, speeds, H, "pinion.y", statistics=stats))
        fast = hb.response_rms(system, speeds, H, "pinion.y")[::20]
        err = float(np.max(np.abs(fast - exact) / exact))
        assert err < 1e-10 and stats["direct_fallbacks"] == 0
        lu_2000 = 2000 * t_lu / few.size
        out(f"case {case:3s} n_m=4 n_s=2: |H|={len(H):4d}  shaft-order stiffness couples all "
            f"harmonics (one class, {2 * (2 * len(H) - 1)} unknowns)")
        out(f"    LU (tolerance=None): {1e3 * t_lu / few.size:.1f} ms/speed -> 2000 points "
            f"~{lu_2000:.0f} s (measured on {few.size} speeds)")
        out(f"    GMRES (tolerance {stats['tolerance']:.0e}, mesh-order preconditioner, g_p = "
            f"{stats['preconditioner_gcd']}): 2000-point map {t_it:.2f} s "
            f"({1e3 * t_it / 2000:.2f} ms/speed), ratio {lu_2000 / t_it:.0f}x; at most "
            f"{stats['max_iterations']} iterations, max residual "
            f"{stats['max_relative_residual']:.1e}, {stats['direct_fallbacks']} LU fallbacks, "
            f"max r.m.s. difference to LU {err:.1e} (relative)")
    n = 450
    rng = np.random.default_rng(0)
    A = rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))
    rhs = rng.standard_normal(n) + 0j
    t_np = min(_timed(lambda: np.linalg.solve(A, rhs)) for _ in range(5))
    t_sp = min(_timed(lambda: scipy.linalg.lu_solve(scipy.linalg.lu_factor(A), rhs))
               for _ in range(5))
    out(f"one 450x450 complex solve: numpy.linalg.solve {1e3 * t_np:.2f} ms, "
        f"scipy lu_factor+lu_solve {1e3 * t_sp:.2f} ms")

    system, o = config1("I")
    H = hb.HarmonicSet.paper(4, 2, o["mesh"], (o["shaft_i"], o["shaft_j"]))
    prep = hb.prepare(system)
    dof = system.dof_index("pinion.y")
    out("\nper speed (case I, n_m=4, n_s=2): harmonic balance vs RK45 to steady state")
    for f in (30.0, 53.5, 120.0):
        st = hb.solve(system, f, H, prepared=prep)
        t_hb = min(_timed(lambda: hb.solve(system, f, H, prepared=prep)) for _ in range(5))
        t0 = time.perf_counter()
        rms_rk, nfev = rk45_steady(system, f, dof)
        t_rk = time.perf_counter() - t0
        t0 = time.perf_counter()
        shot = sh.periodic_solution(system, f)
        t_sh = time.perf_counter() - t0
        agree = abs(rms_rk - st.rms(dof)) / st.rms(dof)
        out(f"  {f:6.1f} Hz: HB {1e3 * t_hb:7.2f} ms (with diagnostics; error estimate "
            f"{st.error_estimate:.1e})  RK45 {t_rk:7.2f} s ({nfev} evaluations, rms differs "
            f"{agree:.1e})  ratio {t_rk / t_hb:8.0f}x   shooting {t_sh:.2f} s, "
            f"max|mu| {shot.max_multiplier:.6f}")
    out("load average at end (1, 5, 15 min): " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    Path(__file__).with_name("results").mkdir(exist_ok=True)
    Path(__file__).with_name("results").joinpath("harmonic_balance.txt").write_text(
        "\n".join(lines) + "\n")


def _timed(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
