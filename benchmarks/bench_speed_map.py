"""The CLI's default LTV speed map of configuration 1, timed as a user runs it.

`gearbox speedmap config1 --case X --json OUT` with every other option at its default (2000 points
1-1800 Hz, pinion.y, harmonic sets chosen per speed for an r.m.s. waveform error <= 1e-3,
Floquet flags), as a fresh process: start-up, imports and model build included. In the same run:

- the ``main`` branch (exported to a temporary folder with ``git archive`` and run the same
  way, at its own defaults), when the repository has that branch, and the largest differences
  of its map from this code's default map: r.m.s., stable flags, bisected unstable intervals
  (compared when both defaults choose the same sets on the same grid);
- the paper's fixed (4, 4) set with this code (``--mesh-harmonics 4 --shaft-harmonics 4``);
- RK45 run from rest to steady state (14 / (zeta_1 omega_1) plus one mesh cycle) at one speed,
  times 2000 for a map (the time-domain alternative).

The CLI runs (this code's default, (4, 4), main's default) are each timed ``REPEATS`` times,
alternating, and the median is printed (one run each when one takes more than 10 s): a
one-second run on the shared machine varies by 10-20 % from one run to the next. Each run's
CPU time (user + system of the child process) is printed beside its wall time: on the shared
machine the wall time of a minute-long run (cases III, IV) depends on the other work running,
the CPU time much less. The header says whether Python's bytecode cache is off
(PYTHONDONTWRITEBYTECODE): then every module is compiled at each start-up.

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_speed_map.py [CASE ...]
(e.g. ``III IV``: results in benchmarks/results/speed_map_III_IV.txt; about 8 minutes, most of
it main's maps)
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REPEATS = 3


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def cli(python, args, env=None, cwd=None):
    """Wall time [s], CPU time [s] and the JSON map of one `gearbox speedmap` run in a fresh
    process."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "map.json"
        c0, t0 = _child_cpu(), time.perf_counter()
        done = subprocess.run([python, "-m", "gearbox.cli.main", "speedmap", "config1",
                               *args, "--json", str(out)], capture_output=True, text=True,
                              env=env, cwd=cwd)
        wall, cpu = time.perf_counter() - t0, _child_cpu() - c0
        if done.returncode != 0:
            raise RuntimeError(done.stderr)
        return wall, cpu, json.loads(out.read_text())["maps"]["LTV"], done.stdout.strip()


def median_cli(python, runs):
    """Each (args, env, cwd) of ``runs`` timed REPEATS times, alternating (once when a run
    takes more than 10 s): [(median wall [s], median CPU [s], map, stdout)] in the order
    given."""
    walls = [[] for _ in runs]
    cpus = [[] for _ in runs]
    last = [None] * len(runs)
    for k in range(REPEATS):
        if k and max(max(w) for w in walls) > 10.0:
            break
        for i, (args, env, cwd) in enumerate(runs):
            wall, cpu, m, text = cli(python, args, env=env, cwd=cwd)
            walls[i].append(wall)
            cpus[i].append(cpu)
            last[i] = (m, text)
    return [(float(np.median(w)), float(np.median(c)), m, text)
            for w, c, (m, text) in zip(walls, cpus, last)]


def differences(a, b) -> str:
    """Largest differences of map b from map a: r.m.s. (relative), flags, interval ends."""
    ra, rb = np.array(a["rms"]["pinion.y"]), np.array(b["rms"]["pinion.y"])
    rel = float(np.max(np.abs(ra - rb) / np.abs(ra)))
    flags = sum(x != y for x, y in zip(a["stable"], b["stable"]))
    ia, ib = np.array(a["unstable_intervals"]), np.array(b["unstable_intervals"])
    ends = (f"interval ends within {np.max(np.abs(ia - ib)) if ia.size else 0.0:.1e} Hz"
            if ia.shape == ib.shape else f"{len(ia)} against {len(ib)} unstable intervals")
    return f"r.m.s. within {rel:.1e} (relative), {flags} flags differ, {ends}"


#: the revision measured as the baseline ("main" unless $GEARBOX_BENCH_BASELINE names another)
BASELINE = os.environ.get("GEARBOX_BENCH_BASELINE", "main")


def baseline_tree(tmp: Path):
    """The baseline revision's gearbox package in tmp, or None."""
    ok = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "-q", BASELINE],
                        capture_output=True).returncode == 0
    if not ok:
        return None
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", BASELINE, "gearbox", "fmu_src"],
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
    out("1-minute load average at start %.2f on %d CPUs; OPENBLAS_NUM_THREADS=1; bytecode "
        "cache %s; median of %d runs" % (os.getloadavg()[0], os.cpu_count(),
                                         "off (PYTHONDONTWRITEBYTECODE)"
                                         if os.environ.get("PYTHONDONTWRITEBYTECODE") else "on",
                                         REPEATS))
    with tempfile.TemporaryDirectory() as tmp:
        base = baseline_tree(Path(tmp))
        if base is not None:
            rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", BASELINE],
                                 capture_output=True, text=True).stdout.strip()
            out(f"baseline ({BASELINE}) at {rev}")
        for case in cases:
            runs = [(["--case", case], env, None),
                    (["--case", case, "--mesh-harmonics", "4", "--shaft-harmonics", "4"], env,
                     None)]
            if base is not None:
                runs.append((["--case", case], {**env, "PYTHONPATH": str(base)}, str(base)))
            got = median_cli(sys.executable, runs)
            (wall, cpu, m, text), (wall_p, cpu_p, mp, _) = got[0], got[1]
            idx = np.array(m["set_index"], dtype=int)
            sizes = np.array([len(s) for s in m["harmonic_sets"]])[idx]
            est = np.array(m["error_estimate"], dtype=float)
            out(f"case {case:3s} default (converged)  {wall:7.2f} s (CPU {cpu:6.2f} s)   "
                f"orders per speed {sizes.min()}-{sizes.max()} (median {int(np.median(sizes))}), "
                f"largest error estimate {est.max():.1e}, unconverged "
                f"{m['accuracy']['unconverged']}, unstable points "
                f"{sum(1 for v in m['stable'] if v is False)}")
            out(f"         paper (4,4) + excitation  {wall_p:7.2f} s (CPU {cpu_p:6.2f} s)   "
                f"{len(mp['harmonic_sets'][0])} orders (ratio default / this {wall / wall_p:.2f})")
            if base is not None:
                wall_b, cpu_b, mb, _ = got[2]
                same = (np.array_equal(mb["speeds_hz"], m["speeds_hz"])
                        and mb["harmonic_sets"] == m["harmonic_sets"]
                        and mb["set_index"] == m["set_index"])
                check = (differences(mb, m) if same else
                         "its default grid or sets differ, maps not compared")
                out(f"         main branch default       {wall_b:7.2f} s (CPU {cpu_b:6.2f} s)   "
                    f"{min(map(len, mb['harmonic_sets']))}-{max(map(len, mb['harmonic_sets']))} "
                    f"orders "
                    f"(ratio default / main {wall / wall_b:.2f}, CPU {cpu / cpu_b:.2f}; this "
                    f"code's map against main's: {check})")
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
