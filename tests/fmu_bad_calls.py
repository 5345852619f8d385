"""One case of the FMU's bad-call matrix, run in its own process by tests/test_fmu_native.py.

    python -I tests/fmu_bad_calls.py Gearbox.fmu CASE

Drives the FMU through fmpy's FMU2Slave and prints ``RESULT {json}``: the FMI status of every
call of the case (0 ok, 2 discard, 3 error; fmpy raises on > 1, the exception carries it) and
facts the test checks. The FMU's log lines are printed by fmpy's logger as ``[ERROR] ...``.
Each case is a function below; the expected statuses are in the test.
"""
import json
import math
import os
import resource
import shutil
import sys
import tempfile

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

PATH = sys.argv[1]
MD = read_model_description(PATH)
VR = {v.name: v.valueReference for v in MD.modelVariables}
KIND = {v.name: v.type for v in MD.modelVariables}
FOLDER = extract(PATH)
OUTPUTS = [VR[n] for n in ("theta", "mesh.dte", "mesh.force", "pinion.y", "gear.theta_z_dot")]
CASE_I = {"speed": 30.0, "case": "I", "damping": 1e-4}
H = 1e-4
statuses, facts = [], {}


def status(call, *args, **kwargs):
    """Run one FMI call; record and return its status."""
    try:
        call(*args, **kwargs)
        code = 0
    except FMICallException as exc:
        code = exc.status
    statuses.append(code)
    return code


def slave(name="g", folder=FOLDER):
    s = FMU2Slave(guid=MD.guid, unzipDirectory=folder,
                  modelIdentifier=MD.coSimulation.modelIdentifier, instanceName=name)
    s.instantiate(loggingOn=True)
    return s


def put(s, **values):
    for k, v in values.items():
        getattr(s, "set" + KIND[k])([VR[k]], [v])


def ready(name="g", **values):
    s = slave(name)
    put(s, **{**CASE_I, **values})
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s


def run(s, t0, n):
    out = []
    for k in range(n):
        s.doStep(t0 + k * H, H)
        out.append(s.getReal(OUTPUTS))
    return out


# -- inputs -----------------------------------------------------------------------------------
def nan_input():
    s = ready()
    status(put, s, **{"mesh.ste": math.nan})
    status(s.doStep, 0.0, H)           # nothing was set: the step runs


def inf_input():
    s = ready()
    status(put, s, **{"pinion.torque": -math.inf})
    status(s.doStep, 0.0, H)


def huge_speed():
    s = ready()
    status(put, s, speed=1e300)
    status(s.doStep, 0.0, H)


def huge_torque():
    s = ready()
    status(put, s, **{"pinion.torque": 1e300})
    status(s.doStep, 0.0, H)           # the solution leaves the linear model: discarded


def speed_beyond_budget_at_init():
    s = slave()
    put(s, **{**CASE_I, "speed": 1e300})
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    status(s.exitInitializationMode)


# -- step sizes and communication points ------------------------------------------------------
def h_zero():
    s = ready()
    status(s.doStep, 0.0, 0.0)
    status(s.doStep, 0.0, H)


def h_negative():
    s = ready()
    status(s.doStep, 0.0, -H)
    status(s.doStep, 0.0, H)


def h_nan():
    s = ready()
    status(s.doStep, 0.0, math.nan)
    status(s.doStep, 0.0, H)


def h_huge():
    s = ready()
    status(s.doStep, 0.0, 1e300)        # sub-step budget: refused at once, nothing changed
    status(s.doStep, 0.0, 10.001)       # just over 1e5 x max_step: beyond the budget
    status(s.doStep, 0.0, H)


def mismatched_point():
    s = ready()
    status(s.doStep, 0.0, H)
    status(s.doStep, 5 * H, H)          # the FMU is at H
    status(s.doStep, math.nan, H)
    status(s.doStep, H, H)


# -- value references -------------------------------------------------------------------------
def unknown_vr():
    s = ready()
    status(s.getReal, [99999])
    status(s.setReal, [99999], [1.0])
    status(s.getString, [99999])
    status(s.getReal, OUTPUTS)


def wrong_type():
    s = ready()
    status(s.getReal, [VR["case"]])            # a String
    status(s.getInteger, [VR["speed"]])        # a Real
    status(s.setString, [VR["damping"]], ["x"])
    status(s.setReal, [VR["n_mesh_harmonics"]], [3.0])
    status(s.getReal, OUTPUTS)


def set_output():
    s = ready()
    status(s.setReal, [VR["mesh.force"]], [1.0])
    status(s.setReal, [VR["theta"]], [0.0])
    status(s.doStep, 0.0, H)


# -- states of the FMI state machine ----------------------------------------------------------
def fixed_parameter_after_init():
    s = ready()
    status(put, s, damping=0.3)
    status(put, s, method="rk45")
    status(s.doStep, 0.0, H)


def step_before_init():
    s = slave()
    status(s.doStep, 0.0, H)
    status(s.getReal, OUTPUTS)          # no values before initialization mode
    put(s, **CASE_I)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    status(s.doStep, 0.0, H)            # in initialization mode
    status(s.exitInitializationMode)
    status(s.exitInitializationMode)    # twice
    status(s.doStep, 0.0, H)


def step_after_terminate():
    s = ready()
    status(s.doStep, 0.0, H)
    status(s.terminate)
    status(s.doStep, H, H)
    status(s.setReal, [VR["speed"]], [20.0])
    status(s.terminate)
    status(s.getReal, OUTPUTS)          # values stay readable


def bad_parameters():
    s = slave()
    put(s, **{**CASE_I, "model": "LTX", "max_step": -1.0})
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    status(s.exitInitializationMode)
    status(s.doStep, 0.0, H)


def missing_description():
    s = slave()
    put(s, **{**CASE_I, "description": "/no/such/description.toml"})
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    status(s.exitInitializationMode)
    status(s.doStep, 0.0, H)


def malformed_description():
    path = os.path.join(tempfile.mkdtemp(), "broken.toml")
    with open(path, "w") as f:
        f.write("[gears\nthis is not TOML")
    s = slave()
    put(s, **{**CASE_I, "description": path})
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    status(s.exitInitializationMode)


def unwritable_log_path():
    s = slave()
    put(s, **{**CASE_I, "log_path": "/proc/no/such/dir/run.mcap"})
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    status(s.exitInitializationMode)
    status(s.doStep, 0.0, H)


def reset_and_reuse():
    fresh = run(ready("fresh"), 0.0, 10)
    s = ready()
    run(s, 0.0, 25)
    status(s.reset)
    put(s, **CASE_I)
    status(s.setupExperiment, None, 0.0)
    status(s.enterInitializationMode)
    status(s.exitInitializationMode)
    facts["same_as_fresh"] = run(s, 0.0, 10) == fresh
    s.terminate()
    status(s.reset)                    # from the terminated state too
    put(s, **CASE_I)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    facts["same_after_terminate"] = run(s, 0.0, 10) == fresh


# -- FMU states ---------------------------------------------------------------------------------
def corrupted_states():
    s = ready()
    run(s, 0.0, 10)
    state = s.getFMUstate()
    data = bytes(s.serializeFMUstate(state))
    expected = run(s, 10 * H, 10)
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0x01
    version = bytearray(data)
    version[19] += 1                              # the format version after the magic
    for bad in (bytes(flipped), data[:-1], data[: len(data) // 3], b"", os.urandom(len(data)),
                bytes(version), data + b"\x00"):
        status(s.deSerializeFMUstate, bad)
    restored = s.deSerializeFMUstate(data)
    status(s.setFMUstate, restored)
    facts["continues_bit_identically"] = run(s, 10 * H, 10) == expected
    other = ready("other")
    facts["into_second_instance"] = (status(other.setFMUstate, other.deSerializeFMUstate(data))
                                     == 0 and run(other, 10 * H, 10) == expected)


def two_instances_alternately():
    a_alone = run(ready("a0", speed=30.0, damping=1e-4), 0.0, 20)
    b_alone = run(ready("b0", speed=45.0, damping=3e-4), 0.0, 20)
    a, b = ready("a", speed=30.0, damping=1e-4), ready("b", speed=45.0, damping=3e-4)
    a_out, b_out = [], []
    for k in range(20):
        a_out += run(a, k * H, 1)
        b_out += run(b, k * H, 1)
    facts["a_independent"] = a_out == a_alone
    facts["b_independent"] = b_out == b_alone
    statuses.append(0)


def _rss_kb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() // 1024


def instantiate_free_cycles():
    rss = []
    for k in range(100):
        s = ready(f"cycle{k}")
        run(s, 0.0, 3)
        s.terminate()
        s.freeInstance()
        if k in (19, 99):
            rss.append(_rss_kb())
    facts["rss_growth_kb_20_to_100"] = rss[1] - rss[0]
    statuses.append(0)


def wrong_guid_and_type():
    s = FMU2Slave(guid="{not-this-fmu}", unzipDirectory=FOLDER,
                  modelIdentifier=MD.coSimulation.modelIdentifier, instanceName="g")
    try:
        s.instantiate(loggingOn=True)
        statuses.append(0)
    except Exception:  # fmpy raises when fmi2Instantiate returns NULL
        statuses.append(3)
    s = FMU2Slave(guid=MD.guid, unzipDirectory=FOLDER,
                  modelIdentifier=MD.coSimulation.modelIdentifier, instanceName="g")
    component = s.fmi2Instantiate(b"g", 0, MD.guid.encode(), b"file:///", None, 0, 1)
    statuses.append(3 if not component else 0)   # model exchange is not implemented


def bad_resource_location():
    s = FMU2Slave(guid=MD.guid, unzipDirectory=FOLDER,
                  modelIdentifier=MD.coSimulation.modelIdentifier, instanceName="g")
    for uri in (b"file:///tmp", b"http://example.org/resources", b"file://otherhost/tmp"):
        component = s.fmi2Instantiate(b"g", 1, MD.guid.encode(), uri, None, 0, 1)
        statuses.append(3 if not component else 0)


def uri_forms_and_non_ascii_path():
    folder = os.path.join(tempfile.mkdtemp(), "Zahnrad-Getriebe \u00e9\u00df")
    shutil.copytree(FOLDER, folder)
    s = slave("g", folder)
    put(s, **CASE_I)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    status(s.exitInitializationMode)
    status(s.doStep, 0.0, H)
    s2 = FMU2Slave(guid=MD.guid, unzipDirectory=folder,
                   modelIdentifier=MD.coSimulation.modelIdentifier, instanceName="g2")
    import ctypes.util
    from ctypes import byref, cdll

    from fmpy.fmi1 import printLogMessage
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    libc = cdll.LoadLibrary(ctypes.util.find_library("c"))
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(printLogMessage)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(libc.calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(libc.free)
    for uri in ("file:" + folder + "/resources", "file://localhost" + folder + "/resources/",
                folder + "/resources"):
        c = s2.fmi2Instantiate(b"g2", 1, MD.guid.encode(), uri.encode(), byref(cb), 0, 1)
        statuses.append(0 if c else 3)
        if c:
            s2.fmi2FreeInstance(c)


CASES = {name: f for name, f in globals().items() if callable(f) and f.__module__ == "__main__"
         and not name.startswith("_") and name not in ("status", "slave", "put", "ready", "run")}

if __name__ == "__main__":
    CASES[sys.argv[2]]()
    print("RESULT " + json.dumps({"statuses": statuses, "facts": facts}), flush=True)
