"""Cost of one co-simulation step under libcosim (libcosimpy) and under the fmpy lockstep runner.

Three unconnected signal-source instances (the pure per-FMU-step cost of each master: set,
doStep, get, record), run side by side in one session; both results must be identical. Prints microseconds per FMU step, the ratio
libcosim / fmpy, and writes them to ``benchmarks/results/cosim_masters.txt``.

Run: ``python benchmarks/cosim_masters.py [n_steps]``
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gearbox.fmi.cosim import build_signal_source_fmu, run_with_fmpy, run_with_second_master


def main(n_steps: int = 20_000) -> str:
    with tempfile.TemporaryDirectory() as folder:
        source = build_signal_source_fmu(folder)
        fmus = {f"src{i}": source for i in range(3)}
        parameters = {(f"src{i}", "speed_waveform"): 3 for i in range(3)}
        outputs = [(f"src{i}", "angle") for i in range(3)]
        arguments = (fmus, [], parameters, outputs, 1e-4, n_steps * 1e-4)
        short = (fmus, [], parameters, outputs, 1e-4, 0.01)
        timings = {}
        for name, run in (("fmpy", run_with_fmpy), ("libcosim", run_with_second_master)):
            started = time.perf_counter()
            run(*short)  # process start, imports, unpacking: the fixed cost
            fixed = time.perf_counter() - started
            started = time.perf_counter()
            result = run(*arguments)
            total = time.perf_counter() - started
            timings[name] = (fixed, (total - fixed) / (n_steps * len(fmus)) * 1e6, result)
    reference = timings["fmpy"][2]
    for key, values in timings["libcosim"][2].items():
        assert np.array_equal(values, reference[key]), f"masters disagree on {key}"
    lines = [f"{n_steps} steps x {len(fmus)} pythonfmu instances, identical results"]
    for name, (fixed, per_step, _) in timings.items():
        lines.append(f"{name:9s} fixed {fixed:6.2f} s   {per_step:6.1f} us per FMU step")
    lines.append(f"ratio libcosim / fmpy per FMU step: "
                 f"{timings['libcosim'][1] / timings['fmpy'][1]:.2f}")
    text = "\n".join(lines)
    out = Path(__file__).resolve().parent / "results" / "cosim_masters.txt"
    out.parent.mkdir(exist_ok=True)
    out.write_text(text + "\n")
    return text


if __name__ == "__main__":
    print(main(int(sys.argv[1]) if len(sys.argv) > 1 else 20_000))
