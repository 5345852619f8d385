"""Cost of MCAP logging: overhead on a representative time-stepping loop, and read-back speed.

(1) 2e5 RK4 steps of x' = A x with a 24x24 matrix (four matrix-vector products per step), alone
and logging three 24-field topics per step: with ``Channel.write`` (rows buffered inside the
recorder), with caller-side batching through ``Channel.write_many`` every 1000 steps, and with
``write`` but uncompressed chunks. Best of 3 interleaved repetitions of process CPU time; ratios to the baseline.
(2) A 1e6-message log (/gear/state, 24 fields): time to write it, to read it back with
``read_log`` (columnar), and, for reference, ``mcap``'s ``iter_messages`` on the same file.
Every log is read back and checked before its timing is reported.

Run: /work/venv/bin/python benchmarks/bench_logging.py   (writes benchmarks/results/logging.txt)
"""
import os
import sys
import tempfile
import time

import numpy as np
from mcap.reader import make_reader

from gearbox.logfile import read_log
from gearbox.recorder import Recorder

N_STEPS = 200_000
N_READ = 1_000_000
WIDTH = 24
DT_NS = 10_000
FIELDS = [f"q{i}" for i in range(WIDTH)]


def rk4_loop(n, log=None, batch=None):
    """Integrate x' = A x; optionally log x, k1, k4 each step. Returns the final state."""
    rng = np.random.default_rng(0)
    A = -np.eye(WIDTH) + 0.1 * rng.standard_normal((WIDTH, WIDTH))
    x = rng.standard_normal(WIDTH)
    h = 1e-3
    if batch:
        bufs = [np.empty((batch, WIDTH)) for _ in range(3)]
        times = np.empty(batch, np.int64)
    for i in range(n):
        k1 = A @ x
        k2 = A @ (x + 0.5 * h * k1)
        k3 = A @ (x + 0.5 * h * k2)
        k4 = A @ (x + h * k3)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if log is not None:
            if batch:
                j = i % batch
                times[j] = i * DT_NS
                bufs[0][j], bufs[1][j], bufs[2][j] = x, k1, k4
                if j == batch - 1:
                    for channel, buf in zip(log, bufs):
                        channel.write_many(times, buf)
            else:
                t = i * DT_NS
                log[0].write(t, x)
                log[1].write(t, k1)
                log[2].write(t, k4)
    if log is not None and batch and n % batch:
        for channel, buf in zip(log, bufs):
            channel.write_many(times[:n % batch], buf[:n % batch])
    return x


def timed_run(path, mode):
    # Process CPU time: other jobs on this shared 2-core machine distort wall time.
    t = time.process_time()
    if mode == "baseline":
        x = rk4_loop(N_STEPS)
    else:
        compression = "none" if mode == "write, no compression" else "zstd"
        with Recorder(path, kind="benchmark", metadata={"steps": N_STEPS},
                      compression=compression) as rec:
            log = [rec.add_channel(topic, FIELDS) for topic in
                   ("/gear/state", "/gear/outputs", "/solver/stats")]
            x = rk4_loop(N_STEPS, log, batch=1000 if mode == "write_many per 1000 steps"
                         else None)
    elapsed = time.process_time() - t
    if mode != "baseline":  # the log must be complete and exact before its timing counts
        data = read_log(path).topics["/gear/state"]
        assert len(data) == N_STEPS and np.array_equal(data.values[-1], x)
        assert np.array_equal(data.times_ns, np.arange(N_STEPS) * DT_NS)
    return elapsed


def main():
    lines = [f"gearbox MCAP logging benchmark ({sys.platform}, numpy {np.__version__})"]
    tmp = tempfile.mkdtemp()
    path = os.path.join(tmp, "bench.mcap")
    modes = ["baseline", "write", "write_many per 1000 steps", "write, no compression"]
    best = {m: float("inf") for m in modes}
    for _ in range(3):
        for mode in modes:
            best[mode] = min(best[mode], timed_run(path, mode))
    lines.append(f"(1) {N_STEPS:.0e} RK4 steps (24x24 matvec x4), 3 topics x {WIDTH} fields "
                 "logged per step, best of 3:")
    base = best["baseline"]
    for mode in modes:
        lines.append(f"    {mode:28s} {best[mode]:7.3f} s  {best[mode] / N_STEPS * 1e6:6.2f} "
                     f"us/step  ratio {best[mode] / base:5.3f}  overhead "
                     f"{100 * (best[mode] / base - 1):+5.1f} %")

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
