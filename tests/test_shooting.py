"""Shooting: exact periodic solution and Floquet multipliers (paper §5; docs/model.md §5).

Tiers: cross-method (complete-set harmonic balance vs shooting, <= 1e-6 relative, on a 12-DOF pair
with a rigid mode, time-varying mesh stiffness and STE), analytic (Mathieu first instability
tongue 2 w_n +- eps w_n / 2 and its growth rate), bad input.
"""
from __future__ import annotations

import numpy as np
import pytest
from periodic_cases import gear_pair, oscillator

from gearbox import SolverError, SpecError
from gearbox.core.fourier import FourierSeries
from gearbox.solve import harmonic_balance as hb
from gearbox.solve import shooting as sh


def _compare(system, speed_hz, harmonics, **kw):
    st = hb.solve(system, speed_hz, harmonics, **kw)
    shot = sh.periodic_solution(system, speed_hz, **kw)
    t = np.linspace(0, shot.period, 24, endpoint=False)
    _, q_hb = st.time_history(t)
    _, v_hb = st.time_history(np.zeros(1), derivative=1)
    dynamic = np.abs(q_hb - st.Q[:, :1].real).max()
    err_q = np.abs(shot.time_history(t) - q_hb).max() / dynamic
    err_v = np.abs(shot.v0 - v_hb[:, 0]).max() / np.abs(st.velocity).max()
    return st, shot, err_q, err_v


@pytest.fixture(scope="module")
def mesh_only_pair():
    return gear_pair(contact_variation=0.2)


@pytest.mark.parametrize("speed_hz", [40.0, 95.0, 163.0])
def test_complete_harmonic_balance_agrees_with_shooting(mesh_only_pair, speed_hz):
    system, info = mesh_only_pair
    H = hb.HarmonicSet.complete(30 * info["mesh"], info["mesh"])      # complete in mesh orders
    st, shot, err_q, err_v = _compare(system, speed_hz, H)
    assert shot.period == pytest.approx(1.0 / (speed_hz * 4))        # one mesh cycle (Z1 = 4)
    assert st.error_estimate < 1e-9
    assert err_q < 1e-6 and err_v < 1e-6
    assert shot.stable


@pytest.mark.slow
def test_shaft_order_excitation_full_period_agrees():
    """Shaft-order stiffness and STE: minimal period is the common period (3 pinion revs)."""
    system, info = gear_pair(contact_variation=0.15, shaft_variation=0.05, ste_shaft=3e-7)
    assert sh.minimal_period(system, 210.0) == pytest.approx(3 / 210.0)
    st, shot, err_q, err_v = _compare(system, 210.0, hb.HarmonicSet.complete(200))
    assert err_q < 1e-6 and err_v < 1e-6


def test_external_torque_on_rigid_mode_agrees():
    system, info = gear_pair(contact_variation=0.1)
    torque = {"gear.theta_z": FourierSeries.from_cosines([(12, 0.05, 0.4)], 3)}
    H = hb.HarmonicSet.complete(30 * 12, 12)
    st, shot, err_q, err_v = _compare(system, 120.0, H, external_force=torque)
    assert err_q < 1e-6 and err_v < 1e-6
    with pytest.raises(SolverError, match="rigid"):
        sh.periodic_solution(system, 120.0,
                             external_force={"gear.theta_z": FourierSeries.constant(0.1, 3)})


# ---- Mathieu tongue ---------------------------------------------------------------------------
EPS, ZETA, WN = 0.2, 0.005, 100.0      # k(t) = k (1 + eps cos W t), zeta = c_d w_n / 2


def _mathieu():
    return oscillator(stiffness=WN ** 2, modulation=EPS, damping=2 * ZETA / WN)[0]


@pytest.mark.parametrize("offset", [-0.7, 0.0, 0.7])
def test_mathieu_unstable_inside_first_tongue(offset):
    W = 2 * WN + offset * EPS * WN / 2                    # parametric angular frequency [rad/s]
    mu = sh.floquet_multipliers(_mathieu(), W / (2 * np.pi))
    assert np.abs(mu).max() > 1.0
    if offset == 0.0:
        # first-order growth rate at the tongue centre: (eps/4 - zeta) w_n per unit time
        T = 2 * np.pi / W
        expected = np.exp((EPS / 4 - ZETA) * WN * T)
        assert abs(np.abs(mu).max() / expected - 1) < 0.02


@pytest.mark.parametrize("offset", [-1.4, 1.4, -4.0, 4.0])
def test_mathieu_stable_outside_first_tongue(offset):
    W = 2 * WN + offset * EPS * WN / 2
    mu = sh.floquet_multipliers(_mathieu(), W / (2 * np.pi))
    assert np.abs(mu).max() < 1.0
    # Liouville: det Phi = exp(-integral of c(t)/m) = exp(-2 zeta w_n T), modulation averages out
    T = 2 * np.pi / W
    assert np.prod(np.abs(mu)) == pytest.approx(np.exp(-2 * ZETA * WN * T), rel=1e-8)


def test_periodic_solution_reports_instability():
    system, force = oscillator(stiffness=WN ** 2, modulation=EPS, damping=2 * ZETA / WN)
    shot = sh.periodic_solution(system, 2 * WN / (2 * np.pi), external_force=force)
    assert not shot.stable and shot.max_multiplier > 1.0
    # the (unstable) periodic solution still satisfies the harmonic balance
    st = hb.solve(system, 2 * WN / (2 * np.pi), hb.HarmonicSet.complete(40), external_force=force)
    assert np.abs(shot.q0 - st.time_history(np.zeros(1))[1][:, 0]).max() < 1e-7 * np.abs(st.Q).max()


# ---- bad input --------------------------------------------------------------------------------
def test_bad_input_raises(mesh_only_pair):
    system, info = mesh_only_pair
    for speed in (0.0, -1.0, np.inf):
        with pytest.raises(SpecError, match="speed_hz"):
            sh.periodic_solution(system, speed)
        with pytest.raises(SpecError, match="speed_hz"):
            sh.floquet_multipliers(system, speed)
    with pytest.raises(SpecError, match="period"):
        sh.periodic_solution(system, 10.0, period=-1.0)
    with pytest.raises(SpecError, match="external_force"):
        sh.periodic_solution(system, 10.0, external_force={99: FourierSeries.constant(0.0, 3)})


# ---- paper configuration 1 (examples/config1.toml through gearbox.model.assembly) -------------------
@pytest.mark.parametrize("speed_hz", [30.0, 53.5])
def test_config1_case_I_harmonic_balance_agrees_with_shooting(speed_hz):
    """27/34 pair, Table 5 case I (mesh-order Gamma and STE): minimal period one mesh cycle."""
    from gearbox.excitation import functions as ex
    from gearbox.excitation.paper_cases import paper_case
    from gearbox.io.description_file import load
    from gearbox.model.assembly import build_system, mesh_base_orders
    from gearbox.model.settings import mesh_kinematics

    tx = load("config1")
    mesh = tx.meshes[0]
    kin = mesh_kinematics(tx, mesh)
    f = ex.mesh_functions(paper_case("I", kin), kin)
    system = build_system(tx, {mesh.name: (f.contact_length, f.offset, f.ste)})
    orders = mesh_base_orders(tx)[mesh.name]
    assert hb.prepare(system).n_rigid == 1
    H = hb.HarmonicSet.complete(40 * orders["mesh"], orders["mesh"])
    st, shot, err_q, err_v = _compare(system, speed_hz, H)
    assert shot.period == pytest.approx(1.0 / (27 * speed_hz))
    assert err_q < 1e-6 and err_v < 1e-6
