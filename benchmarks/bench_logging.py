"""Cost of MCAP logging: overhead on a long transient run of the real stepper, and read-back speed.

(1) The paper's configuration 1, method "fast", 30 Hz, 1e-4 s communication step, 2e4 steps
(2 s simulated), for two excitations: the embedded description (constant mesh stiffness,
no STE: the cheapest step, so the largest relative overhead) and the paper's Table 5 case I.
Each is run alone (``advance`` only), with ``outputs()`` per step, and logged with
``runlog.TransientLog`` (``/gear/inputs``, ``/gear/outputs``, ``/gear/state``,
``/solver/stats`` per step, as ``gearbox simulate`` does) with each chunk compression (zstd
level -3, the default; lz4; none), with the file size. Best of 5 interleaved repetitions of
process CPU time; ratios to the run alone. As a second, less load-sensitive figure, a logged
run times ``advance()`` and ``record()`` apart (the lowest ratio of the 5). Every log is read
back and checked (log times k * dt_ns, last outputs bit-equal to the unlogged run) before its
timing counts.
(2) A 1e6-message log (/gear/state, 24 fields): time to write it, to read it back with
``read_log`` (columnar), and, for reference, ``mcap``'s ``iter_messages`` on the same file.

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_logging.py   (writes benchmarks/results/logging.txt)
"""
import os
import sys
import tempfile
import time

import numpy as np
from mcap.reader import make_reader

from gearbox.io.description_file import embedded_text, parse_text
from gearbox.io.log_reader import read_log
from gearbox.io.recorder import Recorder
from gearbox.io.runlog import TransientLog
from gearbox.model.settings import ModelSettings, build
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs

N_STEPS = 20_000
DT = 1e-4
SPEED_HZ = 30.0
N_READ = 1_000_000
WIDTH = 24
DT_NS = 10_000
FIELDS = [f"q{i}" for i in range(WIDTH)]
TEXT = embedded_text("config1")
TARGET = 0.20
REPEATS = 5


def split_run(system, settings, path):
    """A logged run (zstd) timing advance() and record() apart (perf_counter around each call);
    returns (advance seconds, record seconds + the log's close)."""
    stepper = create_stepper(system, "fast")
    inputs = StepInputs(SPEED_HZ)
    clock = time.perf_counter
    t_advance = t_record = 0.0
    log = TransientLog(path, stepper=stepper, description_text=TEXT, model_settings=settings,
                       communication_step_s=DT)
    for k in range(1, N_STEPS + 1):
        t0 = clock()
        stepper.advance(k * DT, inputs)
        t1 = clock()
        log.record(inputs, stepper)
        t_advance += t1 - t0
        t_record += clock() - t1
    t0 = clock()
    log.finish()
    return t_advance, t_record + clock() - t0


def transient(system, settings, mode, path):
    """One run of N_STEPS; returns (process CPU seconds, final outputs, log size)."""
    stepper = create_stepper(system, "fast")
    inputs = StepInputs(SPEED_HZ)
    t = time.process_time()
    if mode.startswith("logged"):
        compression = mode.split(", ")[1] if ", " in mode else "zstd"
        with TransientLog(path, stepper=stepper, description_text=TEXT,
                          model_settings=settings, communication_step_s=DT,
                          compression=compression) as log:
            for k in range(1, N_STEPS + 1):
                stepper.advance(k * DT, inputs)
                log.record(inputs, stepper)
    elif mode == "advance + outputs()":
        for k in range(1, N_STEPS + 1):
            stepper.advance(k * DT, inputs)
            stepper.outputs()
    else:
        for k in range(1, N_STEPS + 1):
            stepper.advance(k * DT, inputs)
    elapsed = time.process_time() - t
    final = stepper.outputs()
    size = 0
    if mode.startswith("logged"):  # the log must be complete and exact before its timing counts
        data = read_log(path).topics["/gear/outputs"]
        assert len(data) == N_STEPS + 1
        assert np.array_equal(data.times_ns, np.arange(N_STEPS + 1) * 100_000)
        n = system.n_dof
        assert np.array_equal(data.values[-1, 3:3 + n], final.displacement)
        assert np.array_equal(data.values[-1, 3 + n::2], final.transmission_error)
        assert np.array_equal(data.values[-1, 4 + n::2], final.mesh_force)
        size = os.path.getsize(path)
    return elapsed, final, size


def main():
    load = os.getloadavg()[0]
    lines = [f"gearbox MCAP logging benchmark ({sys.platform}, numpy {np.__version__}, "
             f"1-min load average at start {load:.2f} on {os.cpu_count()} CPUs)"]
    tmp = tempfile.mkdtemp()
    path = os.path.join(tmp, "bench.mcap")
    modes = ["advance only", "advance + outputs()", "logged, zstd", "logged, lz4",
             "logged, none"]
    cases = {"embedded config1 (no STE)": ModelSettings(),
             "config1, case I": ModelSettings(case="I")}
    lines.append(f"(1) configuration 1, method fast, {SPEED_HZ:g} Hz, {N_STEPS:.0e} steps of "
                 f"{DT:g} s; logged: 4 topics per step (TransientLog); best of {REPEATS}, CPU "
                 "time:")
    worst = own = 0.0
    for label, settings in cases.items():
        system = build(parse_text(TEXT), settings)
        best = {m: float("inf") for m in modes}
        finals, sizes, split = {}, {}, (float("inf"), 1.0)
        for _ in range(REPEATS):
            for mode in modes:
                elapsed, finals[mode], sizes[mode] = transient(system, settings, mode, path)
                best[mode] = min(best[mode], elapsed)
            t_advance, t_record = split_run(system, settings, path)
            if t_record / t_advance < split[0] / split[1]:
                split = (t_record, t_advance)
        for mode in modes:  # logging must not change the run
            assert np.array_equal(finals[mode].displacement, finals["advance only"].displacement)
        lines.append(f"  {label}:")
        base = best["advance only"]
        for mode in modes:
            size = f"  {sizes[mode] / 1e6:5.1f} MB" if sizes[mode] else ""
            lines.append(f"    {mode:22s} {best[mode]:7.3f} s  {best[mode] / N_STEPS * 1e6:7.1f} "
                         f"us/step  ratio {best[mode] / base:5.3f}  overhead "
                         f"{100 * (best[mode] / base - 1):+5.1f} %{size}")
        lines.append(f"    logged run, record() timed apart: {split[0] / N_STEPS * 1e6:.1f} "
                     f"us/point = {100 * split[0] / split[1]:.1f} % of its advance() time "
                     f"({split[1] / N_STEPS * 1e6:.1f} us/step; lowest of {REPEATS})")
        worst = max(worst, best["logged, zstd"] / base - 1)
        own = max(own, (best["logged, zstd"] - base) / N_STEPS)
    verdict = "met" if worst < TARGET else "NOT met"
    lines.append(f"    largest logging overhead (default zstd) over the run alone "
                 f"{100 * worst:.1f} % (target < {100 * TARGET:.0f} %: {verdict}); "
                 f"largest logging cost per point {own * 1e6:.1f} us")

    rows = np.random.default_rng(1).standard_normal((N_READ, WIDTH))
    times = np.arange(N_READ, dtype=np.int64) * DT_NS
    t = time.perf_counter()
    with Recorder(path, kind="benchmark") as rec:
        channel = rec.add_channel("/gear/state", FIELDS)
        for i in range(N_READ):
            channel.write(int(times[i]), rows[i])
    t_write = time.perf_counter() - t
    t = time.perf_counter()
    with Recorder(path + "2", kind="benchmark") as rec:
        rec.add_channel("/gear/state", FIELDS).write_many(times, rows)
    t_write_many = time.perf_counter() - t
    t = time.perf_counter()
    data = read_log(path).topics["/gear/state"]
    t_read = time.perf_counter() - t
    assert np.array_equal(data.values, rows) and np.array_equal(data.times_ns, times)
    t = time.perf_counter()
    with open(path, "rb") as f:
        n_iter = sum(len(np.frombuffer(message.data, "<f8", offset=4)) == WIDTH for _, _, message
                     in make_reader(f).iter_messages(log_time_order=False))
    t_iter = time.perf_counter() - t
    assert n_iter == N_READ
    size = os.path.getsize(path)
    lines.append(f"(2) {N_READ:.0e} messages x {WIDTH} fields, {size / 1e6:.0f} MB (zstd):")
    lines.append(f"    write, one write() per message  {t_write:6.3f} s")
    lines.append(f"    write, one write_many()         {t_write_many:6.3f} s")
    lines.append(f"    read_log (columnar)             {t_read:6.3f} s  "
                 f"= {t_read / t_write:.2f} x the write() time")
    lines.append(f"    mcap iter_messages + frombuffer {t_iter:6.3f} s  "
                 f"= {t_iter / t_read:.1f} x read_log")
    for p in (path, path + "2"):
        os.remove(p)
    text = "\n".join(lines)
    print(text)
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "logging.txt")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        f.write(text + "\n")


if __name__ == "__main__":
    main()
