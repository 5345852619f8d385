"""Every example description validates and solves; the helical worked example exercises the
geometric excitation, helical coupling and an off-centre gear end to end (cross-method: its
harmonic-balance steady state against a time integration started on it)."""
from pathlib import Path

import numpy as np
import pytest

from gearbox.io.description_file import EMBEDDED, embedded_text, load
from gearbox.model.settings import ModelSettings, build
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.harmonic_sets import paper_harmonic_set
from gearbox.solve.modes import modal_analysis
from gearbox.solve.speed_map import steady_state
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs

EXAMPLES = sorted((Path(__file__).parents[1] / "examples").glob("*.toml"))
DATA = Path(__file__).parents[1] / "gearbox" / "data"


def test_example_configs_are_the_embedded_ones_byte_for_byte():
    """examples/config*.toml (links into the package) and the package data gearbox/data, which
    the installed package reads, must not drift apart."""
    examples = {p.name for p in EXAMPLES if p.name.startswith("config")}
    assert examples == {p.name for p in DATA.glob("config*.toml")}
    assert examples == {f"{n}.toml" for n in EMBEDDED}
    for name in EMBEDDED:
        example = (Path(__file__).parents[1] / "examples" / f"{name}.toml").read_bytes()
        assert example == (DATA / f"{name}.toml").read_bytes(), name
        assert example.decode("utf-8") == embedded_text(name), name


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_loads_and_has_modes(path):
    tx = load(path)
    res = modal_analysis(tx)
    assert res.rigid_modes >= 1 and res.frequencies_hz[-1] > 0


def test_helical_example_steady_state_against_time_integration():
    tx = load(Path(__file__).parents[1] / "examples" / "helical_pair.toml")
    settings = ModelSettings()
    system = build(tx, settings)
    st = steady_state(tx, settings, 40.0, system=system)
    assert st.error_estimate < 1e-6
    # the set holds every forced order: missing one would lose that response entirely
    assert set(hb.excitation_orders(system)) <= set(st.harmonics)
    _, q0 = st.time_history(np.array([0.0]))
    _, v0 = st.time_history(np.array([0.0]), derivative=1)
    stepper = create_stepper(system, "fast", q0=q0[:, 0], qdot0=v0[:, 0])
    times = np.linspace(st.period / 300, st.period / 10, 30)
    i = system.dof_index("pinion.z")                     # helical: the mesh drives it axially
    x = []
    for t in times:
        stepper.advance(t, StepInputs(40.0))
        x.append(stepper.q[i])
    _, q = st.time_history(times)
    assert np.sqrt(np.mean((np.array(x) - q[i]) ** 2)) <= 1e-3 * st.rms("pinion.z")
    assert st.rms("pinion.z") > 0


def test_paper_set_without_excitation_orders_is_the_papers():
    tx = load("config1")
    system = build(tx, ModelSettings(case="II"))
    plain = paper_harmonic_set(tx, 2, 2, system=system)
    full = paper_harmonic_set(tx, 2, 2, system=system, include_excitation=True)
    assert set(plain.orders) < set(full.orders)
    assert max(plain.orders) == 2 * 918 + 2 * 34 + 2 * 27


def test_paper_tables_example(tmp_path):
    import importlib.util
    path = Path(__file__).parents[1] / "examples" / "paper_tables.py"
    spec = importlib.util.spec_from_file_location("example_paper_tables", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = module.run(tmp_path, show=False)
    assert set(out["rows"]) == {"config1", "config2", "config3"}
    for rows in out["rows"].values():
        assert all(abs(r.error_percent) < 1.0 for r in rows if r.paper_hz)
    assert out["fig5"].is_file() and out["fig5"].stat().st_size > 10_000
