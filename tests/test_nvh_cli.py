"""CLI of the NVH outputs: excitation plots and spectra, progress and path checks."""
import json
import subprocess
import sys

import numpy as np
import pytest

from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings
from gearbox.model.settings import build as build_system
from gearbox.model.settings import mesh_functions_of

CLI = [sys.executable, "-m", "gearbox.cli"]


def gearbox(*args, timeout=300):
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True,
                          timeout=timeout)


def test_excitation_spectrum_is_that_of_the_mesh_functions(tmp_path):
    r = gearbox("excitation", "config1", "--case", "II", "--json", tmp_path / "e.json",
                "--csv", tmp_path / "e.csv", "--plot", tmp_path / "e.png")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "e.png").stat().st_size > 10_000
    spec = json.loads((tmp_path / "e.json").read_text())["meshes"]["mesh"]
    _, _, e = mesh_functions_of(load("config1"), ModelSettings(case="II"))["mesh"]
    amp = np.array(spec["ste_spectrum"]["amplitude_m"])
    k = e.orders
    assert np.allclose(amp[k > 0], 2 * np.abs(e.coefficients[k > 0]))
    assert spec["mesh_order_per_rev"] == 27
    # the CSV samples are e(theta) itself
    data = np.loadtxt(tmp_path / "e.csv", delimiter=",", skiprows=1)
    head = (tmp_path / "e.csv").read_text().splitlines()[0]
    assert head.split(",")[0] == "reference angle [deg]" and "mesh.ste [m]" in head
    assert np.allclose(data[:, 3], e(np.radians(data[:, 0])), rtol=0, atol=1e-12)


def test_outputs_of_a_response_in_json(tmp_path):
    r = gearbox("response", "config1", "--case", "I", "--speed", "100",
                "--out", "mesh.force,output.bearing1.force_y", "--json", tmp_path / "r.json")
    assert r.returncode == 0, r.stderr
    out = json.loads((tmp_path / "r.json").read_text())["outputs"]
    assert out["mesh.force"]["unit"] == "N" and out["mesh.force"]["rms"] > 0
    y = np.array(out["mesh.force"]["time_history"])
    assert np.sqrt(np.mean((y - y.mean()) ** 2)) == pytest.approx(out["mesh.force"]["rms"],
                                                                  rel=1e-6)


def _run(system, f, q0, v0, n=1000, dt=1e-5):
    from gearbox.transient.methods import create_stepper
    from gearbox.transient.step_io import StepInputs
    stp = create_stepper(system, "fast", q0=q0, qdot0=v0)
    ts = np.arange(1, n + 1) * dt
    x = []
    for t in ts:
        stp.advance(t, StepInputs(f))
        x.append(np.array(stp.q))
    return ts, np.array(x).T


def test_a_run_started_on_the_steady_state_stays_on_it():
    from gearbox.solve.initial_state import initial_state
    from gearbox.solve.speed_map import steady_state
    tx = load("examples/helical_pair.toml")
    settings = ModelSettings()
    system = build_system(tx, settings)
    f = 100.0
    st = steady_state(tx, settings, f, system=system)
    m = system.meshes[0]
    dte = {}
    for start in ("rest", "static", "steady"):
        ts, x = _run(system, f, *initial_state(system, f, start, steady=st))
        dte[start] = m.W[0] @ x - m.ste(2 * np.pi * f * ts)
    _, qh = st.time_history(ts)
    ref = m.W[0] @ qh - m.ste(2 * np.pi * f * ts)
    scale = np.sqrt(np.mean(ref ** 2))
    assert np.max(np.abs(dte["steady"] - ref)) < 1e-5 * scale
    # the static deflection removes the load step of a start from rest (loaded STE)
    assert np.max(np.abs(dte["static"] - ref)) < 1e-2 * np.max(np.abs(dte["rest"] - ref))


def test_simulate_cli_starts_and_summarises_outputs(tmp_path):
    r = gearbox("simulate", "examples/helical_pair.toml", "--speed", "100", "--duration",
                "0.002", "--step", "1e-5", "--start", "steady", "--out", "mesh.force,mesh.dte",
                "--log", tmp_path / "run.mcap")
    assert r.returncode == 0, r.stderr
    assert "start on the harmonic-balance steady state" in r.stdout
    assert "mesh.force" in r.stdout and "warning" not in r.stderr
    r = gearbox("simulate", "examples/helical_pair.toml", "--speed", "100", "--duration",
                "0.002", "--step", "1e-5", "--out", "mesh.force", "--log", tmp_path / "rest.mcap")
    assert r.returncode == 0 and "exceeds the static load" in r.stderr
    r = gearbox("simulate", "config1", "--speed", "10", "--duration", "0.001", "--step", "1e-4",
                "--log", "/nonexistent/run.mcap")
    assert r.returncode == 2 and "folder does not exist" in r.stderr


def test_mode_labels_name_the_element_that_stores_the_strain_energy():
    from conftest import pair_dict

    from gearbox.model.validation import transmission_from_dict
    from gearbox.solve.modes import modal_analysis

    # configuration 1: the 655 Hz torsion mode has 72 % of its strain energy in the mesh
    r = modal_analysis(load("config1"))
    m = r.modes[1]
    assert m.kind == "torsion" and m.label.startswith("mesh mode (mesh)")
    # stiff shafts on soft bearings: the bending modes are bearing modes; the strain energy
    # split into shafts + bearings is the support's
    soft = transmission_from_dict(pair_dict(shaft_d=0.08, bearing=(1e7, 1e7, 1e7)))
    r = modal_analysis(soft)
    bending = [m for m in r.modes if m.kind.startswith("bending")]
    assert bending and all(m.label.startswith("bearing mode") for m in bending)
    for m in r.modes[r.rigid_modes:]:
        assert sum(m.strain_shares.values()) == pytest.approx(1.0)
        assert m.strain_shares["shafts"] >= -1e-9 and m.strain_shares["bearings"] >= 0
        assert all(0 <= v <= 1 + 1e-12 for v in m.mesh_loa_shares.values())


def test_modes_cli_writes_shapes(tmp_path):
    r = gearbox("modes", "config1", "--json", "--csv", tmp_path / "m.csv", "--plot",
                tmp_path / "m.png")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    shape = data["modes"][1]["shape"]
    assert set(shape) == set(data["dof_names"])
    rows = (tmp_path / "m.csv").read_text().splitlines()
    assert rows[0].startswith("dof [unit],mode 1 [0 Hz]") and rows[2].startswith("pinion.x [m/")
    assert float(rows[2].split(",")[2]) == pytest.approx(shape["pinion.x"])
    assert (tmp_path / "m.png").stat().st_size > 10_000


def test_progress_bar_only_on_request_when_not_a_terminal(tmp_path):
    r = gearbox("speedmap", "config1", "--case", "I", "--from", "50", "--to", "60",
                "--points", "3", "--no-stability")
    assert r.returncode == 0 and "speed map [" not in r.stderr
    r = gearbox("speedmap", "config1", "--case", "I", "--from", "50", "--to", "60",
                "--points", "3", "--no-stability", "--progress")
    assert r.returncode == 0 and "LTV speed map [" in r.stderr and "3/3" in r.stderr


def test_fmu_names_come_from_the_description(tmp_path):
    import re
    import zipfile

    from gearbox.fmi.build import build_fmu, model_identifier
    assert model_identifier() == "Gearbox"
    assert model_identifier("config2") == "Gearbox_config2"
    fmu = build_fmu(tmp_path, "examples/helical_pair.toml")
    assert fmu.name == "Gearbox_helical_pair.fmu"
    xml = zipfile.ZipFile(fmu).read("modelDescription.xml").decode()
    assert re.search(r'modelIdentifier="Gearbox_helical_pair"', xml)
