"""The FMU's ``start`` parameter: a transient that starts on the harmonic-balance steady state
stays on it (the slave in-process, driven as the pythonfmu binary drives it)."""
from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from gearbox.fmi.build import GEARBOX_FMU_SCRIPT, write_build_info
from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings, build
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.harmonic_sets import paper_harmonic_set

SPEED = 30.0


@pytest.fixture(scope="module")
def slave_class():
    spec = importlib.util.spec_from_file_location("gearbox_fmu_slave", GEARBOX_FMU_SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.Gearbox


def _drive(slave_class, resources, n, dt, **values):
    slave = slave_class(instance_name="start", resources=str(resources))
    vars_ = {v.name: v for v in slave.vars.values()}
    for name, value in values.items():
        var = vars_[name]
        setter = {"Real": slave.set_real, "Integer": slave.set_integer,
                  "String": slave.set_string}[type(var).__name__]
        setter([var.value_reference], [value])
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    ref = vars_["mesh.dte"].value_reference
    out = []
    for k in range(n):
        assert slave.do_step(k * dt, dt), [m.msg for m in slave.log_queue]
        out.append(slave.get_real([ref])[0])
    return np.arange(1, n + 1) * dt, np.array(out)


def test_fmu_started_on_the_steady_state_stays_on_it(slave_class, tmp_path):
    write_build_info(tmp_path)
    t, dte = _drive(slave_class, tmp_path, 300, 1e-4, speed=SPEED, case="I", damping=1e-4,
                    start="steady")
    tx = load("config1")
    system = build(tx, ModelSettings(case="I", damping=1e-4))
    st = hb.solve(system, SPEED, paper_harmonic_set(tx, 8, 0, system=system,
                                                   include_excitation=True))
    _, q = st.time_history(t)
    m = system.meshes[0]
    ref = m.W[0] @ q - m.ste(2 * np.pi * SPEED * t)
    assert np.max(np.abs(dte - ref)) < 1e-4 * np.sqrt(np.mean(ref ** 2))
    _, rest = _drive(slave_class, tmp_path, 300, 1e-4, speed=SPEED, case="I", damping=1e-4)
    assert np.max(np.abs(rest - ref)) > 1e-2 * np.sqrt(np.mean(ref ** 2))


def test_fmu_rejects_an_unknown_start(slave_class, tmp_path):
    write_build_info(tmp_path)
    slave = slave_class(instance_name="bad", resources=str(tmp_path))
    var = next(v for v in slave.vars.values() if v.name == "start")
    slave.set_string([var.value_reference], ["moving"])
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    assert not slave.do_step(0.0, 1e-4)
    assert any("start" in m.msg for m in slave.log_queue)
