"""Benchmark of the time steppers: real-time factor of "fast" against scipy RK45, same run.

Run: ``/work/venv/bin/python benchmarks/bench_stepper.py [--quick]``. Writes
``benchmarks/results/stepper.txt``.

For each system, 1 s of simulated time at 30 Hz pinion speed with a 1e-4 s communication step
(10,000 calls of ``advance`` plus ``outputs``, as an FMU host makes them), from rest:

- the hand-built 12-DOF pair of tests/stepper_cases.py (configuration 1 with a synthetic
  excitation);
- configuration 1 from examples/config1.toml built by ``gearbox.model.settings.build`` with the paper's
  Table 5 cases I (mesh-order excitation only: the harmonic balance over mesh harmonics 0..12
  is exact to ~1e-15) and IV (shaft orders too: the harmonic balance is truncated to the
  paper-style set (n_m, n_s) = (5, 6) and carries its own truncation error, so fast is also
  compared with rk45 there), both against the steady state over the last 0.2 s.

Validity is asserted before timing is reported: the fast run must agree with DOP853 on the pair
and with the exact harmonic balance of case I to <= 1e-3 relative r.m.s. Timings are
wall-clock on a shared machine: compare the ratios. Real-time factor = simulated time / wall
time (> 1: faster than real time), as in benchmarks/bench_fmu.py; per-step figures are wall
microseconds per communication step (advance + outputs).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from stepper_cases import gear_pair  # noqa: E402

from gearbox.io.description_file import load  # noqa: E402
from gearbox.model import settings as gm  # noqa: E402
from gearbox.model.assembly import mesh_base_orders  # noqa: E402
from gearbox.solve import harmonic_balance as hb  # noqa: E402
from gearbox.transient.methods import create_stepper
from gearbox.transient.stepper import StepInputs  # noqa: E402

SPEED, COMM, DURATION = 30.0, 1e-4, 1.0


def simulate(system, method, duration, **options):
    """Wall time of advance+outputs over the run, and the sampled DTE and displacements."""
    st = create_stepper(system, method, **options)
    n = int(round(duration / COMM))
    inp = StepInputs(SPEED)
    dte = np.empty((n, len(system.meshes)))
    q = np.empty((n, system.n_dof))
    wall, cpu = time.perf_counter(), time.process_time()
    for k in range(n):
        st.advance((k + 1) * COMM, inp)
        o = st.outputs()
        dte[k] = o.transmission_error
        q[k] = o.displacement
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    print(f"    ({method}: wall {wall:.2f} s, cpu {cpu:.2f} s for {duration} s simulated)",
          flush=True)
    return wall, (np.arange(1, n + 1) * COMM, dte, q), st


def rel_rms(a, ref):
    return float(np.sqrt(np.mean((a - ref) ** 2) / np.mean(ref ** 2)))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="0.2 s runs, small harmonic set")
    args = ap.parse_args(argv)
    duration = 0.2 if args.quick else DURATION
    load_avg = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [f"Stepper benchmark: {SPEED} Hz pinion speed, communication step {COMM} s, "
             f"{duration} s simulated from rest, advance + outputs per step",
             "real-time factor = simulated time / wall time (> 1: faster than real time); "
             f"1-minute load average at start {load_avg:.2f}; OPENBLAS_NUM_THREADS="
             f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')} (threaded BLAS on a loaded shared "
             "machine slowed rk45 on case IV up to 100x: run with 1)", ""]

    def report(text):
        print(text, flush=True)
        lines.append(text)

    # 1. hand-built pair ------------------------------------------------------------------
    pair = gear_pair()
    w_fast, (t, dte_f, q_f), st = simulate(pair, "fast", duration)
    w_rk, (_, dte_r, q_r), rk = simulate(pair, "rk45", duration, rtol=1e-6)
    w_ref, (_, dte_d, _), _ = simulate(pair, "dop853", min(duration, 0.2), rtol=1e-11)
    m = slice(0, dte_d.shape[0])
    err_f, err_r = rel_rms(dte_f[m], dte_d), rel_rms(dte_r[m], dte_d)
    assert err_f <= 1e-3, f"fast disagrees with DOP853 on the pair: {err_f:.2e}"
    report("hand-built 12-DOF pair (tests/stepper_cases.py), c_d = 1e-5 s")
    report(f"  fast   (order 6, {st.steps} sub-steps): wall {w_fast:7.2f} s  "
           f"real-time factor {duration / w_fast:6.3f}  ({1e6 * w_fast * COMM / duration:.1f} us "
           f"per step)  DTE error vs DOP853 1e-11 (first {min(duration, 0.2)} s) {err_f:.1e}")
    report(f"  rk45   (rtol 1e-6, {rk.steps} steps, {rk.rhs_evaluations} rhs): wall {w_rk:7.2f} s  "
           f"real-time factor {duration / w_rk:6.3f}  ({1e6 * w_rk * COMM / duration:.1f} us per "
           f"step)  DTE error {err_r:.1e}")
    report(f"  ratio rk45 / fast wall time: {w_rk / w_fast:.1f}")
    report("")

    # 2. configuration 1 ------------------------------------------------------------------
    tx = load(ROOT / "examples" / "config1.toml")
    o = mesh_base_orders(tx)["mesh"]
    n_m, n_s = (3, 4) if args.quick else (5, 8)
    cases = (("I", hb.HarmonicSet.complete(12 * o["mesh"], o["mesh"]), ("fast",)),
             ("IV", hb.HarmonicSet.paper(n_m, n_s, o["mesh"], (o["shaft_i"], o["shaft_j"])),
              ("fast", "rk45")))
    for case, harmonics, methods in cases:
        system = gm.build(tx, gm.ModelSettings(case=case))
        wall_hb = time.perf_counter()
        ss = hb.solve(system, SPEED, harmonics)
        wall_hb = time.perf_counter() - wall_hb
        report(f"configuration 1 (examples/config1.toml, gearbox.model.settings.build, case {case}), "
               f"c_d = {system.meshes[0].damping} s")
        report(f"  harmonic balance ({len(ss.harmonics)} orders): wall {wall_hb:.1f} s, "
               f"truncation error estimate {ss.error_estimate:.1e}, residual {ss.residual_norm:.1e}")
        runs = {}
        for name in methods:
            opts = {"rtol": 1e-6} if name == "rk45" else {}
            # rk45 on case IV is slow (thousands of harmonics per evaluation): time 0.1 s of it
            span = 0.1 if (name == "rk45" and case == "IV") else duration
            w, (t_run, dte, q), s = simulate(system, name, span, **opts)
            runs[name] = (w * duration / span, dte, q, s)
            if span == duration:
                t = t_run
        window = 0.2 if not args.quick else 0.1
        late = t > duration - window + 1e-12
        _, q_hb = ss.time_history(t[late])
        m0 = system.meshes[0]
        dte_hb = m0.W[0] @ q_hb - m0.ste(2 * np.pi * SPEED * t[late])
        iy = system.dof_index("pinion.y")
        for name, (w, dte, q, s) in runs.items():
            if dte.shape[0] != t.size:
                report(f"  {name:5s}  wall {w:7.2f} s per simulated second (0.1 s run, "
                       f"{s.steps} steps)  real-time factor {duration / w:6.3f}  "
                       f"({1e6 * w * COMM / duration:.1f} us per step)")
                continue
            e_dte = rel_rms(dte[late, 0], dte_hb)
            e_dyn = rel_rms(dte[late, 0] - dte[late, 0].mean(), dte_hb - dte_hb.mean())
            e_y = rel_rms(q[late, iy], q_hb[iy])
            if case == "I" and name == "fast" and not args.quick:
                assert e_dte <= 1e-3, f"fast disagrees with the exact harmonic balance: {e_dte}"
            report(f"  {name:5s}  wall {w:7.2f} s  real-time factor {duration / w:6.3f}  "
                   f"({1e6 * w * COMM / duration:.1f} us per step, {s.steps} sub-steps)  "
                   f"vs HB over the last {window} s: DTE {e_dte:.1e}, "
                   f"dynamic DTE {e_dyn:.1e}, pinion.y {e_y:.1e} (rel. r.m.s.)")
        if "rk45" in runs:
            n_r = runs["rk45"][1].shape[0]
            d_f, d_r = runs["fast"][1][:n_r, 0], runs["rk45"][1][:, 0]
            report(f"  fast vs rk45 over rk45's 0.1 s: DTE {rel_rms(d_f, d_r):.1e}; "
                   f"ratio rk45 / fast wall time per simulated second: "
                   f"{runs['rk45'][0] / runs['fast'][0]:.1f}")
        report("")
    out_dir = ROOT / "benchmarks" / "results"
    out_dir.mkdir(parents=True, exist_ok=True)
    if not args.quick:
        (out_dir / "stepper.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
