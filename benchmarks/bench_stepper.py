"""Benchmark of the time steppers: real-time factor of "fast" against scipy RK45, same run.

Run: ``/work/venv/bin/python benchmarks/bench_stepper.py [--quick]``. Writes
``benchmarks/results/stepper.txt``.

For each system, 1 s of simulated time at 30 Hz pinion speed with a 1e-4 s communication step
(10,000 calls of ``advance`` plus ``outputs``, as an FMU host makes them), from rest. The
fast method runs three ways side by side: its numpy path, its compiled kernel called once per
step, and the kernel over the whole grid (``Stepper.advance_grid``, the outputs from
``Stepper.outputs_of``; the fastest of three such runs, as each takes a tenth of a second);
times count from the second step (the first builds the sub-step
matrices, a one-off of a few milliseconds, printed apart). Then a user model with the
geometric excitation and the logged run of ``gearbox simulate`` with either kernel:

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
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from stepper_cases import gear_pair  # noqa: E402

from gearbox.io.description_file import embedded_text, load, parse_text  # noqa: E402
from gearbox.io.runlog import simulate as simulate_logged  # noqa: E402
from gearbox.model import settings as gm  # noqa: E402
from gearbox.model.assembly import mesh_base_orders  # noqa: E402
from gearbox.solve import harmonic_balance as hb  # noqa: E402
from gearbox.transient.methods import create_stepper  # noqa: E402
from gearbox.transient.step_io import StepInputs  # noqa: E402

SPEED, COMM, DURATION = 30.0, 1e-4, 1.0


def simulate(system, method, duration, grid=False, **options):
    """Wall time of advance+outputs over the run, and the sampled DTE and displacements.

    ``grid``: one Stepper.advance_grid over the whole run, the outputs of every point from
    Stepper.outputs_of (bit for bit those of outputs()), as ``gearbox simulate`` takes them."""
    st = create_stepper(system, method, **options)
    n = int(round(duration / COMM))
    inp = StepInputs(SPEED)
    dte = np.empty((n, len(system.meshes)))
    q = np.empty((n, system.n_dof))
    # the first step apart: it builds the sub-step matrices (a one-off of a few ms)
    setup = time.perf_counter()
    st.advance(COMM, inp)
    o = st.outputs()
    dte[0], q[0] = o.transmission_error, o.displacement
    setup = time.perf_counter() - setup
    wall, cpu = time.perf_counter(), time.process_time()
    if grid:
        # a grid run takes a tenth of a second: the fastest of three (a fresh stepper each, the
        # same states), so that one scheduling hiccup of the shared machine does not count
        state, walls = st.get_state(), []
        for _ in range(3):
            st.set_state(state)
            start = time.perf_counter()
            g = st.advance_grid(np.arange(2, n + 1) * COMM, inp)
            dte[1:], _ = st.outputs_of(g.x, g.mesh_values, [g.inputs] * (n - 1))
            q[1:] = g.x[:, :system.n_dof]
            walls.append(time.perf_counter() - start)
    else:
        for k in range(1, n):
            st.advance((k + 1) * COMM, inp)
            o = st.outputs()
            dte[k] = o.transmission_error
            q[k] = o.displacement
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    if grid:
        wall, cpu = min(walls), cpu / 3
    label = f"{method}{'/' + st.options['kernel'] if 'kernel' in st.options else ''}"
    print(f"    ({label}{' grid' if grid else ''}: first step {1e3 * setup:.1f} ms, then wall "
          f"{wall:.2f} s, cpu {cpu:.2f} s for {duration} s simulated)", flush=True)
    # per simulated second, from the steps after the first
    return wall * n / max(n - 1, 1), (np.arange(1, n + 1) * COMM, dte, q), st


#: the fast method's variants timed side by side: numpy path, compiled kernel called once per
#: step, and the kernel over the whole grid in one call
FAST_RUNS = (("fast/numpy", {"kernel": "numpy"}, False), ("fast/c", {"kernel": "c"}, False),
             ("fast/c grid", {"kernel": "c"}, True))


def report_ratios(fast, report):
    w = {label: run[0] for label, run in fast.items()}
    d_c = fast["fast/c"][1][1]
    d_n = fast["fast/numpy"][1][1]
    diff = float(np.abs(d_c - d_n).max() / np.abs(d_n).max())
    report(f"  numpy / c per step: {w['fast/numpy'] / w['fast/c']:.1f} (one call per step), "
           f"{w['fast/numpy'] / w['fast/c grid']:.1f} (grid); DTE c vs numpy: largest "
           f"difference {diff:.1e} of the largest DTE")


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
    fast = {}
    for label, opts, grid in FAST_RUNS:
        fast[label] = simulate(pair, "fast", duration, grid=grid, **opts)
    w_fast, (t, dte_f, q_f), st = fast["fast/numpy"]
    w_rk, (_, dte_r, q_r), rk = simulate(pair, "rk45", duration, rtol=1e-6)
    w_ref, (_, dte_d, _), _ = simulate(pair, "dop853", min(duration, 0.2), rtol=1e-11)
    m = slice(0, dte_d.shape[0])
    err_r = rel_rms(dte_r[m], dte_d)
    report("hand-built 12-DOF pair (tests/stepper_cases.py), c_d = 1e-5 s")
    for label, (w, (_, dte, _), s) in fast.items():
        err = rel_rms(dte[m], dte_d)
        assert err <= 1e-3, f"{label} disagrees with DOP853 on the pair: {err:.2e}"
        report(f"  {label:12s} (order 6, {s.steps} sub-steps): wall {w:7.3f} s  real-time "
               f"factor {duration / w:7.2f}  ({1e6 * w * COMM / duration:5.1f} us per step)  "
               f"DTE error vs DOP853 1e-11 (first {min(duration, 0.2)} s) {err:.1e}")
    report(f"  rk45   (rtol 1e-6, {rk.steps} steps, {rk.rhs_evaluations} rhs): wall {w_rk:7.2f} s  "
           f"real-time factor {duration / w_rk:6.3f}  ({1e6 * w_rk * COMM / duration:.1f} us per "
           f"step)  DTE error {err_r:.1e}")
    report_ratios(fast, report)
    report(f"  ratio rk45 / fast (numpy) wall time: {w_rk / w_fast:.1f}")
    report("")

    # 2. configuration 1 ------------------------------------------------------------------
    tx = load(ROOT / "examples" / "config1.toml")
    o = mesh_base_orders(tx)["mesh"]
    n_m, n_s = (3, 4) if args.quick else (5, 8)
    fast_names = tuple(label for label, _, _ in FAST_RUNS)
    cases = (("I", hb.HarmonicSet.complete(12 * o["mesh"], o["mesh"]), fast_names),
             ("IV", hb.HarmonicSet.paper(n_m, n_s, o["mesh"], (o["shaft_i"], o["shaft_j"])),
              fast_names + ("rk45",)))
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
        variants = {label: (opts, grid) for label, opts, grid in FAST_RUNS}
        for name in methods:
            opts, grid = variants.get(name, ({"rtol": 1e-6}, False))
            # rk45 on case IV is slow (thousands of harmonics per evaluation): time 0.1 s of it
            span = 0.1 if (name == "rk45" and case == "IV") else duration
            w, (t_run, dte, q), s = simulate(system, name.split("/")[0], span, grid, **opts)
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
            if case == "I" and name.startswith("fast") and not args.quick:
                assert e_dte <= 1e-3, f"fast disagrees with the exact harmonic balance: {e_dte}"
            report(f"  {name:12s} wall {w:7.3f} s  real-time factor {duration / w:7.2f}  "
                   f"({1e6 * w * COMM / duration:5.1f} us per step, {s.steps} sub-steps)  "
                   f"vs HB over the last {window} s: DTE {e_dte:.1e}, "
                   f"dynamic DTE {e_dyn:.1e}, pinion.y {e_y:.1e} (rel. r.m.s.)")
        report_ratios({k: (v[0], (None, v[1])) for k, v in runs.items() if k != "rk45"},
                      report)
        if "rk45" in runs:
            n_r = runs["rk45"][1].shape[0]
            d_f, d_r = runs["fast/numpy"][1][:n_r, 0], runs["rk45"][1][:, 0]
            report(f"  fast vs rk45 over rk45's 0.1 s: DTE {rel_rms(d_f, d_r):.1e}; "
                   f"ratio rk45 / fast (numpy) wall time per simulated second: "
                   f"{runs['rk45'][0] / runs['fast/numpy'][0]:.1f}")
        report("")
    # 3. a user model with the geometric excitation ----------------------------------------
    text = (ROOT / "examples" / "helical_pair.toml").read_text(encoding="utf-8")
    text = text.replace("max_mesh_order = 8", "max_mesh_order = 10")
    system = gm.build(parse_text(text, "helical_pair", str(ROOT / "examples")),
                      gm.ModelSettings())
    fast = {label: simulate(system, "fast", duration, grid=grid, **opts)
            for label, opts, grid in FAST_RUNS}
    report("examples/helical_pair.toml with max_mesh_order = 10 (geometric excitation, "
           f"{fast['fast/c'][2].table.nu.size} orders in the table)")
    for label, (w, _, s) in fast.items():
        report(f"  {label:12s} wall {w:7.3f} s  real-time factor {duration / w:7.2f}  "
               f"({1e6 * w * COMM / duration:5.1f} us per step, {s.steps} sub-steps)")
    report_ratios(fast, report)
    report("")

    # 4. the logged run of `gearbox simulate` -----------------------------------------------
    report(f"gearbox simulate (gearbox.io.runlog.simulate), configuration 1 case I, "
           f"{duration} s logged (MCAP, zstd): wall per communication step, log included")
    walls = {}
    with tempfile.TemporaryDirectory(prefix="bench_stepper_") as tmp:
        for kernel in ("numpy", "c"):
            wall = time.perf_counter()
            simulate_logged(Path(tmp) / f"{kernel}.mcap", embedded_text("config1"),
                            speed_hz=SPEED, duration_s=duration, step_s=COMM,
                            options={"kernel": kernel})
            walls[kernel] = time.perf_counter() - wall
            report(f"  kernel {kernel:5s}  wall {walls[kernel]:7.3f} s  real-time factor "
                   f"{duration / walls[kernel]:7.2f}  "
                   f"({1e6 * walls[kernel] * COMM / duration:5.1f} us per step)")
    report(f"  numpy / c: {walls['numpy'] / walls['c']:.1f}")
    report("")
    out_dir = ROOT / "benchmarks" / "results"
    out_dir.mkdir(parents=True, exist_ok=True)
    if not args.quick:
        (out_dir / "stepper.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
