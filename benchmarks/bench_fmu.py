"""Real-time factor of the gearbox FMU and its per-step overhead over the bare stepper.

Configuration 1 at 30 Hz, transient mode, "fast" method, communication step 1e-4 s, for the
paper's excitation cases I (mesh orders only) and IV (shaft orders and sidebands too), measured
side by side in one run:

- stepper: ``Stepper.advance`` + ``outputs()`` in a Python loop (the baseline);
- slave: the FMU's slave class in-process, ``do_step`` + ``get_real`` of every output;
- slave, logged: the same with ``log_path`` set (every step recorded to an MCAP file);
- fmpy: the built FMU through fmpy's ``FMU2Slave`` in a child process, ``setReal(speed)`` +
  ``doStep`` + ``getReal`` of every output (what a Python co-simulation host pays);
- C host: the same calls from tests/c_host/fmi2_host.c (compiled here), a process without
  Python, through the FMU's native layer (what a C/C++ co-simulation host pays);
- fmpy / C host, Python per step: the same with ``GEARBOX_FMU_NATIVE_STEP=0``: every FMI call
  through the slave in Python (the FMU's native step off), for the before/after comparison;
- fmpy / C host, logged (and Python per step): the same with ``log_path`` set, every step
  written to an MCAP file;
- stepper / fmpy / C host, run-up: a new speed every step (30 Hz + RAMP per step), the native
  step on and off;
- fmpy, pythonfmu binary: the fmpy path with pythonfmu's prebuilt binary in place of the native
  layer (the FMU's binary before the native layer), for the before/after comparison.

Each case runs twice, with the stepper's numpy path and with its compiled kernel (the FMU's
stepper option kernel = "auto" follows the environment variable GEARBOX_KERNEL, set here for
this process and the hosts it starts), and the ratio of the two is printed.

Every path must give the same final outputs before its time counts. Each path first takes
``--warmup`` untimed steps (the one-off set-up of the sub-step matrices, caches, imports), then
``--repeats`` timed runs of ``--steps`` steps each, continuing the same run; the fastest run
counts (the machine is shared: the minimum is the least disturbed). Figures per path:
microseconds per communication step, real-time factor = simulated time / wall time (> 1 is
faster than real time), and the ratio of its time to the stepper's, measured in the same run.
Writes benchmarks/results/fmu.txt.

    python benchmarks/bench_fmu.py [--steps N] [--repeats R] [--warmup W]
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gearbox.fmi.build import GEARBOX_FMU_SCRIPT, build_fmu, write_build_info  # noqa: E402
from gearbox.fmi.variables import output_names  # noqa: E402
from gearbox.io import description_file as description_io  # noqa: E402
from gearbox.model import settings as model  # noqa: E402
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs  # noqa: E402

SPEED, STEP, DAMPING = 30.0, 1e-4, 1e-4
RAMP = 1e-3                              # Hz per step of the run-up rows (30 -> 42 Hz)
NATIVE_ENV = "GEARBOX_FMU_NATIVE_STEP"   # "0": every FMI call through Python (native_step.py)
OUTPUTS = output_names(("pinion", "gear"), ("mesh",))

CHILD = textwrap.dedent('''
    import json, sys, time
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path, case, n, step = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    outputs, warmup, repeats = json.loads(sys.argv[5]), int(sys.argv[6]), int(sys.argv[7])
    log, ramp = sys.argv[8], float(sys.argv[9])
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    s.instantiate()
    s.setString([vr["case"]], [case]); s.setReal([vr["damping"]], [1e-4])
    if log:
        s.setString([vr["log_path"]], [log])
    s.setupExperiment(startTime=0.0); s.enterInitializationMode(); s.exitInitializationMode()
    out_vrs = [vr[o] for o in outputs]
    speed_vr = [vr["speed"]]
    walls, k = [], 0
    for run in range(repeats + 1):
        wall = time.perf_counter()
        for _ in range(warmup if run == 0 else n):
            s.setReal(speed_vr, [30.0 + ramp * k])
            s.doStep(k * step, step)
            values = s.getReal(out_vrs)
            k += 1
        walls.append(time.perf_counter() - wall)
    s.terminate(); s.freeInstance()
    print("RESULT " + json.dumps({"wall": min(walls[1:]), "last": list(values)}))
''')


def bench_stepper(case, n, warmup, repeats, ramp=0.0):
    system = model.build(description_io.load("config1"),
                         model.ModelSettings(model="LTV", damping=DAMPING, case=case))
    stepper = create_stepper(system, "fast")
    inputs = StepInputs(SPEED)
    walls, k = [], 0
    for run in range(repeats + 1):
        wall = time.perf_counter()
        for _ in range(warmup if run == 0 else n):
            if ramp:                                   # a run-up: the host's new speed
                inputs = StepInputs(SPEED + ramp * k)
            stepper.advance(k * STEP + STEP, inputs)  # as the FMU: t_k + h
            o = stepper.outputs()
            k += 1
        walls.append(time.perf_counter() - wall)
    wall = min(walls[1:])
    mesh = np.column_stack([o.transmission_error, o.mesh_force]).ravel()
    return (wall, np.concatenate([[o.theta], o.displacement, o.velocity, mesh]),
            stepper.steps / k)


def bench_slave(case, n, resources, warmup, repeats, log_path=None):
    spec = importlib.util.spec_from_file_location("gearbox_fmu_slave", GEARBOX_FMU_SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    slave = module.Gearbox(instance_name="bench", resources=str(resources))
    vr = {v.name: v.value_reference for v in slave.vars.values()}
    slave.set_string([vr["case"]], [case])
    if log_path is not None:
        slave.set_string([vr["log_path"]], [str(log_path)])
    slave.set_real([vr["damping"], vr["speed"]], [DAMPING, SPEED])
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    out_vrs = [vr[o] for o in OUTPUTS]
    speed_vr = [vr["speed"]]
    walls, k = [], 0
    for run in range(repeats + 1):
        wall = time.perf_counter()
        for _ in range(warmup if run == 0 else n):
            slave.set_real(speed_vr, [SPEED])
            assert slave.do_step(k * STEP, STEP)
            values = slave.get_real(out_vrs)
            k += 1
        walls.append(time.perf_counter() - wall)
    slave.terminate()                        # finishes the log, if any
    return min(walls[1:]), np.array(values)


def bench_fmpy(case, n, fmu, work, warmup, repeats, native=True, log="", ramp=0.0):
    script = Path(work) / "child.py"
    script.write_text(CHILD)
    env = {**os.environ, NATIVE_ENV: "1" if native else "0"}
    done = subprocess.run([sys.executable, "-I", str(script), str(fmu), case, str(n), str(STEP),
                           json.dumps(OUTPUTS), str(warmup), str(repeats), str(log),
                           repr(ramp)],
                          capture_output=True, text=True, timeout=900, env=env)
    if done.returncode != 0:
        raise RuntimeError(done.stdout + done.stderr)
    line = next(x for x in done.stdout.splitlines() if x.startswith("RESULT "))
    result = json.loads(line[7:])
    return result["wall"], np.array(result["last"])


def with_pythonfmu_binary(fmu, dest):
    """A copy of the FMU whose binary is pythonfmu's prebuilt wrapper."""
    import zipfile

    import pythonfmu
    lib = Path(pythonfmu.__file__).parent / "resources/binaries/linux64/libpythonfmu-export.so"
    out = Path(dest) / "old" / "Gearbox.fmu"
    out.parent.mkdir()
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for info in src.infolist():
            if not info.filename.startswith("binaries/"):
                z.writestr(info, src.read(info))
        z.write(lib, "binaries/linux64/Gearbox.so")
    return out


def bench_c_host(case, n, fmu, work, warmup, repeats, native=True, log="", ramp=0.0):
    import re
    import zipfile
    work = Path(work)
    host, folder = work / "fmi2_host", work / "unzipped"
    if not host.exists():
        subprocess.run([os.environ.get("CC", "cc"), "-O2", "-o", str(host),
                        str(ROOT / "tests/c_host/fmi2_host.c"), "-I",
                        str(ROOT / "fmu_src/native"), "-ldl"], check=True)
        with zipfile.ZipFile(fmu) as z:
            z.extractall(folder)
    from fmpy import read_model_description
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    command = [str(host), "--bench", f"{vr['speed']}={SPEED!r}", "--ramp", repr(ramp),
               "--warmup", str(warmup),
               "--repeats", str(repeats), str(folder), md.coSimulation.modelIdentifier,
               md.guid, str(n), repr(STEP), f"s:{vr['case']}={case}",
               f"r:{vr['damping']}={DAMPING!r}",
               *([f"s:{vr['log_path']}={log}"] if log else []),
               "--", *[str(vr[o]) for o in OUTPUTS]]
    env = {"PATH": "/usr/bin:/bin", "OPENBLAS_NUM_THREADS": "1",
           NATIVE_ENV: "1" if native else "0"}
    if "GEARBOX_KERNEL" in os.environ:
        env["GEARBOX_KERNEL"] = os.environ["GEARBOX_KERNEL"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=900, env=env)
    if done.returncode != 0:
        raise RuntimeError(done.stdout[-3000:] + done.stderr[-3000:])
    row = next(x for x in done.stdout.splitlines() if x.startswith("t="))
    wall = float(re.search(r"WALL (\S+)", done.stdout).group(1))
    return wall, np.array([float.fromhex(x) for x in row[2:].split()[1:]])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="steps per timed run")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs; the fastest counts")
    parser.add_argument("--warmup", type=int, default=200, help="untimed steps first")
    args = parser.parse_args(argv)
    n, w, r = args.steps, args.warmup, args.repeats
    load_avg = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [f"gearbox FMU benchmark: configuration 1, {SPEED:g} Hz, transient, method fast, "
             f"communication step {STEP:g} s, c_d = {DAMPING:g} s",
             f"{w} untimed warm-up steps, then the fastest of {r} runs of {n} steps "
             f"({n * STEP:g} s simulated each); 1-minute load average at start {load_avg:.2f}",
             "real-time factor = simulated time / wall time (> 1: faster than real time); "
             f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}", ""]
    with tempfile.TemporaryDirectory(prefix="bench_fmu_") as work:
        fmu = build_fmu(work)
        resources = Path(work) / "resources"
        resources.mkdir()
        write_build_info(resources)
        old = with_pythonfmu_binary(fmu, work)
        for case in ("I", "IV"):
            summary = {}
            for kernel in ("numpy", "c"):
                # the stepper option kernel = "auto" (the FMU's) follows GEARBOX_KERNEL, in this
                # process and in the hosts started from it
                os.environ["GEARBOX_KERNEL"] = kernel
                t_step, ref, substeps = bench_stepper(case, n, w, r)
                t_slave, slave_out = bench_slave(case, n, resources, w, r)
                t_logged, logged_out = bench_slave(case, n, resources, w, r,
                                                   Path(work) / f"run_{case}_{kernel}.mcap")
                assert np.array_equal(ref, logged_out), "logged slave differs from the stepper"
                t_fmpy, fmpy_out = bench_fmpy(case, n, fmu, work, w, r)
                t_c, c_out = bench_c_host(case, n, fmu, work, w, r)
                # every path runs the same code: identical outputs before any time counts
                assert np.array_equal(ref, slave_out), "slave differs from the stepper"
                assert np.array_equal(ref, fmpy_out), "fmpy-hosted FMU differs from the stepper"
                assert np.array_equal(ref, c_out), "C-hosted FMU differs from the stepper"
                rows = [("stepper (baseline)", t_step), ("slave in-process", t_slave),
                        ("slave, logged to MCAP", t_logged),
                        ("FMU through fmpy", t_fmpy), ("FMU in the C host", t_c)]
                if kernel == "c":
                    # the native step off: every call through Python, as before it existed
                    t_fmpy_py, fmpy_py_out = bench_fmpy(case, n, fmu, work, w, r, native=False)
                    t_c_py, c_py_out = bench_c_host(case, n, fmu, work, w, r, native=False)
                    assert np.array_equal(ref, fmpy_py_out) and np.array_equal(ref, c_py_out)
                    rows += [("fmpy, Python per step", t_fmpy_py),
                             ("C host, Python per step", t_c_py)]
                    # logged to MCAP (every step), the native step on and off
                    for native in (True, False):
                        tag = "" if native else ", Python per step"
                        log = Path(work) / f"fmu_{case}_{native}"
                        t_fl, out_fl = bench_fmpy(case, n, fmu, work, w, r, native,
                                                  log.with_suffix(".fmpy.mcap"))
                        t_cl, out_cl = bench_c_host(case, n, fmu, work, w, r, native,
                                                    log.with_suffix(".c.mcap"))
                        assert np.array_equal(ref, out_fl) and np.array_equal(ref, out_cl)
                        rows += [(f"fmpy, logged{tag}", t_fl), (f"C host, logged{tag}", t_cl)]
                    # a run-up: a new speed every step (RAMP Hz a step)
                    t_ru, ru_ref, _ = bench_stepper(case, n, w, r, RAMP)
                    rows.append(("stepper, run-up", t_ru))
                    for native in (True, False):
                        tag = "" if native else ", Python per step"
                        t_fr, out_fr = bench_fmpy(case, n, fmu, work, w, r, native, ramp=RAMP)
                        t_cr, out_cr = bench_c_host(case, n, fmu, work, w, r, native, ramp=RAMP)
                        assert np.array_equal(ru_ref, out_fr) and np.array_equal(ru_ref, out_cr)
                        rows += [(f"fmpy, run-up{tag}", t_fr), (f"C host, run-up{tag}", t_cr)]
                    t_old, old_out = bench_fmpy(case, n, old, work, w, r)
                    assert np.array_equal(ref, old_out), "pythonfmu binary differs"
                    rows.append(("fmpy, pythonfmu binary", t_old))
                summary[kernel] = dict(rows)
                start = len(lines)
                lines.append(f"case {case}, kernel {kernel}: {substeps:g} internal sub-steps per "
                             "communication step")
                for label, wall in rows:
                    lines.append(f"  {label:32s} {wall / n * 1e6:8.1f} us/step   real-time "
                                 f"factor {n * STEP / wall:6.2f}   x{wall / t_step:5.2f} of the "
                                 "stepper")
                lines.append(f"  per-step overhead: slave {(t_slave - t_step) / n * 1e6:6.1f} us, "
                             f"its MCAP log {(t_logged - t_slave) / n * 1e6:6.1f} us, "
                             f"fmpy host {(t_fmpy - t_step) / n * 1e6:6.1f} us, C host "
                             f"{(t_c - t_step) / n * 1e6:6.1f} us")
                if kernel == "c":
                    lines.append(f"  native step on / off: through fmpy "
                                 f"x{t_fmpy / t_fmpy_py:5.2f}, in the C host x{t_c / t_c_py:5.2f}")
                    d = dict(rows)
                    py = ", logged, Python per step"
                    lines.append(f"  logged, native step on / off: through fmpy x"
                                 f"{d['fmpy, logged'] / d['fmpy' + py]:5.2f}, in the C host "
                                 f"x{d['C host, logged'] / d['C host' + py]:5.2f}")
                    py = ", run-up, Python per step"
                    lines.append(f"  run-up, native step on / off: through fmpy x"
                                 f"{d['fmpy, run-up'] / d['fmpy' + py]:5.2f}, in the C host "
                                 f"x{d['C host, run-up'] / d['C host' + py]:5.2f}")
                    lines.append(f"  native layer / pythonfmu binary through fmpy: "
                                 f"x{t_fmpy / t_old:5.2f}")
                print("\n".join(lines[start:]), flush=True)
            lines.append(f"case {case}, numpy / c time per step: " + ", ".join(
                f"{label} {summary['numpy'][label] / summary['c'][label]:.2f}"
                for label in summary["numpy"] if label in summary["c"]))
            lines.append("")
        os.environ.pop("GEARBOX_KERNEL", None)
    text = "\n".join(lines)
    print(text)
    out = ROOT / "benchmarks" / "results" / "fmu.txt"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text + "\n")
    print(f"written: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
