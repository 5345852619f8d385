"""The gyroscopic term Omega G1 q' in the time-varying solvers: a spinning disc's forced tilt
against its closed form, the gears' G1 against the rotor model's, and harmonic balance against
exact shooting, both time steppers, the Floquet scan and the speed map on a spinning helical
pair."""
import math

import numpy as np
import pytest
from conftest import follow, pair_dict

from gearbox.core.fourier import FourierSeries
from gearbox.io.description_file import load
from gearbox.model.assembly import assemble_gyroscopic
from gearbox.model.rotor import build_rotor
from gearbox.model.settings import ModelSettings, build
from gearbox.model.system import LTVSystem
from gearbox.model.validation import transmission_from_dict
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.shooting import floquet_multipliers, minimal_period, periodic_solution
from gearbox.solve.speed_map import speed_map_of_system
from gearbox.solve.stability import FloquetScanner
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs

M_, JD, JP, KT, KR, CR = 3.0, 2e-3, 4e-3, 1e8, 2e3, 0.05


def _disc(period_revs=1):
    """One disc (6 DOF) on springs: tilt stiffness KR and damping CR about X and Y, free spin."""
    names = tuple(f"disc.{d}" for d in ("x", "y", "z", "theta_x", "theta_y", "theta_z"))
    G = np.zeros((6, 6))
    G[3, 4], G[4, 3] = JP, -JP
    return LTVSystem(dof_names=names, M=np.diag([M_, M_, M_, JD, JD, JP]),
                     K_support=np.diag([KT, KT, KT, KR, KR, 0.0]),
                     C_support=np.diag([0.0, 0.0, 0.0, CR, CR, 0.0]), G1=G, meshes=(),
                     period_revs=period_revs, gear_names=("disc",), reference_gear="disc")


def test_forced_tilt_of_a_spinning_disc_is_the_closed_form():
    """J_d th_x'' + c th_x' + J_p W th_y' + k th_x = M_x cos(w t),
       J_d th_y'' + c th_y' - J_p W th_x' + k th_y = 0:  the gyroscopic couple turns an X
    moment into a Y tilt, 90 degrees out of phase, and splits the resonance."""
    system = _disc(period_revs=1)
    Mx = 5.0
    for f_spin, k in ((40.0, 1), (40.0, 3), (150.0, 1)):
        ext = {"disc.theta_x": FourierSeries(np.array([k]), np.array([Mx / 2]), 1)}
        st = hb.solve(system, f_spin, [0, k], external_force=ext)
        W, w = 2 * math.pi * f_spin, 2 * math.pi * f_spin * k
        a = KR - JD * w * w + 1j * w * CR
        g = 1j * w * W * JP
        # [[a, g], [-g, a]] [X, Y] = [Mx / 2, 0]
        X = a * (Mx / 2) / (a * a + g * g)
        Y = g * X / a
        i, j = system.dof_index("disc.theta_x"), system.dof_index("disc.theta_y")
        assert st.Q[i, 1] == pytest.approx(X, rel=1e-10)
        assert st.Q[j, 1] == pytest.approx(Y, rel=1e-10)
        assert abs(Y) > 0.05 * abs(X)                    # the coupling is not negligible here
    # without spin the Y tilt vanishes
    still = hb.solve(system, 1e-9, [0, 1], external_force=ext)
    assert abs(still.Q[j, 1]) < 1e-9 * abs(still.Q[i, 1])


def test_gear_gyroscopic_matrix_equals_the_rotor_model_one():
    tx = load("config1")
    G = assemble_gyroscopic(tx)
    rotor = build_rotor(tx)
    order = [rotor.dof_names.index(n) for n in build(tx).dof_names]
    assert np.array_equal(G, rotor.G1[np.ix_(order, order)])
    assert np.allclose(G, -G.T) and np.any(G)


@pytest.fixture(scope="module")
def spinning():
    """A helical pair (20 deg, module 2 mm, 27/34 teeth) on slender shafts, the paper's case I
    excitation: its mesh force tilts the gears, so their spin couples the two tilts (2-5 %
    of the tilt response at 200-400 Hz input)."""
    tx = transmission_from_dict(pair_dict(helix=20.0, shaft_d=0.025))
    on = build(tx, ModelSettings(case="I", gyroscopic=True))
    off = build(tx, ModelSettings(case="I"))
    assert on.has_gyroscopic and not off.has_gyroscopic
    return tx, on, off


F_HIGH = 200.0


def _set(system):
    mesh = 27 * system.period_revs                    # mesh order 1 in base orders
    return list(range(0, 80 * mesh + 1, mesh))


def test_harmonic_balance_equals_exact_shooting_with_the_gyroscopic_term(spinning):
    _, system, off = spinning
    shot = periodic_solution(system, F_HIGH)
    st = hb.solve(system, F_HIGH, _set(system))
    t = np.linspace(0, shot.period, 24, endpoint=False)
    _, q = st.time_history(t)
    dynamic = np.abs(q - st.Q[:, :1].real).max()
    assert np.abs(shot.time_history(t) - q).max() < 1e-9 * dynamic
    # the full Galerkin solve in physical coordinates agrees too
    full = hb.solve_full(system, F_HIGH, _set(system)[:8])
    part = hb.solve(system, F_HIGH, _set(system)[:8])
    assert np.abs(full.Q - part.Q).max() < 1e-9 * np.abs(part.Q).max()
    # and the gyroscopic term is in it: the tilts differ from the non-spinning model
    i = system.dof_index("pinion.theta_x")
    bare = hb.solve(off, F_HIGH, _set(system))
    assert np.abs(bare.Q[i] - st.Q[i]).max() > 1e-2 * np.abs(st.Q[i]).max()


def test_time_steppers_stay_on_the_gyroscopic_steady_state(spinning):
    _, system, _ = spinning
    st = hb.solve(system, F_HIGH, _set(system))
    P = minimal_period(system, F_HIGH)
    times = np.linspace(P / 40, 4 * P, 160)
    _, ref = st.time_history(times)
    for method, opts in (("fast", {}), ("rk45", {"rtol": 1e-10})):
        q = follow(system, st, method, times, **opts)
        for dof in ("pinion.y", "pinion.theta_x"):
            i = system.dof_index(dof)
            err = np.sqrt(np.mean((q[i] - ref[i]) ** 2))
            assert err < 1e-4 * st.rms(dof), (dof, method)


def test_floquet_scan_equals_exact_multipliers_with_the_gyroscopic_term(spinning):
    _, system, _ = spinning
    scanner = FloquetScanner(system)
    for f in (60.0, F_HIGH):
        exact = np.sort(np.abs(floquet_multipliers(system, f)))[::-1]
        got = np.abs(scanner.multipliers(f))
        got = np.sort(np.delete(got, np.argsort(np.abs(got - 1.0))[:2]))[::-1]   # rigid pair
        assert np.allclose(got[:12], exact[:12], atol=1e-6), f


def test_speed_map_with_the_gyroscopic_term_equals_single_solves(spinning):
    tx, system, _ = spinning
    speeds = np.array([100.0, 200.0, 400.0])
    H = _set(system)[:40]
    res = speed_map_of_system(system, speeds, H, ("pinion.theta_x", "pinion.y"),
                              stability=None, tx=tx)
    for k, f in enumerate(speeds):
        st = hb.solve(system, f, H)
        assert res.rms[k, 0] == pytest.approx(st.rms("pinion.theta_x"), rel=1e-9)
        assert res.rms[k, 1] == pytest.approx(st.rms("pinion.y"), rel=1e-9)


def test_fast_stepper_through_a_run_up_agrees_with_rk45_at_the_speed_of_the_moment(spinning):
    """A ramp 200 -> 220 Hz in 30 ms from rest: RK45 applies Omega(t) G1 at every instant; the
    fast stepper takes each step's mean speed to five digits. They agree about as closely as
    the two methods do without the gyroscopic term (measured on the same ramp: tilt 4.7e-5
    without, 6.1e-5 with; y 8.7e-6 without, 1.6e-5 with, of the largest value)."""
    _, system, _ = spinning
    n, dt = 300, 1e-4
    runs = {}
    for method, opts in (("fast", {}), ("rk45", {"rtol": 1e-9})):
        stepper = create_stepper(system, method, **opts)
        out = []
        for k in range(n):
            f0, f1 = 200.0 + 20.0 * k / n, 200.0 + 20.0 * (k + 1) / n
            stepper.advance((k + 1) * dt, StepInputs(f0, speed_hz_end=f1))
            out.append(stepper.q.copy())
        runs[method] = np.array(out)
    for dof, tol in (("pinion.theta_x", 1e-4), ("pinion.y", 3e-5)):
        i = system.dof_index(dof)
        ref = runs["rk45"][:, i]
        assert np.abs(runs["fast"][:, i] - ref).max() < tol * np.abs(ref).max(), dof
