"""Crash loss of a logged run killed with SIGKILL, with a writer that stalls, under CPU load.

A child process runs the paper's configuration 1 (method fast, 30 Hz, 1e-4 s steps) logged
with ``runlog.TransientLog`` (flush interval 1 s, the default) and, after every
``record()``, writes the point's ``time.monotonic()`` into a shared memory-mapped array (the
page cache survives SIGKILL; CLOCK_MONOTONIC is the same clock in both processes). The
writer stalls: it alternates 0.1-0.8 s of stepping with 0.2-2.5 s without any call of the
log (sleeping, or a CPU-bound loop). Two CPU hogs keep the 2 cores busy the whole time. The
parent kills the child at a random moment 1.5-5 s into the run, salvages the log with
``gearbox.io.log_salvage.recover`` and measures the loss: the age at the kill of the oldest point
that was recorded but is not in the salvaged file (0 when nothing recorded was lost).
Promise (docs/logging.md): at most 1 s of wall time.

Baseline in the same run: the same kills with the recorder's flush thread switched off
(``flush_thread=False``: flushes driven only by the writer's own calls, the previous
behaviour), whose loss grows with the stall.

Run: .venv/bin/python benchmarks/bench_crash_loss.py [--kills 50] [--baseline-kills 15]
(writes benchmarks/results/crash_loss.txt)
"""
import argparse
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time

import numpy as np

from gearbox.io.log_reader import read_log
from gearbox.io.log_salvage import recover

N_MAX = 2_000_000
CHILD = textwrap.dedent("""
    import math, os, random, sys, time
    import numpy as np
    from gearbox.io.description_file import embedded_text, parse_text
    from gearbox.model.settings import ModelSettings, build
    from gearbox.io.runlog import TransientLog
    from gearbox.transient.methods import create_stepper
    from gearbox.transient.step_io import StepInputs
    path, stamps, thread, seed = sys.argv[1], sys.argv[2], sys.argv[3] == "1", int(sys.argv[4])
    rng = random.Random(seed)
    text = embedded_text("config1")
    settings = ModelSettings(case="I")
    stepper = create_stepper(build(parse_text(text), settings), "fast")
    mark = np.memmap(stamps, np.float64, mode="r+", shape=(%d,))
    inputs = StepInputs(30.0)
    with TransientLog(path, stepper=stepper, description_text=text, model_settings=settings,
                      communication_step_s=1e-4, flush_thread=thread) as log:
        mark[0] = time.monotonic()
        print("started", flush=True)
        k = 0
        while True:
            run_until = time.monotonic() + rng.uniform(0.1, 0.8)
            while time.monotonic() < run_until:
                k += 1
                stepper.advance(k * 1e-4, inputs)
                log.record(inputs, stepper)
                mark[k] = time.monotonic()
            stall = rng.uniform(0.2, 2.5)
            if rng.random() < 0.5:
                time.sleep(stall)
            else:
                end = time.monotonic() + stall
                x = 0.0
                while time.monotonic() < end:
                    x = math.sin(x + 1.0)
""" % N_MAX)


def one_kill(tmp, i, thread, rng):
    path = os.path.join(tmp, f"run_{i}.mcap")
    stamps = os.path.join(tmp, f"stamps_{i}.f8")
    with open(stamps, "wb") as f:
        f.truncate(8 * N_MAX)
    child = subprocess.Popen([sys.executable, "-c", CHILD, path, stamps, "1" if thread else "0",
                              str(i)], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "started"
        time.sleep(rng.uniform(1.5, 5.0))
        t_kill = time.monotonic()
        child.send_signal(signal.SIGKILL)
        child.wait()
    finally:
        if child.poll() is None:
            child.kill()
    mark = np.fromfile(stamps, np.float64)
    recorded = int(np.flatnonzero(mark)[-1]) + 1     # points 0 .. recorded-1 were recorded
    fixed = os.path.join(tmp, f"fixed_{i}.mcap")
    recover(path, fixed)
    log = read_log(fixed)
    saved = min(len(log.topics[t]) for t in ("/gear/inputs", "/gear/outputs", "/gear/state",
                                              "/solver/stats"))
    loss = 0.0 if saved >= recorded else t_kill - mark[saved]
    for p in (path, fixed, stamps):
        os.unlink(p)
    return loss, recorded, saved


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=50)
    parser.add_argument("--baseline-kills", type=int, default=15)
    parser.add_argument("--hogs", type=int, default=2)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results",
                                                      "crash_loss.txt"))
    args = parser.parse_args()
    rng = np.random.default_rng(7)
    load0 = os.getloadavg()[0]
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(args.hogs)]
    results = {True: [], False: []}
    try:
        with tempfile.TemporaryDirectory(prefix="gearbox-crash-") as tmp:
            order = [True] * args.kills + [False] * args.baseline_kills
            rng.shuffle(order)                      # interleaved: the same load for both
            for i, thread in enumerate(order):
                results[thread].append(one_kill(tmp, i, thread, rng))
                loss = results[thread][-1][0]
                print(f"kill {i + 1}/{len(order)} ({'flush thread' if thread else 'baseline'})"
                      f": loss {loss:.3f} s", flush=True)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    lines = [f"gearbox crash loss under SIGKILL (linux, {os.cpu_count()} CPUs, {args.hogs} CPU "
             f"hogs running, 1-min load average at start {load0:.2f}); TransientLog, flush "
             "interval 1 s, writer stalling 0.2-2.5 s between bursts of 0.1-0.8 s"]
    for thread, name in ((True, "flush thread (default)"),
                         (False, "baseline: flushes only on writes")):
        r = np.array([x[0] for x in results[thread]])
        if not len(r):
            continue
        lost_pts = sum(max(0, rec - sav) for _, rec, sav in results[thread])
        lines.append(f"  {name:34s} {len(r):3d} kills: loss max {r.max():.3f} s, "
                     f"p95 {np.percentile(r, 95):.3f} s, median {np.median(r):.3f} s, "
                     f"kills over 1 s: {int((r > 1.0).sum())}; points lost in all {lost_pts:,}")
    if results[True] and results[False]:
        a = max(x[0] for x in results[True])
        b = max(x[0] for x in results[False])
        lines.append(f"  largest loss, flush thread / baseline: {a / b if b else float('nan'):.2f}"
                     f" ({'met' if a <= 1.0 else 'NOT met'}: <= 1 s)")
    text = "\n".join(lines)
    print(text)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        f.write(text + "\n")


if __name__ == "__main__":
    main()
