"""The CLI's default LTV speed map of configuration 1, timed as a user runs it.

`gearbox speedmap config1 --case X --json OUT` with every other option at its default (2000 points
1-1800 Hz, pinion.y, harmonic sets chosen per speed for an r.m.s. waveform error <= 1e-3,
Floquet flags), as a fresh process: start-up, imports and model build included. In the same run:

- today's code path (the ``main`` branch, exported to a temporary folder with ``git archive``
  and run the same way, its default: the paper's (4, 4) set plus the excitation orders), when
  the repository has that branch; its accuracy at the five speeds of docs/forced_response.md
  is in tests/test_converged_sets.py;
- the paper's fixed (4, 4) set with this code (``--mesh-harmonics 4 --shaft-harmonics 4``);
- RK45 run from rest to steady state (14 / (zeta_1 omega_1) plus one mesh cycle) at one speed,
  times 2000 for a map (the time-domain alternative).

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_speed_map.py [CASE ...]
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def cli(python, args, env=None, cwd=None):
    """Wall time [s] and the JSON map of one `gearbox speedmap` run in a fresh process."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "map.json"
        t0 = time.perf_counter()
        done = subprocess.run([python, "-m", "gearbox.cli.main", "speedmap", "config1",
                               *args, "--json", str(out)], capture_output=True, text=True,
                              env=env, cwd=cwd)
        wall = time.perf_counter() - t0
        if done.returncode != 0:
            raise RuntimeError(done.stderr)
        return wall, json.loads(out.read_text())["maps"]["LTV"], done.stdout.strip()


def baseline_tree(tmp: Path):
    """The main branch's gearbox package in tmp, or None."""
    ok = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "-q", "main"],
                        capture_output=True).returncode == 0
    if not ok:
        return None
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "main", "gearbox", "fmu_src"],
                             capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive, check=True)
    return tmp


def rk45_per_speed(case: str, speed_hz: float) -> float:
    from scipy.integrate import solve_ivp

    from gearbox.io.description_file import load
    from gearbox.model.settings import ModelSettings, build
    from gearbox.solve import harmonic_balance as hb
    system = build(load("config1"), ModelSettings(case=case))
    prep = hb.prepare(system)
    w1 = np.sqrt(prep.omega2.min())
    zeta1 = system.meshes[0].damping * w1 / 2
    Tm = 1.0 / (speed_hz * 27)
    t_end = np.ceil(14 / (zeta1 * w1) / Tm) * Tm + Tm
    n, Minv, W = system.n_dof, np.linalg.inv(system.M), 2 * np.pi * speed_hz

    def rhs(t, y):
        th = W * t
        acc = Minv @ (system.ste_force(th) - system.damping(th) @ y[n:]
                      - system.stiffness(th) @ y[:n])
        return np.concatenate([y[n:], acc])

    t0 = time.perf_counter()
    solve_ivp(rhs, (0, t_end), np.zeros(2 * n), method="RK45", rtol=1e-8, atol=1e-14)
    return time.perf_counter() - t0


def main(cases):
    cases = list(cases)
    lines = []

    def out(s=""):
        print(s, flush=True)
        lines.append(s)

    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    out("`gearbox speedmap config1 --case X` at its defaults (2000 points 1-1800 Hz, pinion.y, "
        "r.m.s. tolerance 1e-3, Floquet flags), fresh process, start-up included")
    out("1-minute load average at start %.2f on %d CPUs; OPENBLAS_NUM_THREADS=1"
        % (os.getloadavg()[0], os.cpu_count()))
    with tempfile.TemporaryDirectory() as tmp:
        base = baseline_tree(Path(tmp))
        if base is not None:
            rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "main"],
                                 capture_output=True, text=True).stdout.strip()
            out(f"main branch at {rev}")
        for case in cases:
            wall, m, text = cli(sys.executable, ["--case", case], env=env)
            idx = np.array(m["set_index"], dtype=int)
            sizes = np.array([len(s) for s in m["harmonic_sets"]])[idx]
            est = np.array(m["error_estimate"], dtype=float)
            out(f"case {case:3s} default (converged)  {wall:7.1f} s   orders per speed "
                f"{sizes.min()}-{sizes.max()} (median {int(np.median(sizes))}), largest error "
                f"estimate {est.max():.1e}, unconverged {m['accuracy']['unconverged']}, "
                f"unstable points {sum(1 for v in m['stable'] if v is False)}")
            wall_p, mp, _ = cli(sys.executable, ["--case", case, "--mesh-harmonics", "4",
                                                 "--shaft-harmonics", "4"], env=env)
            out(f"         paper (4,4) + excitation  {wall_p:7.1f} s   {len(mp['harmonic_sets'][0])}"
                f" orders (ratio default / this {wall / wall_p:.2f})")
            if base is not None:
                wall_b, mb, _ = cli(sys.executable, ["--case", case],
                                    env={**env, "PYTHONPATH": str(base)}, cwd=str(base))
                same = np.array_equal(mb["speeds_hz"], mp["speeds_hz"])
                if same:
                    diff = np.max(np.abs(np.array(mb["rms"]["pinion.y"])
                                         - np.array(mp["rms"]["pinion.y"]))
                                  / np.array(mp["rms"]["pinion.y"]))
                    check = f"r.m.s. equal to this code's (4,4) map within {diff:.1e}"
                else:
                    check = "its default speed grid differs, r.m.s. not compared"
                out(f"         main branch default       {wall_b:7.1f} s   "
                    f"{len(mb['harmonic_sets'][0])} orders (ratio default / main "
                    f"{wall / wall_b:.2f}; {check})")
            t_rk = rk45_per_speed(case, 120.0)
            out(f"         RK45 to steady state      {t_rk:7.1f} s at 120 Hz -> 2000 points "
                f"~{2000 * t_rk / 3600:.1f} h (ratio {2000 * t_rk / wall:.0f}x the default map)")
    out("1-minute load average at end %.2f" % os.getloadavg()[0])
    res = Path(__file__).with_name("results")
    res.mkdir(exist_ok=True)
    name = "speed_map.txt" if cases == ["I", "II", "III", "IV"] else \
        "speed_map_" + "_".join(cases) + ".txt"
    res.joinpath(name).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:] or ["I", "II", "III", "IV"])
