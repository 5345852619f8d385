"""Named outputs (DOFs, DTE, mesh force, bearing forces), order tracks and contact loss,
against closed forms and second evaluations."""
import subprocess
import sys

import numpy as np
import pytest
from conftest import pair_dict

from gearbox.core.errors import SpecError
from gearbox.core.fourier import FourierSeries
from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings, build
from gearbox.model.validation import transmission_from_dict
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.outputs import (bearing_force_rows, define_outputs, output_harmonics,
                                   output_names, steady_outputs, unloading)
from gearbox.solve.speed_map import speed_map, speed_map_of_system, steady_state

CLI = [sys.executable, "-m", "gearbox.cli"]
CASE = ModelSettings(case="I")


@pytest.fixture(scope="module")
def config1():
    tx = load("config1")
    return tx, build(tx, CASE)


@pytest.fixture(scope="module")
def helical():
    tx = load("examples/helical_pair.toml")
    return tx, build(tx, ModelSettings())


def test_mesh_force_and_dte_harmonics_equal_the_time_domain_formula(config1):
    tx, system = config1
    st = steady_state(tx, CASE, 200.0, system=system)
    oh = steady_outputs(tx, system, st, ["mesh.dte", "mesh.force", "pinion.y"])
    t, y = oh.time_history(points_per_period=3000)
    _, q = st.time_history(t)
    _, v = st.time_history(t, derivative=1)
    m = system.meshes[0]
    th = 2 * np.pi * st.speed_hz * t
    dte = m.W[0] @ q - m.ste(th)
    force = (m.a0(th) * dte + m.a1(th) * (m.W[1] @ q)
             + m.damping * (m.a0(th) * (m.W[0] @ v) + m.a1(th) * (m.W[1] @ v)))
    assert np.max(np.abs(y[0] - dte)) < 1e-10 * np.max(np.abs(dte))
    assert np.max(np.abs(y[1] - force)) < 1e-10 * np.max(np.abs(force))
    assert oh.rms("pinion.y") == pytest.approx(st.rms("pinion.y"), rel=1e-13)


def _static(tx, system, dof, F):
    """Steady state under a constant force at one DOF and no mesh excitation."""
    N = system.period_revs
    quiet = build(tx, ModelSettings(model="LTI"))   # constant excitation: STE zero
    st = hb.solve(quiet, 10.0, [0], external_force={dof: FourierSeries.constant(F, N)})
    return quiet, st


@pytest.mark.parametrize("model", ["fe", "paper"])
def test_bearing_forces_of_a_static_load_are_the_support_reaction(model):
    tx = transmission_from_dict(pair_dict(model=model, a=0.07, b=0.13))
    system = build(tx)
    F = 1000.0
    quiet, st = _static(tx, system, "pinion.y", F)
    names = [n for n in output_names(tx, quiet) if ".bearing" in n]
    oh = steady_outputs(tx, quiet, st, names)
    force = {n: oh.mean(n) for n in names}
    # the whole train: every bearing together holds the applied load
    for axis, want in (("x", 0.0), ("y", F), ("z", 0.0)):
        got = sum(v for n, v in force.items() if n.endswith(axis))
        assert got == pytest.approx(want, abs=1e-8 * F)
    # each shaft: its bearings hold the support reaction K_sb q of its gear
    q0 = st.Q[:, 0].real
    for shaft, gear in (("s1", "pinion"), ("s2", "wheel")):
        i = system.dof_names.index(f"{gear}.x")
        P = system.K_support[i:i + 3] @ q0
        for k, axis in enumerate("xyz"):
            got = force[f"{shaft}.bearing0.force_{axis}"] + force[f"{shaft}.bearing1.force_{axis}"]
            assert got == pytest.approx(P[k], abs=1e-9 * F)


def test_paper_shaft_splits_a_radial_load_by_the_lever_rule():
    # a gear at a from bearing 1, b from bearing 2, pure radial displacement (no rocking):
    # the reactions are P b/(a+b) and P a/(a+b)
    a, b = 0.05, 0.15
    tx = transmission_from_dict(pair_dict(model="paper", a=a, b=b))
    system = build(tx)
    rows = bearing_force_rows(tx, tx.shafts[0])
    i = system.dof_names.index("pinion.y")
    q = np.zeros(system.n_dof)
    P_y = system.K_support[i] @ np.eye(system.n_dof)[i]
    M_x = system.K_support[i - 1 + 3] @ np.eye(system.n_dof)[i]   # theta_x coupling
    q[i] = 1.0
    R1, R2 = rows[0] @ q, rows[1] @ q
    assert R1[1] + R2[1] == pytest.approx(P_y)
    assert R1[1] == pytest.approx((b * P_y + M_x) / (a + b))
    assert a * R1[1] - b * R2[1] == pytest.approx(M_x)


def test_speed_map_outputs_equal_steady_states_and_dof_rms_equals_response_rms(config1):
    tx, system = config1
    names = ["pinion.y", "mesh.dte", "mesh.force", "input.bearing0.force_y"]
    speeds = np.array([40.0, 300.0, 900.0])
    r = speed_map(tx, CASE, speeds, names, stability=False, system=system)
    H = r.harmonic_sets[0]
    old = hb.response_rms(system, speeds, H, "pinion.y")
    assert np.allclose(r.rms_of("pinion.y"), old, rtol=1e-10)
    for j, f in enumerate(speeds):
        oh = output_harmonics(hb.solve(system, f, H), define_outputs(tx, system, names))
        assert np.allclose(r.rms[j], oh.rms(), rtol=1e-9)
        # order tracks are the harmonic-balance coefficients: sqrt(2) |Y_k|
        for lab, k in zip(r.order_labels, r.order_base):
            for i, n in enumerate(names):
                want = np.sqrt(2) * abs(oh.Y[i, oh.orders == k][0]) if k in oh.orders else 0.0
                assert r.order_track(n, lab)[j] == pytest.approx(want, rel=1e-9, abs=1e-30)


def test_order_tracks_of_every_order_sum_to_the_rms(config1):
    tx, system = config1
    speeds = np.array([120.0, 700.0])
    st = hb.solve(system, 120.0, hb.HarmonicSet.from_orders(
        speed_map(tx, CASE, speeds[:1], "mesh.force", stability=False,
                  system=system).harmonic_sets[0]))
    every = steady_outputs(tx, system, st, ["mesh.force"]).orders[1:]
    r = speed_map(tx, CASE, speeds, ["mesh.force", "pinion.y"], stability=False, system=system,
                  tracked=[(f"k{k}", int(k)) for k in every])
    total = np.sqrt(np.sum(r.order_rms ** 2, axis=2))
    assert np.allclose(total, r.rms, rtol=1e-12)


def test_named_orders_are_mesh_and_shaft_orders(config1):
    tx, system = config1
    r = speed_map(tx, CASE, [100.0], "mesh.force", stability=False, system=system)
    per_rev = dict(zip(r.order_labels, r.orders_per_rev))
    assert per_rev["1x mesh"] == pytest.approx(27.0)
    assert per_rev["2x mesh"] == pytest.approx(54.0)
    assert per_rev["1x pinion"] == pytest.approx(1.0)
    assert per_rev["1x gear"] == pytest.approx(27.0 / 34.0)


def test_contact_loss_is_the_sign_change_of_the_contact_force(helical):
    tx, system = helical
    out = define_outputs(tx, system, ["mesh.force"])[0]
    W = out.static_load
    # the static load is the mean STE force a0 e: K Gamma_mean delta_s plus the relief's share
    # (docs/excitation.md, "Load"; delta_s = 4 um, relief 5 um)
    k = system.meshes[0].a0.mean
    assert k * 4e-6 < W < k * 9e-6
    for f, lost in ((1033.0, True), (300.0, False)):
        st = steady_state(tx, ModelSettings(), f, system=system)
        oh = output_harmonics(st, (out,))
        t, y = oh.time_history(points_per_period=40_000)
        brute = -np.min(np.sign(W) * y[0])
        got = unloading(oh.Y, oh.orders, W)[0]
        # exact where contact is lost, an upper bound below the load
        assert got == pytest.approx(brute, rel=1e-3) if lost else brute <= got <= abs(W)
        assert (brute > abs(W)) == lost
        assert (out.name in oh.contact_loss()) == lost


def test_unknown_output_names_are_reported_with_the_known_ones(config1):
    tx, system = config1
    with pytest.raises(SpecError) as err:
        define_outputs(tx, system, ["pinion.y", "mesh.dtee"])
    text = str(err.value)
    assert "mesh.dtee" in text and "input.bearing0.force_x" in text


def gearbox(*args):
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True,
                          timeout=300)


def test_cli_outputs_csv_units_and_paths_checked_first(tmp_path):
    csv = tmp_path / "map.csv"
    r = gearbox("speedmap", "config1", "--case", "I", "--from", "50", "--to", "200",
                "--points", "3", "--out", "pinion.y,mesh.force,input.bearing1.force_y",
                "--csv", csv)
    assert r.returncode == 0, r.stderr
    assert "mesh.force: peak r.m.s." in r.stdout and " N at " in r.stdout
    head, *rows = csv.read_text().splitlines()
    cols = head.split(",")
    assert cols[:2] == ["speed [Hz]", "speed [rpm]"]
    assert "LTV.mesh.force.rms [N]" in cols and "LTV.pinion.y.rms [m]" in cols
    stable = [row.split(",")[cols.index("LTV.stable [1/0]")] for row in rows]
    assert set(stable) <= {"0", "1"}
    # geometric spacing by default (the map is drawn on a log axis)
    speeds = [float(row.split(",")[0]) for row in rows]
    assert speeds == pytest.approx([50.0, 100.0, 200.0])
    r = gearbox("speedmap", "config1", "--out", "mesh.dtee")
    assert r.returncode == 2 and "mesh.dtee" in r.stderr and "Traceback" not in r.stderr
    r = gearbox("response", "config1", "--speed", "100", "--plot", "/nonexistent/x.png")
    assert r.returncode == 2 and "folder does not exist" in r.stderr
    r = gearbox("speedmap", "config1", "--json", tmp_path)
    assert r.returncode == 2 and "is a folder" in r.stderr


def test_an_ste_of_zero_mean_carries_no_static_load():
    # case III: e only at the mesh order, Gamma periodic: a0 e has a small mean from their
    # correlation, which is no load; contact loss is then not judged
    tx = load("config1")
    system = build(tx, ModelSettings(case="III"))
    out = define_outputs(tx, system, ["mesh.force"])[0]
    assert (system.meshes[0].a0 * system.meshes[0].ste).mean != 0
    assert out.static_load == 0.0


def test_a_logged_map_of_outputs_replays_bit_for_bit(tmp_path):
    log = tmp_path / "map.mcap"
    r = gearbox("speedmap", "config1", "--case", "I", "--from", "50", "--to", "200",
                "--points", "3", "--no-stability", "--out", "mesh.force,input.bearing0.force_y",
                "--log", log)
    assert r.returncode == 0, r.stderr
    r = gearbox("replay", log)
    assert r.returncode == 0, r.stdout + r.stderr


def test_unloading_of_orders_with_a_common_divisor_samples_one_repetition():
    """Orders that share a divisor g (mesh orders in base orders) repeat g times over the
    period: the minimum over n_t / g points of one repetition equals the minimum over the n_t
    points of the whole period (the same sample phases), computed here without the shortcut."""
    rng = np.random.default_rng(3)
    for g, n_orders in ((918, 6), (27, 40), (1, 9)):
        orders = np.arange(n_orders + 1) * g
        Y = np.zeros((3, orders.size), dtype=complex)
        Y[:, 0] = [100.0, -100.0, 5.0]
        Y[:, 1:] = (rng.normal(size=(3, n_orders)) + 1j * rng.normal(size=(3, n_orders))) * 20
        W = 100.0
        n_t = max(256, 16 * int(orders.max()))
        spec = np.zeros((3, n_t // 2 + 1), dtype=complex)
        spec[:, orders] = Y
        y = np.fft.irfft(spec, n=n_t, axis=1) * n_t
        assert np.allclose(unloading(Y, orders, W), -np.min(y, axis=1), rtol=1e-12)
