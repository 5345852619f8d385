"""Clean-exit checks of Gearbox.fmu in three kinds of host, and valgrind at exit.

    python benchmarks/fmu_exit_checks.py                 # 50 runs per host + valgrind
    python benchmarks/fmu_exit_checks.py --runs 5 --no-valgrind
    python benchmarks/fmu_exit_checks.py --compare-pythonfmu   # also pythonfmu's own binary

Hosts, each run a fresh process that loads the FMU, steps it, frees it and exits normally
(no os._exit):
- ``fmpy``: a plain fmpy script (FMU2Slave, 20 steps), ``python -I``;
- ``libcosim``: the libcosim runner of gearbox.fmi.cosim (its isolated worker), the gearbox FMU
  driven by the signal-source FMU, 100 steps;
- ``c-host``: tests/c_host/fmi2_host.c, compiled here, in an empty environment without
  LD_PRELOAD, 20 steps.
A run passes when it exits 0 with nothing on stderr. valgrind (apt package ``valgrind``) runs
the C host and the fmpy script once each; the dynamic loader's word-wise ``strncmp`` over rpath
strings (a known false positive of glibc's ld.so under valgrind, at load time) is suppressed
by benchmarks/valgrind-ld.supp; every other error counts, and the ones whose stack passes
through the exit path (``exit``, ``__run_exit_handlers``, ``_dl_fini``) are listed apart.

``--compare-pythonfmu`` repeats the fmpy and C-host checks with pythonfmu's prebuilt binary in
place of the native layer (the C host then needs LD_PRELOAD=libpython, as before).
Results are printed and written to benchmarks/results/fmu_exit.txt.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gearbox.fmi.build import build_fmu  # noqa: E402
from gearbox.fmi.cosim import build_signal_source_fmu, run_with_second_master  # noqa: E402

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
       "MKL_NUM_THREADS": "1"}
C_ENV = {"PATH": "/usr/bin:/bin", "OPENBLAS_NUM_THREADS": "1"}
SUPPRESSIONS = Path(__file__).with_name("valgrind-ld.supp")

FMPY_SCRIPT = """
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="g")
s.instantiate(loggingOn=False)
s.setReal([vr["speed"], vr["damping"]], [30.0, 1e-4])
s.setString([vr["case"]], ["I"])
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
for k in range(20):
    s.doStep(k * 1e-4, 1e-4)
force = s.getReal([vr["mesh.force"]])[0]
s.terminate()
s.freeInstance()
print(force)
"""


def unzip(fmu, folder):
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    text = (Path(folder) / "modelDescription.xml").read_text()
    return re.search(r'guid="([^"]+)"', text).group(1)


def with_pythonfmu_binary(fmu, dest):
    """A copy of the FMU whose binary is pythonfmu's prebuilt wrapper (for the comparison)."""
    import pythonfmu
    lib = Path(pythonfmu.__file__).parent / "resources/binaries/linux64/libpythonfmu-export.so"
    out = Path(dest) / "Gearbox.fmu"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for info in src.infolist():
            if not info.filename.startswith("binaries/"):
                z.writestr(info, src.read(info))
        z.write(lib, "binaries/linux64/Gearbox.so")
    return out


def c_host_command(host, folder, guid):
    return [str(host), str(folder), "Gearbox", guid, "20", "1e-4", "r:0=30.0", "s:34=I",
            "r:32=0.0001", "--", "4", "29", "30"]


def repeat(name, command, runs, env):
    bad, wall = [], time.perf_counter()
    for k in range(runs):
        done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300)
        if done.returncode != 0 or done.stderr.strip():
            bad.append((k, done.returncode, done.stderr.strip()[-300:]))
    wall = time.perf_counter() - wall
    return f"{name}: {runs - len(bad)}/{runs} clean exits ({wall / runs:.2f} s per run)" + \
        "".join(f"\n    run {k}: exit {rc} {err!r}" for k, rc, err in bad[:3])


LIBCOSIM_CASE = ([("drive", "speed", "gearbox", "speed"),
                  ("drive", "torque", "gearbox", "pinion.torque")],
                 {("drive", "speed_offset"): 30.0, ("gearbox", "case"): "I",
                  ("gearbox", "damping"): 1e-4},
                 [("gearbox", "mesh.force")], 1e-4, 0.01)


def repeat_libcosim(fmus, runs):
    bad, wall = [], time.perf_counter()
    for k in range(runs):
        try:
            run_with_second_master(fmus, *LIBCOSIM_CASE)
        except Exception as exc:  # noqa: BLE001 - a failed run is counted and shown
            bad.append((k, str(exc)[-300:]))
    wall = time.perf_counter() - wall
    return f"libcosim runner: {runs - len(bad)}/{runs} clean exits ({wall / runs:.2f} s per run)" \
        + "".join(f"\n    run {k}: {err!r}" for k, err in bad[:3])


def valgrind(name, command, env):
    log = tempfile.NamedTemporaryFile(prefix="vg_", suffix=".txt", delete=False).name
    done = subprocess.run(["valgrind", f"--suppressions={SUPPRESSIONS}", f"--log-file={log}",
                           "--error-exitcode=99", *command], capture_output=True, text=True,
                          env=env, timeout=1800)
    text = Path(log).read_text()
    os.unlink(log)
    summary = re.findall(r"ERROR SUMMARY: (\d+) errors from (\d+) contexts \(suppressed: (\d+)",
                         text)[-1]
    blocks = [b for b in re.split(r"==\d+== \n", text)
              if re.search(r"Invalid (read|write)|uninitialised|Conditional jump", b)]
    at_exit = [b for b in blocks if re.search(r"__run_exit_handlers|_dl_fini|\bexit\b", b)]
    line = (f"valgrind {name}: exit {done.returncode}, {summary[0]} errors from {summary[1]} "
            f"contexts ({summary[2]} suppressed: ld.so rpath strncmp at load), "
            f"{len(at_exit)} invalid accesses at exit")
    for b in blocks[:2]:
        line += "\n    " + "\n    ".join(b.strip().splitlines()[:6])
    return line


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--no-valgrind", action="store_true")
    parser.add_argument("--compare-pythonfmu", action="store_true")
    parser.add_argument("--out", default=str(ROOT / "benchmarks/results/fmu_exit.txt"))
    args = parser.parse_args(argv)
    lines = [f"# python benchmarks/fmu_exit_checks.py --runs {args.runs}"
             f"{' --no-valgrind' if args.no_valgrind else ''}"
             f"{' --compare-pythonfmu' if args.compare_pythonfmu else ''}",
             f"# {time.strftime('%Y-%m-%d %H:%M')}, Python {sys.version.split()[0]}, "
             f"load {os.getloadavg()[0]:.1f}"]
    with tempfile.TemporaryDirectory(prefix="gearbox_exit_") as work:
        work = Path(work)
        fmus = {"gearbox": build_fmu(work / "fmu"), "drive": build_signal_source_fmu(work / "fmu")}
        script = work / "plain_fmpy.py"
        script.write_text(FMPY_SCRIPT)
        host = work / "fmi2_host"
        subprocess.run([os.environ.get("CC", "cc"), "-O2", "-o", str(host),
                        str(ROOT / "tests/c_host/fmi2_host.c"), "-I",
                        str(ROOT / "fmu_src/native"), "-ldl"], check=True)
        guid = unzip(fmus["gearbox"], work / "unzipped")
        fmpy_cmd = [sys.executable, "-I", str(script), str(fmus["gearbox"])]
        c_cmd = c_host_command(host, work / "unzipped", guid)
        for line in (repeat("fmpy script", fmpy_cmd, args.runs, ENV),
                     repeat_libcosim(fmus, args.runs),
                     repeat("C host (no LD_PRELOAD, empty environment)", c_cmd, args.runs,
                            C_ENV)):
            print(line, flush=True)
            lines.append(line)
        if not args.no_valgrind:
            if shutil.which("valgrind") is None:
                lines.append("valgrind: not installed (apt-get install valgrind)")
            else:
                for name, cmd, env in (("C host", c_cmd, C_ENV),
                                       ("fmpy script", fmpy_cmd,
                                        {**ENV, "PYTHONMALLOC": "malloc"})):
                    line = valgrind(name, cmd, env)
                    print(line, flush=True)
                    lines.append(line)
        if args.compare_pythonfmu:
            old = with_pythonfmu_binary(fmus["gearbox"], work)
            unzip(old, work / "old")
            libpython = Path(sysconfig.get_config_var("LIBDIR")) / \
                sysconfig.get_config_var("INSTSONAME")
            old_c = c_host_command(host, work / "old", guid)
            old_env = {**C_ENV, "LD_PRELOAD": str(libpython)}
            old_fmpy = [sys.executable, "-I", str(script), str(old)]
            for line in (repeat("pythonfmu binary, fmpy script", old_fmpy, args.runs, ENV),
                         repeat("pythonfmu binary, C host with LD_PRELOAD", old_c, args.runs,
                                old_env)):
                print(line, flush=True)
                lines.append(line)
            if not args.no_valgrind and shutil.which("valgrind"):
                for name, cmd, env in (("pythonfmu binary, C host", old_c, old_env),
                                       ("pythonfmu binary, fmpy script", old_fmpy,
                                        {**ENV, "PYTHONMALLOC": "malloc"})):
                    line = valgrind(name, cmd, env)
                    print(line, flush=True)
                    lines.append(line)
    Path(args.out).write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
