"""Cost of the time-varying solvers on a pair with Timoshenko shafts (Craig-Bampton reduced)
against the same pair with massless shafts, measured in the same run (issue 14: 'LTV speed maps
and the FMU stepper on the reduced model as fast as today's pair within a factor of two').

Case: examples/spur_pair_shafts.toml (20 Timoshenko elements a shaft, 252 DOF; reduced by
gearbox.model.settings.build to 36 at the default cut-off of 20 kHz) and the baseline, the same
file with `model = "fe"` (massless Euler shafts, 12 DOF, what the project has always solved),
both with the example's own excitation:

- LTV speed map as `gearbox speedmap` computes it (harmonic sets chosen per speed for a 1e-3
  r.m.s. error, Floquet flags by collocation), 2000 speeds 5-200 Hz (mesh 135 Hz - 5.4 kHz),
  outputs pinion.y, mesh.force and input.bearing0.force_y; CPU time, best of 3;
- the fast stepper as the FMU drives it: 1 s at 30 Hz, communication step 1e-4 s, advance +
  outputs per step (10,000 steps); microseconds per step, best of 3;
- the FMU itself under fmpy (a child process, built from each description): the same run,
  wall time per step (a 1 s run less a 0.05 s one, so start-up cancels);
- both pairs with the gyroscopic term off and on (its default is on for timoshenko trains, off
  for massless ones, and with it a speed map solves speed by speed), and the reduced model at
  cut-offs 10 and 40 kHz (DOF count and the same two costs).

Timings are on a shared 2-core machine: the ratios are measured in the same run; the 1-minute
load is printed. Writes benchmarks/results/reduced.txt.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_reduced.py [--quick]
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings, build
from gearbox.model.validation import transmission_from_dict
from gearbox.solve.speed_map import speed_map
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "spur_pair_shafts.toml"
OUTPUTS = ["pinion.y", "mesh.force", "input.bearing0.force_y"]
SPEED, STEP = 30.0, 1e-4


def best(f, n=3):
    """(best CPU time, best wall time, last result) of n runs."""
    cpu, wall, r = [], [], None
    for _ in range(n):
        c0, w0 = time.process_time(), time.perf_counter()
        r = f()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return min(cpu), min(wall), r


def stepper_run(system, duration):
    st = create_stepper(system, "fast")
    inputs = StepInputs(SPEED)
    n = int(round(duration / STEP))
    for k in range(1, n + 1):
        st.advance(k * STEP, inputs)
        st.outputs()
    if not np.all(np.isfinite(st.q)):
        raise RuntimeError("stepper diverged")
    return n


def fmu_per_step(description, tmp):
    """Wall microseconds per communication step of the FMU under fmpy (child process): a 1 s
    run less a 0.05 s run, so that start-up, build-up of the system and instantiation cancel."""
    from gearbox.fmi.build import build_fmu
    from gearbox.fmi.cosim import run_with_fmpy
    fmu = build_fmu(tmp, description)
    walls = []
    for duration in (0.05, 1.0):
        t0 = time.perf_counter()
        r = run_with_fmpy({"gb": fmu}, [], {("gb", "speed"): SPEED}, [("gb", "pinion.y")],
                          STEP, duration)
        walls.append(time.perf_counter() - t0)
        assert np.all(np.isfinite(r["gb.pinion.y"]))
    return 1e6 * (walls[1] - walls[0]) / round(0.95 / STEP)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="400 speeds, 0.2 s runs, no FMU")
    args = ap.parse_args(argv)
    points, duration = (400, 0.2) if args.quick else (2000, 1.0)
    load_avg = os.getloadavg()[0]
    tx = load(EXAMPLE)
    d = tomllib.loads(EXAMPLE.read_text())
    for s in d["shafts"]:
        s["model"] = "fe"
    tx_fe = transmission_from_dict(d, base_dir=str(EXAMPLE.parent))
    speeds = np.geomspace(5.0, 200.0, points)
    # the gyroscopic term is on by default for timoshenko trains and off for massless ones;
    # with it a speed map solves speed by speed (its mean receptance changes with the speed),
    # so the cost of the reduction is compared at equal physics, with the term off and on
    cases = [("massless pair (fe)", tx_fe, ModelSettings()),
             ("massless pair, gyroscopic on", tx_fe, ModelSettings(gyroscopic=True)),
             ("Timoshenko 20 kHz, gyroscopic off", tx, ModelSettings(gyroscopic=False)),
             ("Timoshenko 20 kHz (default: gyro on)", tx, ModelSettings())]
    cases += [(f"Timoshenko {c / 1e3:g} kHz, gyroscopic off", tx,
               ModelSettings(shaft_cutoff_hz=c, gyroscopic=False)) for c in (10000.0, 40000.0)]
    rows = []
    for label, t, settings in cases:
        system = build(t, settings)
        c_map, w_map, r = best(lambda: speed_map(t, settings, speeds, OUTPUTS, system=system))
        if not np.all(np.isfinite(r.rms)):
            raise RuntimeError(f"{label}: non-finite speed map")
        c_st, w_st, n = best(lambda: stepper_run(system, duration))
        rows.append((label, system.n_dof, c_map, w_map, 1e6 * c_st / n, 1e6 * w_st / n))
        print(rows[-1], flush=True)
    base = rows[0]
    lines = [f"Reduced Timoshenko pair against the massless pair, same run; 1-minute load at "
             f"start {load_avg:.2f}; OPENBLAS_NUM_THREADS="
             f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}",
             f"speed map: {points} speeds 5-200 Hz, outputs {', '.join(OUTPUTS)}, sets for a 1e-3 "
             f"r.m.s. error, Floquet flags; CPU time best of 3 (wall in brackets)",
             f"stepper: fast, {duration:g} s at {SPEED:g} Hz, step {STEP:g} s, advance + outputs; "
             "CPU microseconds per step, best of 3 (wall in brackets)", ""]
    for label, n, cm, wm, cs, ws in rows:
        lines.append(f"{label:37s} {n:3d} DOF  map {cm:7.2f} s ({wm:6.2f}) = {cm / base[2]:5.2f} x"
                     f"   stepper {cs:6.1f} us ({ws:6.1f}) = {cs / base[4]:4.2f} x")
    same = {r[0]: r for r in rows}
    off = same["Timoshenko 20 kHz, gyroscopic off"]
    on = same["Timoshenko 20 kHz (default: gyro on)"]
    gyro = same["massless pair, gyroscopic on"]
    lines.append(f"at equal physics, reduced / massless: gyroscopic off map "
                 f"{off[2] / base[2]:.2f} x, stepper {off[4] / base[4]:.2f} x; gyroscopic on "
                 f"map {on[2] / gyro[2]:.2f} x, stepper {on[4] / gyro[4]:.2f} x")
    if not args.quick:
        with tempfile.TemporaryDirectory() as tmp:
            fe_file = Path(tmp) / "spur_pair_fe.toml"
            fe_file.write_text(EXAMPLE.read_text().replace('model = "timoshenko"', 'model = "fe"'))
            us_fe = fmu_per_step(fe_file, Path(tmp) / "a")
            us_red = fmu_per_step(EXAMPLE, Path(tmp) / "b")
        lines.append(f"FMU under fmpy (child process; a 1 s run less a 0.05 s run at {SPEED:g} Hz, "
                     f"step {STEP:g} s), wall per step: massless {us_fe:.1f} us, Timoshenko "
                     f"(20 kHz) {us_red:.1f} us = {us_red / us_fe:.2f} x")
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        out = ROOT / "benchmarks" / "results"
        out.mkdir(parents=True, exist_ok=True)
        (out / "reduced.txt").write_text(text + "\n")


if __name__ == "__main__":
    main()
