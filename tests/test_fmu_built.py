"""Tier 2 of the FMU tests: the built Gearbox.fmu under fmpy and under libcosim.

The FMU is built once per session (``build_fmu``) into a temporary folder. Nothing here loads
it into the test process: fmpy runs in a child process (a crash fails one test, and the FMU
imports the ``gearbox`` copy it ships instead of the test process's), and the co-simulation
runners of :mod:`gearbox.fmi.cosim` isolate themselves the same way.

- the FMU passes ``fmpy validate`` and declares the capabilities it implements;
- cross-master: coupled to the signal-source FMU (run-up ramp on ``speed``, sine on
  ``pinion.torque``) it gives bit-identical outputs under libcosim and under the fmpy runner;
- through fmpy's ``FMU2Slave``: getFMUstate/setFMUstate and serialize/deserialize give
  bit-identical continuations, reset gives a fresh run, two instances are independent, errors
  come back with the status FMI 2.0 prescribes and the cause in the FMU's log, and the
  instance stays usable.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from gearbox.fmi.build import build_fmu
from gearbox.fmi.cosim import build_signal_source_fmu, run_with_fmpy, run_with_second_master
from gearbox.fmi.variables import output_names

pytestmark = pytest.mark.fmu


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmu")
    return {"gearbox": build_fmu(folder), "drive": build_signal_source_fmu(folder)}


def test_validates_and_declares_its_capabilities(fmus):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fmus["gearbox"])) == []
    description = read_model_description(str(fmus["gearbox"]))
    cs = description.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert not cs.needsExecutionTool and cs.canHandleVariableCommunicationStepSize
    outputs = [v.name for v in description.modelVariables if v.causality == "output"]
    assert outputs == output_names(("pinion", "gear"), ("mesh",))
    assert len(description.initialUnknowns) == len(outputs)


def test_model_description_declares_the_si_units(fmus):
    from fmpy import read_model_description
    description = read_model_description(str(fmus["gearbox"]))
    units = {v.name: v.unit for v in description.modelVariables}
    assert {units["pinion.x"], units["pinion.theta_z"], units["mesh.force"],
            units["pinion.y_dot"], units["speed"]} == {"m", "rad", "N", "m/s", "Hz"}
    declared = {u.name for u in description.unitDefinitions}
    assert {u for u in units.values() if u} <= declared


def test_an_fmpy_run_logs_the_fmu_guid(fmus, tmp_path):
    from fmpy import read_model_description

    from gearbox.io.run_read import load_run
    log = tmp_path / "guid.mcap"
    run_with_fmpy({"gearbox": fmus["gearbox"]}, [], {("gearbox", "speed"): 30.0,
                                                    ("gearbox", "log_path"): str(log)},
                  [("gearbox", "theta")], 1e-4, 1e-3)
    guid = read_model_description(str(fmus["gearbox"])).guid
    assert guid and load_run(log).run_metadata["fmu.guid"] == guid


@pytest.mark.parametrize("compiler", ["cc", "missing"])
def test_an_fmpy_run_uses_the_stepper_kernel_or_falls_back_and_replays(fmus, tmp_path,
                                                                       monkeypatch, compiler):
    """The FMU's stepper (kernel = "auto") runs the compiled kernel, built into the cache the
    host's user has; with no compiler it falls back to numpy. Either way the log names the
    kernel and replays bit for bit."""
    from gearbox.io.replay import replay
    from gearbox.io.run_read import load_run
    monkeypatch.delenv("GEARBOX_KERNEL", raising=False)
    monkeypatch.setenv("GEARBOX_KERNEL_CACHE", str(tmp_path / "cache"))
    if compiler == "missing":
        monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    log = tmp_path / "kernel.mcap"
    run_with_fmpy({"gearbox": fmus["gearbox"]}, [], {("gearbox", "speed"): 30.0,
                                                    ("gearbox", "log_path"): str(log)},
                  [("gearbox", "theta")], 1e-4, 2e-2)
    expected = "c" if compiler == "cc" else "numpy"
    assert load_run(log).solver["options"]["kernel"] == expected
    assert bool(list((tmp_path / "cache").glob("stepper_kernel-*.so"))) == (compiler == "cc")
    report = replay(log)
    assert report.bit_identical and report.points == 201, report


RUN_UP = {("drive", "speed_waveform"): 1, ("drive", "speed_offset"): 20.0,
          ("drive", "speed_amplitude"): 20.0, ("drive", "speed_duration"): 0.1,
          ("drive", "torque_waveform"): 3, ("drive", "torque_amplitude"): 0.05,
          ("drive", "torque_frequency"): 200.0,
          ("gearbox", "case"): "I", ("gearbox", "damping"): 1e-4}
CONNECTIONS = [("drive", "speed", "gearbox", "speed"),
               ("drive", "torque", "gearbox", "pinion.torque")]
RECORDED = [("drive", "speed"), ("gearbox", "theta"), ("gearbox", "mesh.dte"),
            ("gearbox", "mesh.force"), ("gearbox", "pinion.y"), ("gearbox", "gear.theta_z_dot")]


def test_libcosim_and_fmpy_give_the_same_outputs(fmus):
    by_fmpy = run_with_fmpy(fmus, CONNECTIONS, RUN_UP, RECORDED, 1e-4, 0.1)
    by_libcosim = run_with_second_master(fmus, CONNECTIONS, RUN_UP, RECORDED, 1e-4, 0.1)
    assert set(by_fmpy) == set(by_libcosim)
    for key in by_fmpy:
        assert np.array_equal(by_fmpy[key], by_libcosim[key]), key
    # the run-up reached the gearbox: theta integrates the speed held over each Jacobi step,
    # the source's output at the step's start
    t, speed = by_fmpy["time"], by_fmpy["drive.speed"]
    expected = np.concatenate([[0.0], np.cumsum(2 * np.pi * speed[:-1] * np.diff(t))])
    assert np.allclose(by_fmpy["gearbox.theta"], expected, rtol=1e-12, atol=1e-12)
    assert np.abs(by_fmpy["gearbox.mesh.dte"][-500:]).max() > 1e-7


FMPY_SCRIPT = textwrap.dedent('''
    import json, math, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    path = sys.argv[1]
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    kind = {v.name: v.type for v in md.modelVariables}
    folder = extract(path)
    NAMES = ["mesh.dte", "mesh.force", "pinion.theta_z", "gear.y_dot", "theta"]

    def make(name, **values):
        s = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        s.instantiate(loggingOn=True)
        setup(s, **values)
        return s

    def setup(s, **values):
        put(s, **values)
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()

    def put(s, **values):
        for k, v in values.items():
            getattr(s, "set" + kind[k])([vr[k]], [v])

    def run(s, t, n, dt=1e-4):
        out = []
        for k in range(n):
            s.doStep(t + k * dt, dt)
            out.append(s.getReal([vr[x] for x in NAMES]))
        return out

    def status(call):
        try:
            call()
            return "ok"
        except FMICallException as exc:
            return str(exc)

    CASE = {"speed": 30.0, "case": "I", "damping": 1e-4}
    result = {}
    a = make("a", **CASE)
    run(a, 0.0, 20)
    state = a.getFMUstate()
    first = run(a, 20e-4, 20)
    a.setFMUstate(state)
    result["restored"] = run(a, 20e-4, 20) == first
    data = a.serializeFMUstate(state)
    b = make("b", **CASE)
    b.setFMUstate(b.deSerializeFMUstate(data))
    result["deserialized"] = run(b, 20e-4, 20) == first
    a.freeFMUstate(state)
    fresh = run(make("c", **CASE), 0.0, 20)
    b.reset()
    setup(b, **CASE)
    result["reset"] = run(b, 0.0, 20) == fresh
    other = make("d", **{**CASE, "speed": 45.0})
    mixed = []
    e = make("e", **CASE)
    for k in range(20):
        other.doStep(k * 1e-4, 1e-4)
        mixed += run(e, k * 1e-4, 1)
    result["independent"] = mixed == fresh

    f = make("f", **CASE)
    result["nan_input"] = status(lambda: put(f, **{"mesh.ste": math.nan}))
    result["after_nan"] = status(lambda: f.doStep(0.0, 1e-4))
    result["zero_step"] = status(lambda: f.doStep(1e-4, 0.0))
    result["after_late_parameter"] = status(lambda: put(f, damping=0.3))
    result["then"] = status(lambda: f.doStep(1e-4, 1e-4))
    put(f, **{"mesh.ste": 1.0})
    result["diverged"] = status(lambda: f.doStep(2e-4, 1e-4))
    g = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="g")
    g.instantiate(loggingOn=True)
    put(g, description="missing.toml", **CASE)
    g.setupExperiment(startTime=0.0)
    g.enterInitializationMode()
    result["unknown_description"] = status(g.exitInitializationMode)
    result["step_after_failed_init"] = status(lambda: g.doStep(0.0, 1e-4))
    for s in (a, b, e, f, g, other):
        s.terminate()
        s.freeInstance()
    print("RESULT " + json.dumps(result))
''')


@pytest.fixture(scope="module")
def fmpy_run(fmus, tmp_path_factory):
    script = tmp_path_factory.mktemp("fmpy") / "drive_fmu.py"
    script.write_text(FMPY_SCRIPT)
    done = subprocess.run([sys.executable, "-I", str(script), str(fmus["gearbox"])],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    lines = done.stdout.splitlines()
    result = json.loads(next(x for x in lines if x.startswith("RESULT "))[7:])
    return result, [x for x in lines if not x.startswith("RESULT ")]


@pytest.mark.parametrize("key", ["restored", "deserialized", "reset", "independent"])
def test_state_reset_and_instances_under_fmpy(fmpy_run, key):
    assert fmpy_run[0][key] is True


@pytest.mark.parametrize("key,expected,words", [
    ("nan_input", "fmi2SetReal failed with status 3 (error).", ["mesh.ste = nan", "finite"]),
    ("zero_step", "fmi2DoStep failed with status 3 (error).", ["communicationStepSize must be"]),
    ("after_late_parameter", "fmi2SetReal failed with status 3 (error).",
     ["damping is a fixed parameter", "before fmi2ExitInitializationMode"]),
    ("diverged", "fmi2DoStep failed with status 2 (discard).", ["solver failed", "diverged"]),
    ("unknown_description", "fmi2ExitInitializationMode failed with status 3 (error).",
     ["missing.toml", "no such file"]),
    ("step_after_failed_init", "fmi2DoStep failed with status 3 (error).",
     ["not allowed in the error state"]),
])
def test_errors_have_the_fmi_status_and_a_named_cause(fmpy_run, key, expected, words):
    # FMI 2.0: invalid arguments and calls in the wrong state are fmi2Error (the call has no
    # effect); a step the solver could not complete is fmi2Discard
    result, log = fmpy_run
    assert result[key] == expected, result[key]
    text = "\n".join(log)
    for word in words:
        assert word in text, (word, text[-2000:])
    assert result["after_nan"] == "ok" and result["then"] == "ok"   # usable afterwards


# -- the examples, quick settings, on the session's FMU ---------------------------------------
def _example(name):
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "examples" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"example_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_example_runup_follows_the_harmonic_balance(fmus, tmp_path):
    from gearbox.io.log_reader import read_log
    r = _example("fmu_runup").run(tmp_path, quick=True, fmu=fmus["gearbox"])
    assert abs(r["peak_speed_hz"] - r["steady_peak_speed_hz"]) <= 1.0
    ratio = r["window_rms"][r["settled"]] / r["steady_rms"][r["settled"]]
    assert 0.9 < np.median(ratio) < 1.1 and np.all((ratio > 0.7) & (ratio < 1.4))
    log = read_log(r["log"])
    assert log.status == "ok" and len(log.topics["/gear/inputs"]) == len(r["time"])
    held = np.concatenate([r["speed"][:1], r["speed"][:-1]])   # point 0: the initial inputs
    assert np.array_equal(log.topics["/gear/inputs"].column("speed_hz"), held)
    assert r["plot"].is_file()
    # the order map puts the response at the mesh order, 27 (the pinion's teeth)
    speeds, orders, amp = r["order_map"]
    assert abs(orders[np.argmax(amp.mean(axis=0))] - 27.0) <= 1.0


def test_example_torque_step_matches_rigid_body_closed_form(fmus, tmp_path):
    r = _example("fmu_torque_step").run(tmp_path, quick=True, fmu=fmus["gearbox"])
    assert abs(r["settled_force"] - r["expected_force"]) < 1e-4 * r["expected_force"]


@pytest.mark.slow
def test_example_ste_study_matches_receptance(fmus, tmp_path):
    r = _example("fmu_ste_study").run(tmp_path, quick=True, fmu=fmus["gearbox"])
    assert np.allclose(r["fmu_deflection_per_ste"], r["receptance_deflection_per_ste"],
                       rtol=1e-3)
    assert np.argmax(r["fmu_deflection_per_ste"]) == list(r["frequencies_hz"]).index(656.0)
