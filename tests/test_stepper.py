"""Tests of the time steppers (gearbox.transient.stepper, gearbox.transient.integrators).

Tiers: analytic (closed forms of 1-DOF systems, energy of an undamped LTI step,
the rigid-mode acceleration), cross-method (the exponential "fast" method against scipy's DOP853
at tight tolerance on the 12-DOF LTV pair of tests/stepper_cases.py, with its observed order of
convergence), and the contract the FMU adapter relies on (communication steps, state
save/restore/serialize, input checks, speed ramps, divergence).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import linalg
from stepper_cases import gear_pair, one_dof

from gearbox.core.errors import SolverError, SpecError
from gearbox.core.fourier import FourierSeries
from gearbox.model.modal import modal_split
from gearbox.transient.integrators import CoefficientTable, expm
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs

ALL = ["fast", "rk45"]
TIGHT = {"fast": {}, "rk45": {"rtol": 1e-10}, "dop853": {"rtol": 1e-12}}


def run(stepper, times, inputs):
    """Advance over ``times`` (after the current t) with one inputs object or a list of them;
    returns displacements (len(times), n_dof)."""
    out = []
    for k, t in enumerate(times):
        stepper.advance(t, inputs[k] if isinstance(inputs, list) else inputs)
        out.append(stepper.q)
    return np.array(out)


def rel_rms(a, ref):
    return float(np.sqrt(np.mean((a - ref) ** 2) / np.mean(ref ** 2)))


def elastic(system, q):
    """q without its free-rotation part (which every method integrates exactly and which
    would dominate a norm): the deformation the mesh and shafts see."""
    split = modal_split(system.M, system.mean_stiffness())
    lam, Phi = split.omega2, split.shapes
    rigid = Phi[:, lam == 0]
    return q - (q @ system.M @ rigid) @ rigid.T


# ---------------------------------------------------------------------------------------------
# kernels
# ---------------------------------------------------------------------------------------------
def test_expm_matches_scipy():
    rng = np.random.default_rng(1)
    for scale in (0.1, 3.0, 40.0):
        X = rng.standard_normal((20, 20)) * scale / 4
        ref = linalg.expm(X)
        assert np.abs(expm(X) - ref).max() <= 1e-12 * np.abs(ref).max()


def test_coefficient_table_matches_fourier_series():
    system = gear_pair()
    table = CoefficientTable(system.meshes)
    m = system.meshes[0]
    for theta in (0.3, 17.0, 2.0e5 + 0.1):
        v = table.values(np.array([theta]))[0, 0]
        ref = [m.a0(theta), m.a1(theta), m.a2(theta), m.ste(theta),
               m.a0(theta) * m.ste(theta), m.a1(theta) * m.ste(theta)]
        # ulp(2e5 rad) ~ 3e-11 rad times orders up to ~250 rad/rad limits the large angle
        tol = 1e-12 if theta < 100 else 1e-7
        for got, want in zip(v, ref):
            assert abs(got - want) <= tol * max(abs(want), abs(ref[0]) * 1e-12, 1e-300)


def test_coefficient_table_with_many_orders_is_exact():
    """Above 200 orders the table evaluates by baby-step giant-step: same values."""
    from gearbox.model.system import MeshTerm
    rng = np.random.default_rng(5)
    k = np.unique(rng.integers(1, 9000, 400))
    f = FourierSeries(np.append(0, k), np.append(1.0, rng.normal(size=k.size) * 1e-2 * (1 + 1j)), 34)
    m = MeshTerm("m", np.zeros((2, 1)), f, f, f, f)
    table = CoefficientTable([m])
    assert table._bsgs is not None
    th = np.array([0.1, 3.0, 5e3])
    # 400 terms of 1e-2 with phases up to ~1e6 rad: rounding ~1e-11
    assert np.allclose(table.values(th)[:, 0, 0], f(th), rtol=0, atol=1e-10)


def test_shifted_evaluation_matches_fourier_series_on_case_iv():
    """The constant-speed path (factors exp(i nu d) of the node offsets kept, harmonics at one
    angle) against FourierSeries evaluated directly, on configuration 1 case IV (~2300 orders,
    baby-step giant-step): no approximation, only rounding of the phases."""
    from gearbox.io import description_file as description_io
    from gearbox.model import settings as model
    system = model.build(description_io.load("config1"), model.ModelSettings(case="IV"))
    table = CoefficientTable(system.meshes)
    assert table._bsgs is not None
    m = system.meshes[0]
    offsets = 2 * math.pi * 30.0 * np.array([[0.0, 0.2, 0.7, 1.0], [1.0, 1.2, 1.7, 2.0]]) * 5e-5
    factors = table.phase_factors(offsets)
    funcs = (m.a0, m.a1, m.a2, m.ste)
    for theta0 in (0.0, 0.4, 37.0, table.period_rad - 1e-3):
        got = table.values_shifted(theta0, factors)[:, :, 0, :4]
        for c, f in enumerate(funcs):
            want = f(theta0 + offsets)
            # phases nu theta up to ~5e4 rad carry ~1e-11 rad of rounding in either evaluation
            scale = np.abs(want).max()
            assert np.abs(got[..., c] - want).max() <= 1e-10 * scale, (theta0, c)


def test_modal_basis_of_pair_reproduces_table_2():
    """The hand-built pair is configuration 1; its modes must be Table 2's within ~1 %."""
    split = modal_split(gear_pair().M, gear_pair().mean_stiffness())
    lam, Phi = split.omega2, split.shapes
    f = np.sqrt(lam) / (2 * np.pi)
    table2 = [0, 656, 1072, 1127, 1350, 1445, 2252, 2268, 3367, 3392, 6150, 7745]
    assert f[0] == 0.0
    assert np.allclose(f[1:], table2[1:], rtol=0.01)


# ---------------------------------------------------------------------------------------------
# analytic
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ALL)
def test_undamped_free_vibration_phase_and_amplitude(method):
    m, k = 2.0, 8e5
    w = math.sqrt(k / m)
    q0, v0 = 1e-6, 3e-4
    st = create_stepper(one_dof(mass=m, k_mesh=k), method, q0=[q0], qdot0=[v0], **TIGHT[method])
    times = np.arange(1, 201) * 1e-3                    # 20 periods
    q = run(st, times, StepInputs(10.0))[:, 0]
    exact = q0 * np.cos(w * times) + v0 / w * np.sin(w * times)
    amp = math.hypot(q0, v0 / w)
    tol = 1e-11 if method == "fast" else 1e-7          # fast: the LTI part is exact
    assert np.abs(q - exact).max() <= tol * amp
    assert abs(st.qdot[0] - (-q0 * w * np.sin(w * 0.2) + v0 * np.cos(w * 0.2))) <= tol * amp * w


@pytest.mark.parametrize("method", ALL)
def test_energy_conservation_of_undamped_lti_step_response(method):
    """Torque step on both gears of the undamped LTI pair: E = T + V - tau . q is constant,
    although the free rotation accelerates (mean torque != 0)."""
    system = gear_pair(damping=0.0, variation=0.0, ste_amplitude=0.0)
    st = create_stepper(system, method, **TIGHT[method])
    tau = np.array([0.5, -0.2])
    iz = [system.dof_index("pinion.theta_z"), system.dof_index("gear.theta_z")]
    K = system.mean_stiffness()
    energies, kinetic = [], []
    for t in np.arange(1, 101) * 2e-4:
        st.advance(t, StepInputs(30.0, torque=tau))
        q, v = st.q, st.qdot
        kinetic.append(0.5 * v @ system.M @ v)
        energies.append(kinetic[-1] + 0.5 * q @ K @ q - tau @ q[iz])
    tol = 1e-9 if method == "fast" else 1e-6
    assert np.abs(energies).max() <= tol * max(kinetic)


@pytest.mark.parametrize("method", ["fast", pytest.param("rk45", marks=pytest.mark.slow)])
def test_forced_damped_steady_state_matches_receptance(method):
    m, k, cd = 1.0, 1e6, 1e-4                           # f_n = 159 Hz, zeta = 0.05
    E, order, speed = 2e-6, 5, 30.0                     # STE at 5 per rev: 150 Hz
    st = create_stepper(one_dof(mass=m, k_mesh=k, damping=cd, ste_terms=[(order, E, 0.4)]),
                        method, **TIGHT[method])
    run(st, np.arange(1, 451) * 1e-3, StepInputs(speed))   # transients decay as e^-22
    times = 0.45 + np.arange(1, 201) * 2.5e-4
    q = run(st, times, StepInputs(speed))[:, 0]
    w = 2 * np.pi * order * speed
    A = np.column_stack([np.cos(w * times), np.sin(w * times)])
    coef, *_ = np.linalg.lstsq(A, q, rcond=None)
    exact = abs(k * E / (k - m * w ** 2 + 1j * w * cd * k))
    tol = 1e-8 if method == "fast" else 1e-6
    assert abs(math.hypot(*coef) - exact) <= tol * exact
    assert np.abs(A @ coef - q).max() <= 10 * tol * exact    # nothing but the harmonic left


@pytest.mark.parametrize("method", ALL)
def test_rigid_rotation_accelerates_under_mean_torque(method):
    """The free rotation is orthogonal to every mesh (W phi0 = 0): eta0'' = phi0^T F exactly,
    on the full LTV pair."""
    system = gear_pair()
    split = modal_split(system.M, system.mean_stiffness())
    lam, Phi = split.omega2, split.shapes
    phi0 = Phi[:, 0]
    tau = np.array([0.4, 0.1])
    F = np.zeros(12)
    F[[system.dof_index("pinion.theta_z"), system.dof_index("gear.theta_z")]] = tau
    st = create_stepper(system, method, **TIGHT[method])
    run(st, np.arange(1, 101) * 1e-4, StepInputs(30.0, torque=tau))
    eta0 = phi0 @ system.M @ st.q
    assert eta0 == pytest.approx(0.5 * (phi0 @ F) * 0.01 ** 2, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# cross-method on the 12-DOF LTV pair
# ---------------------------------------------------------------------------------------------
PAIR_TIMES = np.arange(1, 301) * 1e-4                  # 30 ms at a 1e-4 s communication step
PAIR_Q0 = np.array([0, 2e-7, 0, 1e-6, 0, 1e-5, 0, -1e-7, 0, -2e-6, 0, 0])


@pytest.fixture(scope="module")
def pair_reference():
    system = gear_pair()
    st = create_stepper(system, "dop853", q0=PAIR_Q0, **TIGHT["dop853"])
    return system, run(st, PAIR_TIMES, StepInputs(30.0, torque=np.array([0.02, 0.0])))


@pytest.mark.parametrize("kernel", ["numpy", "c"])
def test_fast_agrees_with_dop853_on_ltv_pair(pair_reference, kernel):
    system, ref = pair_reference
    st = create_stepper(system, "fast", q0=PAIR_Q0, kernel=kernel)
    q = run(st, PAIR_TIMES, StepInputs(30.0, torque=np.array([0.02, 0.0])))
    assert st.steps == PAIR_TIMES.size                  # one sub-step per 1e-4 s at 30 Hz
    # measured 4.4e-6 (default order 6, h = 1e-4 s, transient included); FMU target 1e-3
    assert rel_rms(elastic(system, q), elastic(system, ref)) <= 2e-5
    rk = create_stepper(system, "rk45", q0=PAIR_Q0, rtol=1e-9)
    q = run(rk, PAIR_TIMES, StepInputs(30.0, torque=np.array([0.02, 0.0])))
    assert rel_rms(elastic(system, q), elastic(system, ref)) <= 5e-8     # measured 6e-9


@pytest.mark.parametrize("kernel", ["numpy", "c"])
@pytest.mark.parametrize("order", [2, 4, 6])
def test_fast_method_order_of_convergence(pair_reference, order, kernel):
    system, ref = pair_reference
    errors = []
    for h in (1e-4, 5e-5, 2.5e-5):
        st = create_stepper(system, "fast", q0=PAIR_Q0, order=order, max_step=h,
                            max_phase_step=1e9, kernel=kernel)
        q = run(st, PAIR_TIMES, StepInputs(30.0, torque=np.array([0.02, 0.0])))
        errors.append(rel_rms(elastic(system, q), elastic(system, ref)))
    observed = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(observed >= order - 0.3), (errors, observed)
    assert np.all(observed <= order + 1.0), (errors, observed)


@pytest.mark.parametrize("method", ["fast", "fast-numpy", "rk45"])
def test_speed_ramp_run_up_agrees_across_methods(method):
    """Run-up 10 -> 40 Hz in 2e-4 s communication steps, each a linear ramp."""
    system = gear_pair()
    grid = np.arange(0, 101) * 2e-4
    speed = lambda t: 10.0 + 30.0 * t / grid[-1]
    inputs = [StepInputs(speed(a), speed_hz_end=speed(b)) for a, b in zip(grid[:-1], grid[1:])]
    ref = run(create_stepper(system, "dop853", **TIGHT["dop853"]), grid[1:], inputs)
    options = {"rk45": {"rtol": 1e-9}, "fast-numpy": {"kernel": "numpy"}}.get(method, {})
    st = create_stepper(system, method.split("-")[0], **options)
    tol = {"fast": 2e-5, "fast-numpy": 2e-5, "rk45": 2e-8}[method]   # measured 4.0e-6, 1.9e-9
    assert rel_rms(elastic(system, run(st, grid[1:], inputs)), elastic(system, ref)) <= tol
    # theta = 2 pi * integral of the speed: 2 pi (10 t + 15 t^2 / T) at T
    assert st.theta == pytest.approx(2 * np.pi * (10.0 + 15.0) * grid[-1], rel=1e-14)


# ---------------------------------------------------------------------------------------------
# communication steps
# ---------------------------------------------------------------------------------------------
def test_fast_irregular_grid_aligned_to_internal_step_equals_one_long_advance():
    """With communication points on multiples of the internal step, the sub-steps are the same
    however the interval is cut: equal to rounding."""
    system = gear_pair()
    opts = {"max_step": 2.5e-5, "max_phase_step": 1e9}
    inp = StepInputs(30.0, torque=np.array([0.01, 0.0]))
    long = create_stepper(system, "fast", q0=PAIR_Q0, **opts)
    long.advance(0.01, inp)
    cuts = np.cumsum(np.tile([1, 4, 2, 7, 3, 3], 20)) * 2.5e-5
    irregular = create_stepper(system, "fast", q0=PAIR_Q0, **opts)
    run(irregular, np.append(cuts[cuts < 0.01 - 1e-12], 0.01), inp)
    assert irregular.steps == long.steps == 400
    assert np.abs(irregular.q - long.q).max() <= 1e-10 * np.abs(long.q).max()


@pytest.mark.parametrize("method", ALL)
def test_irregular_communication_steps_agree_with_one_long_advance(method):
    """Arbitrary step lengths: equal within the integrator's accuracy (fast: different
    sub-step lengths; rk45: different step sequences)."""
    system = gear_pair()
    inp = StepInputs(30.0, torque=np.array([0.01, 0.0]))
    opts = {"rtol": 1e-9} if method == "rk45" else {}
    long = create_stepper(system, method, q0=PAIR_Q0, **opts)
    long.advance(0.01, inp)
    rng = np.random.default_rng(7)
    cuts = np.cumsum(rng.uniform(1e-5, 3e-4, 200))
    irregular = create_stepper(system, method, q0=PAIR_Q0, **opts)
    run(irregular, np.append(cuts[cuts < 0.01 - 1e-6], 0.01), inp)
    assert np.abs(irregular.q - long.q).max() <= 1e-5 * np.abs(long.q).max()
    assert irregular.t == long.t == 0.01


# ---------------------------------------------------------------------------------------------
# state handling
# ---------------------------------------------------------------------------------------------
def _outputs_vector(st):
    o = st.outputs()
    return np.concatenate([[o.t, o.theta, o.speed_hz], o.displacement, o.velocity,
                           o.transmission_error, o.mesh_force])


@pytest.mark.parametrize("method", ALL)
def test_save_step_restore_step_is_bit_identical(method):
    system = gear_pair()
    st = create_stepper(system, method, q0=PAIR_Q0)
    run(st, np.arange(1, 11) * 1e-4, StepInputs(30.0))
    saved, blob = st.get_state(), st.serialize()
    at_save = _outputs_vector(st)
    rng = np.random.default_rng(3)
    inputs = [StepInputs(30.0 + k, torque=rng.normal(size=2) * 0.01, ste=rng.normal(size=1) * 1e-7,
                         ste_mode=("add", "replace")[k % 2], speed_hz_end=31.0 + k)
              for k in range(5)]
    times = 1e-3 + np.array([1e-4, 3e-4, 3.5e-4, 6e-4, 1e-3])

    def replay(stepper):
        rows = []
        for t, inp in zip(times, inputs):
            stepper.advance(t, inp)
            rows.append(_outputs_vector(stepper))
        return np.array(rows), stepper.steps, stepper.rhs_evaluations

    first = replay(st)
    st.set_state(saved)
    assert not np.array_equal(_outputs_vector(st), first[0][-1])
    assert np.array_equal(_outputs_vector(st), at_save)
    second = replay(st)
    fresh = create_stepper(system, method)
    restored = fresh.deserialize(blob)
    assert restored.t == saved.t and np.array_equal(restored.q, saved.q)
    third = replay(fresh)
    for other in (second, third):
        assert np.array_equal(first[0], other[0])
        assert first[1:] == other[1:]


def test_state_is_a_deep_frozen_copy():
    st = create_stepper(gear_pair(), "fast", q0=PAIR_Q0)
    st.advance(1e-4, StepInputs(30.0))
    s = st.get_state()
    with pytest.raises(ValueError):
        s.q[0] = 1.0
    st.advance(2e-4, StepInputs(30.0))
    assert s.t == 1e-4 and not np.array_equal(s.q, st.q)
    assert dict(s.internal)["last_step"] == pytest.approx(1e-4)
    with pytest.raises(SpecError, match="state.method"):
        create_stepper(gear_pair(), "rk45").set_state(s)
    with pytest.raises(SpecError, match="serialize"):
        st.deserialize(b"not a state")
    with pytest.raises(SpecError, match="corrupt"):
        st.deserialize(st.serialize()[:-8])


# ---------------------------------------------------------------------------------------------
# input checks
# ---------------------------------------------------------------------------------------------
BAD = [
    ("zero step", 1e-4, StepInputs(30.0), "t_target: must be greater"),
    ("negative step", 0.5e-4, StepInputs(30.0), "t_target: must be greater"),
    ("nan time", float("nan"), StepInputs(30.0), "t_target: must be a finite"),
    ("nan speed", 2e-4, StepInputs(float("nan")), "inputs.speed_hz: must be a finite"),
    ("inf ramp", 2e-4, StepInputs(30.0, speed_hz_end=math.inf), "inputs.speed_hz_end"),
    ("nan torque", 2e-4, StepInputs(30.0, torque=np.array([0.0, np.nan])), "inputs.torque: must be finite"),
    ("torque length", 2e-4, StepInputs(30.0, torque=np.zeros(3)), "inputs.torque: must have length 2"),
    ("ste length", 2e-4, StepInputs(30.0, ste=np.zeros(2)), "inputs.ste: must have length 1"),
    ("ste mode", 2e-4, StepInputs(30.0, ste_mode="instead"), "inputs.ste_mode"),
    ("not inputs", 2e-4, {"speed_hz": 30.0}, "inputs: must be a StepInputs"),
]


@pytest.mark.parametrize("method", ALL)
@pytest.mark.parametrize("case,t_target,inputs,message", BAD, ids=[b[0] for b in BAD])
def test_bad_step_raises_spec_error_and_leaves_state_unchanged(method, case, t_target, inputs,
                                                                message):
    st = create_stepper(gear_pair(), method, q0=PAIR_Q0)
    st.advance(1e-4, StepInputs(30.0))
    before = st.serialize()
    with pytest.raises(SpecError, match=message):
        st.advance(t_target, inputs)
    assert st.serialize() == before and st.status == "ready"
    st.advance(2e-4, StepInputs(30.0))                  # still usable


def test_create_checks_method_and_options():
    with pytest.raises(SpecError, match="method: must be one of"):
        create_stepper(gear_pair(), "euler")
    with pytest.raises(SpecError, match="options.rtol: unknown option"):
        create_stepper(gear_pair(), "fast", rtol=1e-6)
    with pytest.raises(SpecError, match="options.order: must be 2, 4 or 6"):
        create_stepper(gear_pair(), "fast", order=3)
    with pytest.raises(SpecError, match="q0: must be a finite array of shape"):
        create_stepper(gear_pair(), "fast", q0=np.zeros(5))


# ---------------------------------------------------------------------------------------------
# outputs and divergence
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["add", "replace"])
def test_outputs_match_system_formulas(mode):
    system = gear_pair(damping=1e-4)
    st = create_stepper(system, "fast", q0=PAIR_Q0)
    st.advance(3e-4, StepInputs(30.0, ste=np.array([2e-7]), ste_mode=mode))
    o, m = st.outputs(), system.meshes[0]
    e = 2e-7 + (m.ste(st.theta) if mode == "add" else 0.0)
    dte = m.W[0] @ st.q - e
    S = m.S(st.theta)
    force = S[0, 0] * dte + S[0, 1] * (m.W[1] @ st.q) + m.damping * (S[0] @ (m.W @ st.qdot))
    assert o.transmission_error[0] == pytest.approx(dte, rel=1e-10)
    if mode == "add":
        assert o.transmission_error[0] == pytest.approx(
            system.mesh_compression(st.q, st.theta)[0] - 2e-7, rel=1e-10)
    assert o.mesh_force[0] == pytest.approx(force, rel=1e-10)
    assert np.array_equal(o.displacement, st.q) and np.array_equal(o.velocity, st.qdot)
    assert o.t == 3e-4 and o.speed_hz == 30.0


@pytest.mark.parametrize("method", ALL)
def test_parametric_instability_raises_and_blocks_until_set_state(method):
    """Mathieu oscillator pumped at twice its natural frequency (principal instability zone):
    the amplitude grows like exp(eps w t / 4), 100 /s here."""
    k, eps = 1e6, 0.4
    system = one_dof(mass=1.0, k_mesh=k, a0_terms=[(2, eps * k, 0.0)])
    speed = math.sqrt(k) / (2 * np.pi)                  # stiffness at 2 per rev = 2 w_n
    st = create_stepper(system, method, q0=[1e-6])
    initial = st.get_state()
    with pytest.raises(SolverError, match="diverged.*max_mesh_deflection"):
        for t in np.arange(1, 1001) * 1e-3:
            st.advance(t, StepInputs(speed))
    assert st.status == "failed" and 0.05 < st.t < 0.2
    good = st.get_state()
    with pytest.raises(SolverError, match="reset.*set_state"):
        st.advance(st.t + 1e-3, StepInputs(speed))
    assert st.get_state().t == good.t
    st.set_state(initial)
    assert st.status == "ready"
    st.advance(1e-3, StepInputs(0.0))


def test_lti_system_without_meshes_and_zero_speed():
    """No mesh at all (one free gear): pure rigid rotation under torque, q = tau t^2 / (2 J)."""
    from gearbox.model.system import LTVSystem
    system = LTVSystem(("g.theta_z",), np.array([[2e-3]]), np.zeros((1, 1)), (), 1,
                       np.ones(1), ("g",), "g")
    for method in ALL:
        st = create_stepper(system, method)
        run(st, [0.01, 0.02], StepInputs(0.0, torque=np.array([1e-3])))
        assert st.q[0] == pytest.approx(1e-3 * 0.02 ** 2 / (2 * 2e-3), rel=1e-9)
        assert st.outputs().mesh_force.shape == (0,)


def test_set_state_from_a_replaced_state_recomputes_outputs():
    """Adapters set q, theta or inputs through dataclasses.replace: outputs follow them."""
    from dataclasses import replace
    system = gear_pair()
    st = create_stepper(system, "fast", q0=PAIR_Q0)
    st.advance(1e-4, StepInputs(30.0))
    st.set_state(replace(st.get_state(), theta=1.234, inputs=StepInputs(30.0)))
    m = system.meshes[0]
    assert st.outputs().transmission_error[0] == pytest.approx(m.W[0] @ st.q - m.ste(1.234),
                                                               rel=1e-10)
    assert st.inputs.torque.shape == (2,) and not st.inputs.torque.flags.writeable
    with pytest.raises(SpecError, match="state.inputs.torque: must have length 2"):
        st.set_state(replace(st.get_state(), inputs=StepInputs(30.0, torque=np.zeros(1))))
