"""Tier 1 of the FMU tests: the slave class of fmu_src/gearbox_fmu.py in-process.

The slave is driven through the methods the pythonfmu binary calls (``set_real``,
``set_string``, ``exit_initialization_mode``, ``do_step``, ``get_real``, ``_get_fmu_state``, ...),
with a resources folder prepared as the build prepares it. Checks:

- cross-method: transient mode at 30 Hz (configuration 1, LTV, the paper's case I excitation
  with STE, c_d = 1e-4 s) settles onto the harmonic balance of the library (solved here
  directly, not through the FMU) to < 1e-3 relative r.m.s.; steady_state mode equals the
  sampled harmonic balance;
- invariants: save/step/restore/step is bit-identical, also through the byte serialization
  into a second instance; instances are independent; variable step sizes agree with fixed ones;
- robustness: every error of the brief returns False (fmi2Discard) with a log message naming
  its cause, and the instance stays usable;
- logging: the MCAP log holds what a replay needs, and replaying it reproduces the outputs.
"""
from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

from gearbox.fmi.build import GEARBOX_FMU_SCRIPT, write_build_info
from gearbox.fmi.variables import fmu_variables, output_names
from gearbox.io import description_file as description_io
from gearbox.model import settings as model
from gearbox.model.assembly import mesh_base_orders
from gearbox.solve import harmonic_balance as hb

SPEED = 30.0
CASE_I = {"speed": SPEED, "case": "I", "damping": 1e-4}


@pytest.fixture(scope="module")
def slave_class():
    spec = importlib.util.spec_from_file_location("gearbox_fmu_slave", GEARBOX_FMU_SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.Gearbox


@pytest.fixture(scope="module")
def resources(tmp_path_factory):
    folder = tmp_path_factory.mktemp("resources")
    write_build_info(folder)
    return folder


class Driver:
    """Calls a slave as the pythonfmu binary does; values by variable name."""

    def __init__(self, slave_class, resources, name="gearbox", **values):
        self.slave = slave_class(instance_name=name, resources=str(resources))
        self.vars = {v.name: v for v in self.slave.vars.values()}
        self.set(**values)
        self.slave.setup_experiment(0.0)
        self.slave.enter_initialization_mode()
        self.slave.exit_initialization_mode()
        self.t = 0.0

    def set(self, **values):
        for name, value in values.items():
            var = self.vars[name]
            setter = {"Real": self.slave.set_real, "Integer": self.slave.set_integer,
                      "String": self.slave.set_string}[type(var).__name__]
            setter([var.value_reference], [value])

    def get(self, names):
        return np.array(self.slave.get_real([self.vars[n].value_reference for n in names]))

    def step(self, dt):
        ok = self.slave.do_step(self.t, dt)
        if ok:
            self.t += dt
        return ok

    def run(self, n, dt, names):
        out = np.empty((n, len(names)))
        for k in range(n):
            assert self.step(dt), self.messages()
            out[k] = self.get(names)
        return out

    def messages(self):
        return [m.msg for m in self.slave.log_queue]


def config1_system(case="I", damping=1e-4):
    tx = description_io.load("config1")
    return tx, model.build(tx, model.ModelSettings(model="LTV", damping=damping, case=case))


def rel_rms(a, b):
    return np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean((b - b.mean()) ** 2))


# -- variables ----------------------------------------------------------------------------------
def test_vectorised_get_and_set_real_agree_with_pythonfmu_per_variable_path(slave_class, resources):
    """The slave serves get_real/set_real of outputs and inputs from its lists; pythonfmu's base
    class (one getter/setter per variable) must see the same values, for any reference order,
    mixed with parameters, and a non-Real reference still raises TypeError."""
    from pythonfmu import Fmi2Slave
    driver = Driver(slave_class, resources, **CASE_I)
    slave, v = driver.slave, driver.vars
    driver.set(**{"pinion.torque": 0.3})
    for _ in range(3):
        assert driver.step(1e-4)
    outs = [v[n].value_reference for n in output_names(("pinion", "gear"), ("mesh",))]
    mixed = outs[::-3] + [v["speed"].value_reference, v["damping"].value_reference, outs[0]]
    for refs in (outs, outs[::-1], mixed, []):
        got = slave.get_real(list(refs))
        assert type(got) is list and got == Fmi2Slave.get_real(slave, list(refs))
    refs = [v["gear.torque"].value_reference, v["speed"].value_reference]
    slave.set_real(refs, [-0.7, 31.0])
    assert Fmi2Slave.get_real(slave, refs) == [-0.7, 31.0] == slave.get_real(refs)
    with pytest.raises(TypeError):
        slave.get_real([v["case"].value_reference])
    with pytest.raises(TypeError):
        slave.set_real([v["case"].value_reference], [1.0])


def test_variables_are_the_library_names(slave_class, resources):
    tx, system = config1_system()
    driver = Driver(slave_class, resources)
    names = [v.name for v in driver.slave.vars.values()]
    assert names == [v.name for v in fmu_variables(("pinion", "gear"), ("mesh",), "embedded:config1")]
    outputs = output_names(system.gear_names, [m.name for m in system.meshes])
    assert outputs[1:1 + system.n_dof] == list(system.dof_names)
    assert all(driver.vars[n].causality.name == "output" for n in outputs)
    assert {"speed", "pinion.torque", "gear.torque", "mesh.ste"} <= set(driver.vars)
    assert "[m]" in driver.vars["mesh.dte"].description
    assert "[N]" in driver.vars["mesh.force"].description


# -- cross-method -------------------------------------------------------------------------------
def test_transient_settles_on_harmonic_balance(slave_class, resources):
    """Transient from rest at 30 Hz: after 0.1 s (> 30 slowest decay times at c_d = 1e-4 s) the
    response equals the library's harmonic balance at 1e-3 relative r.m.s."""
    tx, system = config1_system()
    o = mesh_base_orders(tx)["mesh"]
    steady = hb.solve(system, SPEED, hb.HarmonicSet.paper(12, 0, o["mesh"], (o["shaft_i"],
                                                                            o["shaft_j"])))
    assert steady.error_estimate < 1e-8
    driver = Driver(slave_class, resources, **CASE_I)
    names = ["pinion.y", "pinion.theta_z", "gear.y", "pinion.y_dot"]
    dt, n = 1e-4, 1500
    out = driver.run(n, dt, names + ["theta"])
    t = dt * np.arange(1, n + 1)
    assert np.allclose(out[:, -1], 2 * np.pi * SPEED * t, rtol=1e-12)
    window = t > 0.1
    for j, name in enumerate(names):
        derivative = 1 if name.endswith("_dot") else 0
        dof = system.dof_names.index(name.removesuffix("_dot"))
        expected = steady.time_history(t[window], derivative=derivative)[1][dof]
        assert rel_rms(out[window, j], expected) < 1e-3, name


def test_steady_state_mode_samples_harmonic_balance(slave_class, resources):
    tx, system = config1_system()
    o = mesh_base_orders(tx)["mesh"]
    steady = hb.solve(system, SPEED, hb.HarmonicSet.paper(8, 0, o["mesh"],
                                                          (o["shaft_i"], o["shaft_j"])))
    driver = Driver(slave_class, resources, mode="steady_state", n_mesh_harmonics=8,
                    n_shaft_harmonics=0, **CASE_I)
    dofs = list(system.dof_names)
    velocities = [f"{d}_dot" for d in dofs]
    dt, n = 2.5e-4, 40
    q = driver.run(n, dt, dofs + velocities + ["mesh.dte", "mesh.force"])
    t = dt * np.arange(1, n + 1)
    scale = np.abs(q).max(axis=0) + 1e-300
    expected_q = steady.time_history(t)[1].T
    expected_v = steady.time_history(t, derivative=1)[1].T
    assert np.all(np.abs(q[:, :len(dofs)] - expected_q) <= 1e-9 * scale[:len(dofs)])
    assert np.all(np.abs(q[:, len(dofs):2 * len(dofs)] - expected_v)
                  <= 1e-9 * scale[len(dofs):2 * len(dofs)])
    # dte = w0 q - e(theta) with the library's own mesh row and STE
    mesh = system.meshes[0]
    dte = expected_q @ mesh.W[0] - mesh.ste(2 * np.pi * SPEED * t)
    assert np.allclose(q[:, -2], dte, rtol=0, atol=1e-9 * np.abs(dte).max())


# -- state, instances, step sizes ---------------------------------------------------------------
NAMES = ["mesh.dte", "mesh.force", "pinion.theta_z", "gear.y_dot", "theta"]


@pytest.mark.parametrize("mode", ["transient", "steady_state"])
def test_save_step_restore_step_is_bit_identical(slave_class, resources, mode):
    driver = Driver(slave_class, resources, mode=mode, **CASE_I)
    driver.run(30, 1e-4, NAMES)
    t_saved, at_save = driver.t, driver.get(NAMES)
    state = driver.slave._get_fmu_state()
    first = driver.run(25, 1e-4, NAMES)
    driver.slave._set_fmu_state(state)
    driver.t = t_saved
    assert np.array_equal(driver.get(NAMES), at_save)
    again = driver.run(25, 1e-4, NAMES)
    assert np.array_equal(first, again)
    # through bytes into another instance with the same parameters
    data = type(driver.slave)._fmu_state_to_bytes(state)
    other = Driver(slave_class, resources, name="other", mode=mode, **CASE_I)
    other.slave._set_fmu_state(type(other.slave)._fmu_state_from_bytes(data))
    other.t = t_saved
    assert np.array_equal(other.run(25, 1e-4, NAMES), first)


def test_instances_are_independent(slave_class, resources):
    alone = Driver(slave_class, resources, **CASE_I).run(40, 1e-4, NAMES)
    a = Driver(slave_class, resources, name="a", **CASE_I)
    b = Driver(slave_class, resources, name="b", **{**CASE_I, "speed": 45.0})
    out = np.empty_like(alone)
    for k in range(40):
        assert a.step(1e-4) and b.step(1e-4)
        out[k] = a.get(NAMES)
    assert np.array_equal(out, alone)


def test_variable_communication_steps(slave_class, resources):
    """Any step sequence works; the result matches uniform steps to the integrator's accuracy."""
    uniform = Driver(slave_class, resources, **CASE_I)
    ref = uniform.run(200, 1e-4, NAMES)[-1]
    varied = Driver(slave_class, resources, **CASE_I)
    steps = np.tile([0.5e-4, 1.5e-4, 0.25e-4, 0.75e-4, 2e-4], 20)
    steps *= 0.02 / steps.sum()
    for dt in steps[:-1]:
        assert varied.step(float(dt)), varied.messages()
    assert varied.slave.do_step(varied.t, 0.02 - varied.t)
    got = varied.get(NAMES)
    assert abs(got[-1] - ref[-1]) < 1e-12 * ref[-1]                       # theta
    assert np.all(np.abs(got[:-1] - ref[:-1]) <= 1e-4 * np.abs(ref[:-1]) + 1e-12)


# -- errors -------------------------------------------------------------------------------------
def assert_discard(driver, dt, *words):
    before = len(driver.slave.log_queue)
    assert driver.slave.do_step(driver.t, dt) is False
    text = " ".join(m.msg for m in driver.slave.log_queue[before:])
    assert driver.slave.log_queue[-1].status.name == "error"
    for word in words:
        assert word in text, text


@pytest.mark.parametrize("name,value", [("speed", math.nan), ("pinion.torque", math.inf),
                                        ("mesh.ste", -math.inf)])
def test_non_finite_input_is_discarded(slave_class, resources, name, value):
    driver = Driver(slave_class, resources, **CASE_I)
    assert driver.step(1e-4)
    good = driver.get([name])[0]
    driver.set(**{name: value})
    assert_discard(driver, 1e-4, "non-finite", name)
    driver.set(**{name: good})
    assert driver.step(1e-4), driver.messages()


@pytest.mark.parametrize("dt", [0.0, -1e-4, math.nan])
def test_bad_step_size_is_discarded(slave_class, resources, dt):
    driver = Driver(slave_class, resources, **CASE_I)
    assert_discard(driver, dt, "step size")
    assert driver.step(1e-4)


def test_unknown_description_refuses_cleanly(slave_class, resources):
    driver = Driver(slave_class, resources, description="no/such/file.toml", **CASE_I)
    assert_discard(driver, 1e-4, "no/such/file.toml", "no such file")
    assert_discard(driver, 1e-4, "not configured")
    assert np.all(driver.get(NAMES) == 0.0)


def test_description_with_other_gears_is_refused(slave_class, resources):
    driver = Driver(slave_class, resources, description="embedded:config2", **CASE_I)
    assert_discard(driver, 1e-4, "must have the gears", "config2")


def test_bad_parameter_value_is_named(slave_class, resources):
    driver = Driver(slave_class, resources, model="LTX", method="euler", **CASE_I)
    assert_discard(driver, 1e-4, "parameter model", "'LTX'", "parameter method")


def test_parameter_set_after_initialisation_is_refused(slave_class, resources):
    driver = Driver(slave_class, resources, **CASE_I)
    driver.set(damping=0.5)
    assert driver.slave.log_queue[-1].status.name == "error"
    assert "damping" in driver.slave.log_queue[-1].msg
    assert driver.slave._params["damping"] == 1e-4
    assert_discard(driver, 1e-4, "step refused", "damping")
    assert driver.step(1e-4)                       # reported once, then usable


def test_solver_failure_is_discarded_and_state_restore_recovers(slave_class, resources):
    driver = Driver(slave_class, resources, **CASE_I)
    assert driver.step(1e-4)
    state = driver.slave._get_fmu_state()
    driver.set(**{"mesh.ste": 1.0})                # 1 m: far beyond the linear model
    assert_discard(driver, 1e-4, "solver failed", "diverged")
    assert_discard(driver, 1e-4, "reset() or set_state()")
    driver.slave._set_fmu_state(state)
    assert driver.step(1e-4), driver.messages()


def test_steady_state_at_zero_speed_is_discarded(slave_class, resources):
    driver = Driver(slave_class, resources, mode="steady_state", **{**CASE_I, "speed": 0.0})
    assert_discard(driver, 1e-4, "speed > 0")
    driver.set(speed=SPEED)
    assert driver.step(1e-4), driver.messages()


# -- logging and replay -------------------------------------------------------------------------
def test_log_holds_what_replay_needs(slave_class, resources, tmp_path):
    """The FMU logs with the library's transient layout; `gearbox replay` re-drives the same
    stepper with the logged inputs at the logged communication points, bit for bit."""
    from gearbox.io.log_reader import read_log
    from gearbox.io.replay import replay
    path = tmp_path / "run.mcap"
    driver = Driver(slave_class, resources, log_path=str(path), **CASE_I)
    steps = [1e-4, 2e-4, 0.5e-4] * 10
    torque = 0.01 * np.sin(np.arange(len(steps)))
    outputs = []
    names = output_names(("pinion", "gear"), ("mesh",))
    for dt, tau in zip(steps, torque):
        driver.set(**{"pinion.torque": float(tau)})
        assert driver.step(dt)
        outputs.append(driver.get(names))
    driver.slave.terminate()
    run = read_log(path)
    assert run.run["kind"] == "fmu" and run.status == "ok"
    assert run.run["fmu.case"] == "I" and run.run["fmu.damping"] == "0.0001"
    assert run.description == description_io.embedded_text("config1")
    inputs = run.topics["/gear/inputs"]           # point 0 is the initial state
    t_expected = [0.0]
    for dt in steps:
        t_expected.append(t_expected[-1] + dt)    # the master's times, as the FMU sees them
    assert np.array_equal(inputs.column("t"), t_expected)
    assert np.array_equal(inputs.column("pinion.torque")[1:], torque)
    logged = run.topics["/gear/outputs"]
    state = run.topics["/gear/state"]
    for k, name in enumerate(names):
        column = state.column(name) if name.endswith("_dot") else logged.column(name)
        assert np.array_equal(column[1:], np.array(outputs)[:, k]), name
    report = replay(path)
    assert report.kind == "fmu" and report.bit_identical, report.format()
