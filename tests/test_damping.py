"""Bearing dampers and Rayleigh support damping against closed forms: a damped 1-DOF bearing
mode (eigenvalue, free decay of the time stepper, forced response of the harmonic balance and
the bearing force), a 2-DOF non-proportionally damped shaft (characteristic quartic written out
by hand), Rayleigh ratios at two frequencies, and harmonic balance against exact periodic
shooting and the time steppers on a damped, parametrically excited train."""
import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import follow, pair_dict

from gearbox.core.errors import SpecError
from gearbox.core.fourier import FourierSeries
from gearbox.io.description_file import load
from gearbox.model.description import Bearing, SupportDamping
from gearbox.model.settings import ModelSettings, build
from gearbox.model.validation import transmission_from_dict
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.outputs import steady_outputs
from gearbox.solve.shooting import minimal_period, periodic_solution
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs

RIGID = 1e21            # Young's and shear modulus of a shaft that does not bend [Pa]
M_GEAR, J_GEAR = 2.0, 4e-3


def _bearing_pair(k=(2e8, 2e8), c=(300.0, 300.0), a=0.1, b=0.1, model="fe", cy=None, ky=None):
    """A spur pair at pressure angle 0 with its centre line along X: the line of action is Y,
    so each gear's X translation and theta_y tilt move no mesh. Rigid shafts; the pinion has
    explicit mass and diametral inertia; bearing 1 at z = -a, bearing 2 at z = +b from it."""
    d = pair_dict(pressure=0.0, a=a, b=b, model=model, damping=0.0)
    d["meshes"][0]["angle_deg"] = 0.0
    for s in d["shafts"]:
        s["youngs_modulus"] = s["shear_modulus"] = RIGID
        for kb, cb, brg in zip(k, c, s["bearings"]):
            brg["stiffness"] = [kb, kb if ky is None else ky, 1e9]
            brg["damping"] = [cb, cb if cy is None else cy, 0.0]
    d["gears"][0].update(mass=M_GEAR, diametral_inertia=J_GEAR, polar_inertia=2 * J_GEAR)
    return d


def _eigenvalues(system):
    """Eigenvalues of the first-order form of M q'' + C q' + K q = 0 (mean system)."""
    n = system.n_dof
    Minv = np.linalg.inv(system.M)
    A = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-Minv @ system.mean_stiffness(), -Minv @ system.mean_damping()]])
    return np.linalg.eigvals(A)


def _nearest(lams, target):
    return lams[np.argmin(np.abs(lams - target))]


# ---------------------------------------------------------------------------------------------
# 1 DOF: m x'' + 2 c x' + 2 k x = F
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["fe", "paper"])
def test_bearing_damped_translation_has_the_closed_form_eigenvalue(model):
    k, c = 2e8, 300.0
    system = build(transmission_from_dict(_bearing_pair(k=(k, k), c=(c, c), model=model)))
    w = math.sqrt(2 * k / M_GEAR)
    zeta = 2 * c / (2 * math.sqrt(2 * k * M_GEAR))
    want = complex(-zeta * w, w * math.sqrt(1 - zeta ** 2))
    got = _nearest(_eigenvalues(system), want)
    assert abs(got - want) < 1e-6 * w
    # the same damper in the Y direction acts through the line of action: the pinion's X mode
    # is the only one that keeps exactly that eigenvalue
    assert zeta == pytest.approx(-got.real / abs(got), rel=1e-6)


def test_free_decay_of_the_time_stepper_is_the_damped_oscillator():
    k, c = 2e8, 300.0
    system = build(transmission_from_dict(_bearing_pair(k=(k, k), c=(c, c))),
                   ModelSettings(model="LTI"))
    i = system.dof_index("pinion.x")
    q0 = np.zeros(system.n_dof)
    q0[i] = 1e-6
    w = math.sqrt(2 * k / M_GEAR)
    zeta = c / math.sqrt(2 * k * M_GEAR)
    wd = w * math.sqrt(1 - zeta ** 2)
    times = np.linspace(0.0, 8 * 2 * math.pi / w, 161)[1:]
    want = q0[i] * np.exp(-zeta * w * times) * (np.cos(wd * times)
                                                 + zeta / math.sqrt(1 - zeta ** 2)
                                                 * np.sin(wd * times))
    for method, opts in (("fast", {}), ("rk45", {"rtol": 1e-10})):
        stepper = create_stepper(system, method, q0=q0, **opts)
        got = []
        for t in times:
            stepper.advance(t, StepInputs(10.0))
            got.append(stepper.q[i])
        assert np.max(np.abs(np.array(got) - want)) < 1e-6 * q0[i], method
    # the decay is the damper's: after 8 periods the envelope has fallen by exp(-zeta w t)
    assert want[-1] / q0[i] == pytest.approx(math.exp(-zeta * w * times[-1]), rel=1e-3)


def test_harmonic_balance_forced_response_and_bearing_force_are_the_closed_form():
    k, c = 2e8, 300.0
    tx = transmission_from_dict(_bearing_pair(k=(k, k), c=(c, c)))
    system = build(tx, ModelSettings(model="LTI"))
    N = system.period_revs
    w_n = math.sqrt(2 * k / M_GEAR)
    # the force at the first harmonic of the period, at the natural frequency: resonance,
    # where only the damping holds the response
    f_ref = w_n / (2 * math.pi) * N
    F = 100.0
    ext = {"pinion.x": FourierSeries(np.array([1]), np.array([F / 2]), N)}
    st = hb.solve(system, f_ref, [0, 1], external_force=ext)
    w = 2 * math.pi * f_ref / N
    X = (F / 2) / (2 * k - M_GEAR * w ** 2 + 2j * c * w)
    i = system.dof_index("pinion.x")
    assert st.Q[i, 1] == pytest.approx(X, rel=1e-9)
    assert abs(X) == pytest.approx(F / 2 / (2 * c * w), rel=1e-9)
    # each bearing carries its spring and its damper force: (k + i w c) X; to 1e-6, the
    # rounding of condensing a rigid shaft (1e17 N/m against 1e8 N/m bearings) onto the gear
    oh = steady_outputs(tx, system, st, ["s1.bearing0.force_x", "s1.bearing1.force_x"])
    for row in oh.Y:
        assert row[list(oh.orders).index(1)] == pytest.approx((k + 1j * w * c) * X, rel=1e-6)


# ---------------------------------------------------------------------------------------------
# 2 DOF: x and theta_y of a rigid shaft on two different dampers
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["fe", "paper"])
def test_non_proportional_bearing_damping_gives_the_roots_of_the_quartic(model):
    (k1, k2), (c1, c2), a, b = (1e8, 4e8), (800.0, 50.0), 0.06, 0.14
    system = build(transmission_from_dict(_bearing_pair(k=(k1, k2), c=(c1, c2), a=a, b=b,
                                                        model=model)))
    # bearing displacements u1 = x - a theta_y, u2 = x + b theta_y (theta x u, u = (0, 0, z))
    K11, K12, K22 = k1 + k2, -k1 * a + k2 * b, k1 * a * a + k2 * b * b
    C11, C12, C22 = c1 + c2, -c1 * a + c2 * b, c1 * a * a + c2 * b * b
    # det [[m s^2 + C11 s + K11, C12 s + K12], [C12 s + K12, J s^2 + C22 s + K22]] = 0
    quartic = np.polysub(np.polymul([M_GEAR, C11, K11], [J_GEAR, C22, K22]),
                         np.polymul([C12, K12], [C12, K12]))
    roots = np.roots(quartic)
    lams = _eigenvalues(system)
    for r in roots[roots.imag > 0]:
        assert abs(_nearest(lams, r) - r) < 1e-6 * abs(r), (model, r)
    # the damping is not proportional: C is not a combination of M and K on these two DOFs,
    # so each mode's decay differs from what either matrix alone would give
    z = -roots[roots.imag > 0].real / np.abs(roots[roots.imag > 0])
    assert abs(z[0] - z[1]) > 0.1 * max(z)


# ---------------------------------------------------------------------------------------------
# Rayleigh damping of the support
# ---------------------------------------------------------------------------------------------
def test_rayleigh_coefficients_from_two_ratios():
    sd = SupportDamping.from_ratios([0.02, 0.05], [100.0, 2000.0])
    w1, w2 = 2 * math.pi * 100.0, 2 * math.pi * 2000.0
    # zeta = alpha / (2 w) + beta w / 2 at both frequencies, solved by Cramer's rule
    det = (1 / (2 * w1)) * (w2 / 2) - (w1 / 2) * (1 / (2 * w2))
    assert sd.alpha == pytest.approx((0.02 * w2 / 2 - w1 / 2 * 0.05) / det, rel=1e-12)
    assert sd.beta == pytest.approx((1 / (2 * w1) * 0.05 - 0.02 / (2 * w2)) / det, rel=1e-12)
    assert sd.ratio(100.0) == pytest.approx(0.02, rel=1e-12)
    assert sd.ratio(2000.0) == pytest.approx(0.05, rel=1e-12)


def test_rayleigh_support_damping_gives_the_stated_ratios_and_leaves_rotation_free():
    k = 2e8
    # bearings rigid along Y, the line of action: the torsion mode strains the mesh alone
    d = _bearing_pair(k=(k, k), c=(0.0, 0.0), ky=1e14)
    d["meshes"][0]["damping"] = 0.0
    f_x = math.sqrt(2 * k / M_GEAR) / (2 * math.pi)
    d["support_damping"] = {"ratios": [0.02, 0.05], "frequencies_hz": [f_x, 3 * f_x]}
    tx = transmission_from_dict(d)
    system = build(tx)
    lams = _eigenvalues(system)
    w = 2 * math.pi * f_x
    lam = _nearest(lams, complex(-0.02 * w, w))
    # a mode whose strain is all in the support gets the stated ratio at the stated frequency
    assert -lam.real / abs(lam) == pytest.approx(0.02, rel=1e-6)
    assert abs(lam) == pytest.approx(w, rel=1e-6)
    # the train's free rotation stays undamped: a double zero eigenvalue
    assert np.sum(np.abs(lams) < 1e-6 * w) == 2
    # a mode that strains only the mesh (torsion, no shaft torsion) gets the alpha term alone
    K, M = system.mean_stiffness(), system.M
    tors = [system.dof_index("pinion.theta_z"), system.dof_index("wheel.theta_z")]
    w2 = np.linalg.eigvals(np.linalg.solve(M[np.ix_(tors, tors)], K[np.ix_(tors, tors)]))
    w_t = math.sqrt(float(np.max(w2.real)))
    lam_t = _nearest(lams, complex(0.0, w_t))
    sd = tx.support_damping
    assert -lam_t.real / abs(lam_t) == pytest.approx(sd.alpha / (2 * w_t), rel=1e-4)


def test_damping_fields_are_validated_with_field_rule_and_value():
    d = _bearing_pair()
    d["shafts"][0]["bearings"][0]["damping"] = [10.0, -1.0, 0.0]
    d["shafts"][1]["bearings"][1]["stiffness"] = [1e8, 1e8, 0.0]
    d["shafts"][1]["bearings"][1]["damping"] = [0.0, 0.0, 5.0]
    d["support_damping"] = {"ratios": [0.01, 0.5], "frequencies_hz": [100.0, 200.0]}
    with pytest.raises(SpecError) as err:
        transmission_from_dict(d)
    text = str(err.value)
    assert "shafts[0].bearings[0].damping: must be 3 finite numbers in [0, 1e+09]" in text
    assert "shafts[1].bearings[1].damping: a damper needs the bearing's stiffness" in text
    assert "support_damping.ratios: give a negative Rayleigh coefficient" in text
    d2 = _bearing_pair()
    d2["support_damping"] = {"alpha": 1.0, "ratios": [0.01, 0.01]}
    with pytest.raises(SpecError, match="give alpha and beta, or ratios and frequencies_hz"):
        transmission_from_dict(d2)


# ---------------------------------------------------------------------------------------------
# the LTV solvers on a damped train
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def damped_config1():
    """Configuration 1 with bearing dampers (different per direction) and Rayleigh damping."""
    tx = load("config1")
    shafts = tuple(replace(s, bearings=tuple(Bearing(b.position, b.stiffness, (2e3, 5e2, 0.0))
                                             for b in s.bearings)) for s in tx.shafts)
    return replace(tx, shafts=shafts,
                   support_damping=SupportDamping.from_ratios([0.01, 0.02], [500.0, 5000.0]))


def test_harmonic_balance_equals_exact_shooting_with_support_damping(damped_config1):
    system = build(damped_config1, ModelSettings(case="I", damping=1e-5))
    assert system.C_support is not None
    f = 120.0
    shot = periodic_solution(system, f)
    st = hb.solve(system, f, list(range(0, 120 * system.period_revs + 1, system.period_revs)))
    t = np.linspace(0, shot.period, 24, endpoint=False)
    _, q = st.time_history(t)
    dynamic = np.abs(q - st.Q[:, :1].real).max()
    err = np.abs(shot.time_history(t) - q).max() / dynamic
    assert err < 1e-9
    # and the support damping is in it: without it the response differs by 3e-3 of its
    # dynamic part here, six orders above the agreement
    bare = hb.solve(build(load("config1"), ModelSettings(case="I", damping=1e-5)), f,
                    st.harmonics)
    _, q_bare = bare.time_history(t)
    assert np.abs(q_bare - q).max() > 1e-3 * dynamic


def test_time_stepper_from_the_steady_state_stays_on_it_with_support_damping(damped_config1):
    system = build(damped_config1, ModelSettings(case="I", damping=1e-5))
    f = 120.0
    st = hb.solve(system, f, list(range(0, 120 * system.period_revs + 1, system.period_revs)))
    P = minimal_period(system, f)
    times = np.linspace(P / 40, 4 * P, 160)
    _, ref = st.time_history(times)
    i = system.dof_index("pinion.y")
    for method, opts in (("fast", {}), ("rk45", {"rtol": 1e-10})):
        got = follow(system, st, method, times, **opts)[i]
        err = np.sqrt(np.mean((got - ref[i]) ** 2))
        assert err < 1e-4 * st.rms("pinion.y"), method


def test_floquet_scan_equals_exact_multipliers_with_support_damping(damped_config1):
    """The collocation Floquet scan (the speed maps' stability flags) against DOP853 shooting
    of the monodromy, both on the damped train: the bearing dampers couple modes that no mesh
    deflects to those it does, which the scan must keep."""
    from gearbox.solve.shooting import floquet_multipliers
    from gearbox.solve.stability import FloquetScanner

    system = build(damped_config1, ModelSettings(case="I", damping=1e-5))
    scanner = FloquetScanner(system)
    n_rigid = 1                        # the train's free rotation: multiplier 1, twice
    for f in (24.0, 48.5, 120.0):
        exact = np.sort(np.abs(floquet_multipliers(system, f)))[::-1]
        got = np.abs(scanner.multipliers(f))
        got = np.sort(np.delete(got, np.argsort(np.abs(got - 1.0))[:2 * n_rigid]))[::-1]
        # every elastic mode is damped (the scan's rigid pair aside), and 48.5 Hz lies in the
        # principal parametric tongue, which these dampers do not close
        assert (exact[0] > 1.0) == (f == 48.5), f
        assert np.allclose(got[:12], exact[:12], atol=1e-6), f
