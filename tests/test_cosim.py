"""Co-simulation under two independent masters: libcosim (libcosimpy) and fmpy in lockstep.

Tiers
-----
- analytic: the signal source's waveforms against closed forms written here independently, its
  angle against a numerical integral of its speed, and a chain source -> integrator ->
  integrator against the closed-form recurrence of libcosim's Jacobi scheme;
- cross-method: the same chain under libcosim and under fmpy, which must agree bit for bit;
- robustness: invalid parameters come back as an error naming the parameter, a crashing FMU
  fails one call, a bad system description lists every problem.

The FMUs are built once per module into a temporary folder; every run happens in a child
process (the runners' default), so nothing here loads an FMU into the test process.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from gearbox.core.errors import SpecError
from gearbox.fmi.cosim import (SIGNAL_SOURCE_SCRIPT, CosimulationError, build_python_fmu,
                               build_signal_source_fmu, run_with_fmpy, run_with_second_master)

pytestmark = pytest.mark.fmu

MASTERS = pytest.mark.parametrize("run", [run_with_fmpy, run_with_second_master],
                                  ids=["fmpy", "libcosim"])

# Consumer FMU of the tests: y' = gain * u with the input held over each step, so the explicit
# update y += h * gain * u is exact and the expected result is a closed-form recurrence.
INTEGRATOR_SCRIPT = '''
import traceback
from xml.etree.ElementTree import SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class GearboxTestIntegrator(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.gain, self.y_start, self.state = 0.0, 1.0, 0.0, 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("y_start", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous,
                                    getter=lambda: self.state))

    def enter_initialization_mode(self):
        self.state = self.y_start

    def do_step(self, current_time, step_size):
        try:
            self.state = self.state + step_size * self.gain * self.u
            return True
        except Exception:
            self.log(traceback.format_exc(), Fmi2Status.error)
            return False

    def _get_fmu_state(self):
        return {**super()._get_fmu_state(), "state": self.state}

    def to_xml(self, model_options=None):
        root = super().to_xml(model_options if model_options is not None else {})
        unknowns = SubElement(root.find("ModelStructure"), "InitialUnknowns")
        for index, variable in enumerate(self.vars.values(), start=1):
            if variable.causality == Fmi2Causality.output:
                SubElement(unknowns, "Unknown", attrib={"index": str(index)})
        return root
'''

# A probe FMU: reports whether the host had imported the gearbox package before the FMU was
# instantiated (it must not have: an FMU may ship its own copy), and dereferences NULL at
# crash_time, standing for a native crash in a master or an FMU.
PROBE_SCRIPT = '''
import ctypes
import sys
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class GearboxTestProbe(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.crash_time = 0.0, 1e9
        self.preloaded = float("gearbox" in sys.modules)
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("crash_time", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("gearbox_preloaded", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.discrete,
                                    getter=lambda: self.preloaded))

    def do_step(self, current_time, step_size):
        if current_time >= self.crash_time:
            ctypes.string_at(0)
        return True
'''


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cosim_fmus")
    (folder / "src").mkdir()
    integrator = folder / "src" / "gearbox_test_integrator.py"
    integrator.write_text(INTEGRATOR_SCRIPT)
    probe = folder / "src" / "gearbox_test_probe.py"
    probe.write_text(PROBE_SCRIPT)
    return {"source": build_signal_source_fmu(folder),
            "integrator": build_python_fmu(integrator, folder),
            "probe": build_python_fmu(probe, folder)}


def test_built_fmus_pass_fmpy_validate(fmus):
    for name in ("source", "integrator"):
        completed = subprocess.run([sys.executable, "-m", "fmpy", "validate",
                                    str(fmus[name])], capture_output=True, text=True)
        assert completed.returncode == 0, completed.stdout + completed.stderr
        assert "No problems found" in completed.stdout


def _expected_waveform(kind, offset, amplitude, start, duration, frequency, t):
    """Closed forms of the four waveforms, written independently of the FMU (vectorized)."""
    s = np.clip(t - start, 0.0, None)
    if kind == "constant":
        return np.full_like(t, offset)
    if kind == "ramp":
        return offset + amplitude * np.minimum(s / duration, 1.0)
    if kind == "step":
        return np.where(t >= start, offset + amplitude, offset)
    return offset + amplitude * np.sin(2 * np.pi * frequency * s)


WAVEFORMS = {"constant": 0, "ramp": 1, "step": 2, "sine": 3}


@pytest.mark.parametrize("kind", list(WAVEFORMS))
def test_signal_source_waveforms_match_closed_form(fmus, kind):
    """Speed and torque channels are independent; angle is the integral of speed from 0."""
    speed = dict(offset=12.5, amplitude=30.0, start_time=0.2, duration=0.4, frequency=3.0)
    torque = dict(offset=-40.0, amplitude=100.0, start_time=0.55, duration=0.25, frequency=5.0)
    parameters = {("src", "speed_waveform"): WAVEFORMS[kind],
                  ("src", "torque_waveform"): WAVEFORMS["ramp" if kind != "ramp" else "sine"]}
    parameters.update({("src", f"speed_{k}"): v for k, v in speed.items()})
    parameters.update({("src", f"torque_{k}"): v for k, v in torque.items()})
    result = run_with_fmpy({"src": fmus["source"]}, [], parameters,
                           [("src", "speed"), ("src", "torque"), ("src", "angle")], 1e-3, 1.0)
    t = result["time"]
    assert t.shape == (1001,) and t[0] == 0.0 and t[-1] == 1.0
    expected_speed = _expected_waveform(kind, *speed.values(), t)
    expected_torque = _expected_waveform("ramp" if kind != "ramp" else "sine",
                                         *torque.values(), t)
    np.testing.assert_allclose(result["src.speed"], expected_speed, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(result["src.torque"], expected_torque, rtol=1e-12, atol=1e-12)
    # The angle is exact in the FMU; a trapezoidal integral of the speed sampled 100x finer
    # (error ~ h^2 max|speed''| t / 12 < 1e-5 rev here; the step adds h * jump / 2 = 1.5e-4).
    fine = np.linspace(0.0, 1.0, 100_001)
    fine_speed = _expected_waveform(kind, *speed.values(), fine)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (fine_speed[1:] + fine_speed[:-1])
                                                * np.diff(fine))])[::100]
    np.testing.assert_allclose(result["src.angle"], integral, rtol=0, atol=2e-4)


def test_signal_source_state_roundtrip_in_fmu(fmus, tmp_path):
    """getFMUstate / setFMUstate and (de)serialization restore time and parameters exactly."""
    script = tmp_path / "state.py"
    script.write_text(textwrap.dedent('''
        import json, sys
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        path = sys.argv[1]
        md = read_model_description(path)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="src")
        s.instantiate()
        s.setInteger([vr["speed_waveform"]], [1])
        s.setReal([vr["speed_amplitude"], vr["speed_duration"]], [10.0, 1.0])
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode(); s.exitInitializationMode()
        out = [vr["speed"], vr["angle"]]
        for k in range(3):
            s.doStep(k * 0.1, 0.1)
        state = s.getFMUstate()
        blob = s.serializeFMUstate(state)
        s.doStep(0.3, 0.1)
        first = s.getReal(out)
        s.setFMUstate(state)
        back = s.getReal(out)
        s.doStep(0.3, 0.1)
        again = s.getReal(out)
        s.doStep(0.4, 0.1); s.doStep(0.5, 0.1)
        restored = s.deSerializeFMUstate(blob)
        s.setFMUstate(restored)
        s.doStep(0.3, 0.1)
        print(json.dumps({"first": first, "back": back, "again": again,
                          "deserialized": s.getReal(out)}))
        s.terminate(); s.freeInstance()
    '''))
    completed = subprocess.run([sys.executable, str(script), str(fmus["source"])],
                               capture_output=True, text=True, timeout=60)
    assert completed.returncode == 0, completed.stderr
    values = json.loads(completed.stdout.strip().splitlines()[-1])
    np.testing.assert_allclose(values["back"], [3.0, 0.45], rtol=1e-15)  # 10 t, 5 t^2 at 0.3
    np.testing.assert_allclose(values["first"], [4.0, 0.8], rtol=1e-15)
    assert values["again"] == values["first"]
    assert values["deserialized"] == values["first"]


CHAIN = [("src", "speed", "int1", "u"), ("int1", "y", "int2", "u")]
CHAIN_PARAMETERS = {("src", "speed_waveform"): 1, ("src", "speed_offset"): 10.0,
                    ("src", "speed_amplitude"): 20.0, ("src", "speed_start_time"): 0.05,
                    ("src", "speed_duration"): 0.1, ("int1", "gain"): 0.5,
                    ("int2", "y_start"): 1.25}
CHAIN_OUTPUTS = [("src", "speed"), ("int1", "y"), ("int2", "u"), ("int2", "y")]


def _chain(fmus):
    return {"src": fmus["source"], "int1": fmus["integrator"], "int2": fmus["integrator"]}


def _jacobi_reference(t, speed, gain, y2_start):
    """libcosim's scheme: during [t_k, t_k+1] every input holds its source's value at t_k."""
    y1, y2 = np.zeros_like(t), np.zeros_like(t)
    y2[0] = y2_start
    for k in range(len(t) - 1):
        dt = t[k + 1] - t[k]
        y1[k + 1] = y1[k] + dt * gain * speed[k]
        y2[k + 1] = y2[k] + dt * y1[k]
    return y1, y2


@MASTERS
def test_chain_follows_jacobi_recurrence(fmus, run):
    result = run(_chain(fmus), CHAIN, CHAIN_PARAMETERS, CHAIN_OUTPUTS, 1e-3, 0.25)
    t = result["time"]
    speed = _expected_waveform("ramp", 10.0, 20.0, 0.05, 0.1, 0.0, t)
    np.testing.assert_allclose(result["src.speed"], speed, rtol=1e-13)
    y1, y2 = _jacobi_reference(t, speed, 0.5, 1.25)
    np.testing.assert_allclose(result["int1.y"], y1, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(result["int2.y"], y2, rtol=1e-13)
    # The recorded input at t_k+1 is the value held over [t_k, t_k+1]: one step behind.
    np.testing.assert_array_equal(result["int2.u"][1:], result["int1.y"][:-1])
    # A Gauss-Seidel master (int2 fed y1(t_k+1)) would be off by ~h * y1: the test can tell.
    gauss_seidel = y2[0] + np.concatenate([[0.0], np.cumsum(np.diff(t) * y1[1:])])
    assert np.max(np.abs(gauss_seidel - result["int2.y"])) > 1e-4


def test_libcosim_and_fmpy_agree_bit_for_bit(fmus):
    """Same FMUs, same scheme, same double time points: identical results, sine included."""
    parameters = {**CHAIN_PARAMETERS, ("src", "speed_waveform"): 3,
                  ("src", "speed_frequency"): 7.3, ("src", "speed_amplitude"): 3.0}
    outputs = CHAIN_OUTPUTS + [("src", "angle"), ("src", "speed_waveform")]  # Integer too
    arguments = (_chain(fmus), CHAIN, parameters, outputs, 2.5e-4, 0.5)
    by_fmpy, by_libcosim = run_with_fmpy(*arguments), run_with_second_master(*arguments)
    assert by_fmpy.keys() == by_libcosim.keys()
    np.testing.assert_array_equal(by_libcosim["src.speed_waveform"], 3.0)
    for key in by_fmpy:
        assert by_fmpy[key].shape == (2001,)
        np.testing.assert_array_equal(by_libcosim[key], by_fmpy[key], err_msg=key)


@MASTERS
def test_invalid_parameter_is_reported_by_name(fmus, run):
    with pytest.raises(CosimulationError, match="speed_waveform: must be one of"):
        run({"src": fmus["source"]}, [], {("src", "speed_waveform"): 7}, [("src", "speed")],
            0.1, 1.0)


@MASTERS
def test_native_crash_fails_one_call(fmus, run):
    system = ({"src": fmus["source"], "probe": fmus["probe"]}, [("src", "speed", "probe", "u")])
    with pytest.raises(CosimulationError, match="SIGSEGV"):
        run(*system, {("probe", "crash_time"): 0.2}, [("src", "speed")], 0.1, 1.0)
    # Without the crash the same system runs, and the host had not imported gearbox.
    result = run(*system, {}, [("probe", "gearbox_preloaded")], 0.1, 0.3)
    np.testing.assert_array_equal(result["probe.gearbox_preloaded"], 0.0)


def test_bad_description_lists_every_problem(fmus):
    with pytest.raises(SpecError) as caught:
        run_with_second_master(
            _chain(fmus),
            CHAIN + [("src", "torque", "int1", "u"), ("int2", "u", "src", "speed"),
                     ("nowhere", "y", "src", "speed_offset")],
            {("src", "speed_waveform"): 1.5, ("int1", "y"): 2.0},
            [("src", "no_such_output")], 1e-11, 1.0)
    paths = [problem.path for problem in caught.value.problems]
    assert paths == ["connections[2].target", "connections[3].source",
                     "connections[3].target", "connections[4].source",
                     "connections[4].target", "parameters[('src', 'speed_waveform')]",
                     "parameters[('int1', 'y')]", "outputs[0]", "step_size"]
    with pytest.raises(SpecError, match="whole number of steps"):
        run_with_fmpy(_chain(fmus), CHAIN, {}, CHAIN_OUTPUTS, 0.1, 0.25)


def test_slave_state_in_process():
    """The slave class itself: parameters validated, state holds the time."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("gearbox_signal_source_under_test",
                                                  SIGNAL_SOURCE_SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    slave = module.GearboxSignalSource(instance_name="src")
    slave.speed_waveform, slave.speed_offset, slave.speed_amplitude = 2, 5.0, 1.0
    slave.speed_start_time = 0.5
    speed = [v.value_reference for v in slave.vars.values() if v.name == "speed"]
    assert slave.do_step(0.0, 0.5) and slave.get_real(speed) == [6.0]
    state = slave._fmu_state_from_bytes(slave._fmu_state_to_bytes(slave._get_fmu_state()))
    slave.do_step(0.5, 0.5)
    slave._set_fmu_state(state)
    assert slave.time == 0.5
    slave.speed_duration, slave.torque_frequency = -1.0, float("nan")
    assert slave.problems() == ["speed_duration: must be >= 0, got -1.0",
                                "torque_frequency: must be finite, got nan"]
    assert slave.do_step(0.5, 0.5) is False and slave.time == 0.5
