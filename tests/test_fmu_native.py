"""The FMU's native layer (fmu_src/native) in any host: a plain C host and the bad-call matrix.

- A C host (tests/c_host/fmi2_host.c, compiled here with the system compiler) dlopens
  ``binaries/linux64/Gearbox.so`` in a process with no Python, an empty environment and no
  LD_PRELOAD: it runs, its outputs equal fmpy's bit for bit (the same calls and time
  arithmetic), two instances with different parameters stepped alternately equal separate
  runs, 100 instantiate/free cycles keep the memory bounded, the native step gives the rows of
  every call through Python bit for bit; when libpython or numpy cannot be
  found, fmi2Instantiate returns NULL with a message that names what is missing and the fix.
- The bad-call matrix (tests/fmu_bad_calls.py, each case in its own process so that a crash
  counts): every case exits 0, prints no traceback, returns the status FMI 2.0 prescribes for
  each call and logs a message naming the cause.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from gearbox.fmi.build import build_fmu

pytestmark = pytest.mark.fmu
HERE = Path(__file__).resolve().parent
NATIVE = HERE.parent / "fmu_src" / "native"
OUTPUT_NAMES = ["theta", "mesh.dte", "mesh.force", "pinion.y", "gear.theta_z_dot", "pinion.x_dot"]


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return build_fmu(tmp_path_factory.mktemp("native_fmu"))


@pytest.fixture(scope="module")
def unzipped(fmu, tmp_path_factory):
    folder = tmp_path_factory.mktemp("unzipped")
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    from fmpy import read_model_description
    md = read_model_description(str(fmu))
    return folder, md


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    compiler = shutil.which(os.environ.get("CC", "cc"))
    if compiler is None:
        pytest.fail("no C compiler (cc): the FMU build needs one too")
    exe = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    subprocess.run([compiler, "-O2", "-o", str(exe), str(HERE / "c_host" / "fmi2_host.c"),
                    "-I", str(NATIVE), "-ldl"], check=True, capture_output=True, timeout=120)
    return exe


def _vrs(md):
    return {v.name: v.valueReference for v in md.modelVariables}


def run_c_host(host, unzipped, sets, n_steps=50, h=1e-4, options=(), env=None):
    folder, md = unzipped
    vr = _vrs(md)
    args = [str(host), *options, str(folder), md.coSimulation.modelIdentifier, md.guid,
            str(n_steps), repr(h), *sets, "--", *[str(vr[n]) for n in OUTPUT_NAMES]]
    # an empty environment: no PYTHONPATH, PYTHONHOME, VIRTUAL_ENV or LD_PRELOAD
    base = {"PATH": "/usr/bin:/bin", "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run(args, capture_output=True, text=True, timeout=300,
                          env={**base, **(env or {})})
    return done


def parse_rows(stdout):
    return [[float.fromhex(x) for x in line[2:].split()]
            for line in stdout.splitlines() if line.startswith("t=")]


FMPY_REFERENCE = """
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, n, h, names, values = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), \\
    json.loads(sys.argv[4]), json.loads(sys.argv[5])
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
kind = {v.name: v.type for v in md.modelVariables}
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="ref")
s.instantiate(loggingOn=True)
for k, v in values.items():
    getattr(s, "set" + kind[k])([vr[k]], [v])
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
rows = []
for step in range(n + 1):
    if step:
        s.doStep((step - 1) * h, h)
    rows.append([(step * h).hex()] + [x.hex() for x in s.getReal([vr[x] for x in names])])
s.terminate()
s.freeInstance()
print("ROWS " + json.dumps(rows))
"""


def fmpy_rows(fmu, values, n_steps=50, h=1e-4):
    done = subprocess.run([sys.executable, "-I", "-c", FMPY_REFERENCE, str(fmu), str(n_steps),
                           repr(h), json.dumps(OUTPUT_NAMES), json.dumps(values)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    rows = json.loads(next(x for x in done.stdout.splitlines() if x.startswith("ROWS "))[5:])
    return [[float.fromhex(x) for x in row] for row in rows]


def c_sets(md, values):
    kinds = {v.name: v.type for v in md.modelVariables}
    vr = _vrs(md)
    code = {"Real": "r", "Integer": "i", "String": "s"}
    return [f"{code[kinds[k]]}:{vr[k]}={v if not isinstance(v, float) else repr(v)}"
            for k, v in values.items()]


CASE = {"speed": 30.0, "case": "I", "damping": 1e-4, "pinion.torque": 0.05}


def test_c_host_without_python_matches_fmpy_bit_for_bit(fmu, unzipped, host):
    done = run_c_host(host, unzipped, c_sets(unzipped[1], CASE))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert done.stderr == ""
    assert "DONE failures=0" in done.stdout
    assert "UNLOADED yes" in done.stdout          # dlclose really unloaded the binary
    rows = parse_rows(done.stdout)
    reference = fmpy_rows(fmu, CASE)
    assert len(rows) == len(reference) == 51
    assert rows == reference                      # bit for bit, every output, every step
    assert any(abs(r[3]) > 0 for r in rows[1:])   # the mesh force moved


def test_c_host_native_step_equals_every_call_through_python(unzipped, host):
    """In a process without Python of its own the native step (the default) gives the rows of
    GEARBOX_FMU_NATIVE_STEP=0, bit for bit, and reports at fmi2Terminate that it took most."""
    sets = c_sets(unzipped[1], {**CASE, "case": "IV"})
    rows = {}
    for native in ("0", "1"):
        done = run_c_host(host, unzipped, sets, n_steps=300,
                          env={"GEARBOX_FMU_NATIVE_STEP": native})
        assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
        rows[native] = parse_rows(done.stdout)
        count = next(x for x in done.stdout.splitlines() if "taken by the native step" in x)
        taken, total = int(count.split()[3]), int(count.split()[5])
        # Python takes the first step and the first of each new interval (the last bits of
        # t1 - t0 and of t1 change as t passes powers of two): 19 of 300 here
        assert total == 300 and (taken == 0 if native == "0" else taken >= 270), count
    assert len(rows["1"]) == 301 and rows["1"] == rows["0"]


def test_c_host_two_instances_alternately_equal_separate_runs(unzipped, host):
    sets = c_sets(unzipped[1], {**CASE, "speed": "30.0,45.0", "damping": "1e-4,3e-4"})
    both = run_c_host(host, unzipped, sets, n_steps=20, options=["--instances", "2"])
    alone = run_c_host(host, unzipped, c_sets(unzipped[1], {**CASE, "speed": 45.0,
                                                             "damping": 3e-4}), n_steps=20)
    assert both.returncode == alone.returncode == 0, both.stdout[-2000:] + alone.stdout[-2000:]
    assert parse_rows(both.stdout) == parse_rows(alone.stdout)   # the last instance printed


def test_c_host_100_instantiate_free_cycles_bounded_memory(unzipped, host):
    done = run_c_host(host, unzipped, c_sets(unzipped[1], CASE), n_steps=3,
                      options=["--cycles", "100"])
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    line = next(x for x in done.stdout.splitlines() if x.startswith("RSS "))
    first, last = (int(x.split("=")[1]) for x in line.split()[1:3])
    assert last - first < 16_000, line           # kB of peak RSS after cycle 1 and cycle 100


def test_missing_libpython_is_a_null_instance_with_the_fix(unzipped, host):
    done = run_c_host(host, unzipped, [], n_steps=1,
                      env={"GEARBOX_FMU_LIBPYTHON": "/no/such/libpython3.so"})
    assert done.returncode == 4 and "INSTANTIATE returned NULL" in done.stdout
    assert "cannot load the Python" in done.stdout and "/no/such/libpython3.so" in done.stdout
    assert "GEARBOX_FMU_LIBPYTHON" in done.stdout
    assert "Traceback" not in done.stdout + done.stderr


def test_missing_numpy_is_a_null_instance_naming_the_module(unzipped, host):
    import sysconfig
    stdlib = sysconfig.get_paths()["stdlib"]
    done = run_c_host(host, unzipped, [], n_steps=1,
                      env={"GEARBOX_FMU_PYTHONPATH": f"{stdlib}:{stdlib}/lib-dynload"})
    assert done.returncode == 4 and "INSTANTIATE returned NULL" in done.stdout
    assert "cannot import 'numpy'" in done.stdout
    assert "GEARBOX_FMU_PYTHONPATH" in done.stdout and "sys.path" in done.stdout
    assert "Traceback" not in done.stdout + done.stderr


# -- the bad-call matrix -----------------------------------------------------------------------
OK, DISCARD, ERROR = 0, 2, 3
#: case -> (statuses of its calls, words its log must contain, facts that must hold)
MATRIX = {
    "nan_input": ([ERROR, OK], ["mesh.ste = nan", "finite"], {}),
    "inf_input": ([ERROR, OK], ["pinion.torque = -inf", "finite"], {}),
    "huge_speed": ([ERROR, OK], ["speed = 1e+300", "step budget"], {}),
    "huge_torque": ([OK, DISCARD], ["solver failed", "diverged"], {}),
    "speed_beyond_budget_at_init": ([ERROR], ["speed: must be at most"], {}),
    "h_zero": ([ERROR, OK], ["communicationStepSize must be", "got 0.0"], {}),
    "h_negative": ([ERROR, OK], ["communicationStepSize must be", "got -0.0001"], {}),
    "h_nan": ([ERROR, OK], ["communicationStepSize must be", "got nan"], {}),
    "h_huge": ([DISCARD, DISCARD, OK], ["needs 1e+304 sub-steps", "budget"], {}),
    "mismatched_point": ([OK, ERROR, ERROR, OK], ["currentCommunicationPoint 0.0005 s"], {}),
    "unknown_vr": ([ERROR, ERROR, ERROR, OK], ["value reference 99999 is unknown"], {}),
    "wrong_type": ([ERROR] * 4 + [OK], ["(case) is a String variable, not Real"], {}),
    "set_output": ([ERROR, ERROR, OK], ["mesh.force is an output"], {}),
    "fixed_parameter_after_init": ([ERROR, ERROR, OK], ["damping is a fixed parameter"], {}),
    "step_before_init": ([ERROR, ERROR, ERROR, OK, ERROR, OK],
                         ["fmi2DoStep: not allowed in the instantiated state"], {}),
    "step_after_terminate": ([OK, OK, ERROR, ERROR, ERROR, OK],
                             ["fmi2DoStep: not allowed in the terminated state"], {}),
    "bad_parameters": ([ERROR, ERROR], ["parameter model", "'LTX'", "parameter max_step"], {}),
    "missing_description": ([ERROR, ERROR], ["/no/such/description.toml", "no such file"], {}),
    "malformed_description": ([ERROR], ["broken.toml", "not valid TOML"], {}),
    "unwritable_log_path": ([ERROR, ERROR], ["cannot create log", "/proc/no/such/dir"], {}),
    "reset_and_reuse": ([OK] * 5, [], {"same_as_fresh": True, "same_after_terminate": True}),
    "corrupted_states": ([ERROR] * 7 + [OK, OK],
                         ["checksum mismatch", "truncated", "wrong magic", "version 2"],
                         {"continues_bit_identically": True, "into_second_instance": True}),
    "two_instances_alternately": ([OK], [], {"a_independent": True, "b_independent": True}),
    "instantiate_free_cycles": ([OK], [], {}),
    "wrong_guid_and_type": ([ERROR, ERROR], ["does not match", "co-simulation only"], {}),
    "bad_resource_location": ([ERROR] * 3, ["gearbox_fmi2.cfg", "cannot read the resource "
                                             "location http://example.org"], {}),
    "uri_forms_and_non_ascii_path": ([OK] * 5, [], {}),
}


@pytest.fixture(scope="module")
def matrix(fmu):
    script = HERE / "fmu_bad_calls.py"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}

    def one(case):
        done = subprocess.run([sys.executable, "-I", str(script), str(fmu), case],
                              capture_output=True, text=True, timeout=300, env=env)
        return case, done

    with ThreadPoolExecutor(2) as pool:   # two cores
        return dict(pool.map(one, MATRIX))


@pytest.mark.parametrize("case", list(MATRIX))
def test_bad_call_matrix(matrix, case):
    done = matrix[case]
    statuses, words, facts = MATRIX[case]
    assert done.returncode == 0, (done.returncode, done.stdout[-2000:], done.stderr[-2000:])
    assert "Traceback" not in done.stderr + done.stdout
    result = json.loads(next(x for x in done.stdout.splitlines() if x.startswith("RESULT "))[7:])
    assert result["statuses"] == statuses
    log = done.stdout + done.stderr
    for word in words:
        assert word in log, (word, log[-2000:])
    # every refused call logged a message (fmpy prints the FMU's log as "[ERROR] ...")
    refused = sum(1 for s in result["statuses"] if s >= DISCARD)
    logged = sum(1 for x in log.splitlines() if x.startswith(("[ERROR]", "[DISCARD]"))
                 or "fmi2Instantiate:" in x)
    assert logged >= refused, log[-2000:]
    for key, value in facts.items():
        assert result["facts"][key] == value, key
    if case == "instantiate_free_cycles":
        assert result["facts"]["rss_growth_kb_20_to_100"] < 16_000
