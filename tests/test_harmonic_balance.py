"""Harmonic balance of the LTV equations (paper §5, eqs. 31-38; docs/model.md §5).

Tiers: cross-method (reduced Woodbury solve vs full physical Galerkin solve vs the paper's Newton
iteration vs time integration), analytic (LTI receptance harmonic by harmonic, rigid-mode closed
form), invariants (residual by Parseval vs a time grid) and bad input.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg
from periodic_cases import gear_pair, oscillator
from scipy.integrate import solve_ivp

from gearbox import SolverError, SpecError
from gearbox.core.fourier import FourierSeries
from gearbox.solve import harmonic_balance as hb


@pytest.fixture(scope="module")
def pair():
    return gear_pair(shaft_variation=0.05, ste_shaft=3e-7)


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


# ---- cross-method -----------------------------------------------------------------------------
@pytest.mark.parametrize("speed_hz", [37.0, 160.0])
def test_reduced_solve_equals_full_galerkin(pair, speed_hz):
    system, info = pair
    H = hb.HarmonicSet.paper(2, 1, info["mesh"], info["shaft"])
    reduced = hb.solve(system, speed_hz, H)
    full = hb.solve_full(system, speed_hz, H)
    assert reduced.Q.shape == (12, len(H))
    assert _rel(reduced.Q, full.Q) < 1e-10


def test_direct_receptance_fallback_equals_modal(pair):
    """The two receptance paths (complex modes, direct solves) give the same reduced solve."""
    system, info = pair
    H = hb.HarmonicSet.closure(system, 1)
    prep = hb.prepare(system)
    direct = dataclasses.replace(prep, modal=None)
    a = hb.solve(system, 61.0, H, prepared=prep)
    b = hb.solve(system, 61.0, H, prepared=direct)
    assert _rel(a.Q, b.Q) < 1e-10


def test_newton_converges_in_one_step(pair):
    system, info = pair
    H = hb.HarmonicSet.paper(2, 1, info["mesh"], info["shaft"])
    direct = hb.solve(system, 45.0, H)
    state, history = hb.newton_iterate(system, 45.0, H, max_iterations=3)
    assert len(history) == 2                       # one step, then the converged check
    assert history[1] < 1e-11 * history[0]
    assert _rel(state.Q, direct.Q) < 1e-9


def test_newton_from_a_perturbed_start_also_one_step(pair):
    system, info = pair
    H = hb.HarmonicSet.paper(1, 1, info["mesh"], info["shaft"])
    direct = hb.solve(system, 45.0, H)
    start = hb.SteadyState(direct.harmonics, direct.Q * 1.7 + 1e-7, 45.0, direct.period_revs,
                           direct.dof_names)
    state, history = hb.newton_iterate(system, 45.0, H, initial=start)
    assert history[1] < 1e-11 * history[0] and _rel(state.Q, direct.Q) < 1e-9


def test_oscillator_matches_time_integration():
    """1-DOF parametric oscillator: HB vs an independent RK integration to steady state."""
    system, force = oscillator(modulation=0.4, damping=2e-3, force_order=1)
    f_ref = 9.0                                    # parametric and forcing frequency [Hz]
    st = hb.solve(system, f_ref, hb.HarmonicSet.complete(40), external_force=force)
    k, c = system.meshes[0].a0, system.meshes[0].damping
    W = 2 * np.pi * f_ref

    def rhs(t, y):
        kt = float(k(W * t))
        return [y[1], float(force["y"](W * t)) - c * kt * y[1] - kt * y[0]]

    T = 1.0 / f_ref
    zeta = c * np.sqrt(k.mean) / 2
    n = int(np.ceil(30 / (zeta * np.sqrt(k.mean) * T)))
    sol = solve_ivp(rhs, (0, (n + 1) * T), [0.0, 0.0], method="DOP853", rtol=1e-11, atol=1e-16,
                    t_eval=n * T + np.linspace(0, T, 20, endpoint=False))
    _, q = st.time_history(sol.t - n * T)
    assert np.abs(q[0] - sol.y[0]).max() < 1e-6 * np.abs(q[0]).max()


# ---- analytic ---------------------------------------------------------------------------------
def _closed_form(system, speed_hz, H, F):
    """(K - w^2 M + i w C)^-1 F_k per harmonic; k = 0 by least squares, M-orthogonal to the
    null space of K (the rigid gauge)."""
    w0 = 2 * np.pi * speed_hz / system.period_revs
    K, C, M = system.mean_stiffness(), system.mean_damping(), system.M
    out = []
    null = scipy.linalg.null_space(K, rcond=1e-10)
    for j, k in enumerate(H.orders):
        A = K - (k * w0) ** 2 * M + 1j * k * w0 * C
        if k == 0:
            q = np.linalg.lstsq(A, F[:, j], rcond=1e-12)[0]
            out.append(q - null @ np.linalg.solve(null.T @ M @ null, null.T @ M @ q))
        else:
            out.append(np.linalg.solve(A, F[:, j]))
    return np.array(out).T


def _ste_force(system, H, mean_stiffness=False):
    F = np.zeros((system.n_dof, len(H)), dtype=complex)
    for m in system.meshes:
        fa, fb = m.force_coefficients() if not mean_stiffness else (m.ste * m.a0.mean,
                                                                    m.ste * m.a1.mean)
        for j, k in enumerate(H.orders):
            ca = fa.coefficients[fa.orders == k]
            cb = fb.coefficients[fb.orders == k]
            F[:, j] += m.W[0] * (ca[0] if ca.size else 0) + m.W[1] * (cb[0] if cb.size else 0)
    return F


@pytest.mark.parametrize("speed_hz", [20.0, 55.0, 300.0])
def test_lti_limit_equals_receptance(speed_hz):
    system, info = gear_pair(contact_variation=0.0, offset=2e-3)
    H = hb.HarmonicSet.paper(3, 0, info["mesh"], info["shaft"])
    st = hb.solve(system, speed_hz, H)
    ref = _closed_form(system, speed_hz, H, _ste_force(system, H))
    assert _rel(st.Q[:, 1:], ref[:, 1:]) < 1e-10
    assert np.abs(st.Q[:, 0] - ref[:, 0]).max() < 1e-10 * np.abs(ref[:, 0]).max()


def test_lti_response_uses_mean_stiffness_times_ste(pair):
    system, info = pair
    H = hb.HarmonicSet.paper(3, 2, info["mesh"], info["shaft"])
    st = hb.lti_response(system, 70.0, H)
    ref = _closed_form(system, 70.0, H, _ste_force(system, H, mean_stiffness=True))
    assert st.model == "LTI" and _rel(st.Q[:, 1:], ref[:, 1:]) < 1e-10


def test_rigid_mode_follows_newton_law_and_mean_torque_is_rejected():
    system, info = gear_pair(contact_variation=0.1, ste=0.0)
    torque = FourierSeries.from_cosines([(1, 0.3, 0.0)], info["period_revs"])
    H = hb.HarmonicSet.closure(system, 8, external_force={"pinion.theta_z": torque})
    st = hb.solve(system, 40.0, H, external_force={"pinion.theta_z": torque})
    prep = hb.prepare(system)
    w0 = 2 * np.pi * 40.0 / info["period_revs"]
    phi = prep.rigid[:, 0]
    r1 = phi @ system.M @ st.Q[:, 1]
    assert abs(r1 - (-phi[5] * 0.5 * 0.3 / w0 ** 2)) < 1e-10 * abs(r1)
    assert abs(phi @ system.M @ st.Q[:, 0]) < 1e-12 * np.abs(st.Q[:, 1]).max()     # gauge
    with pytest.raises(SolverError, match="rigid"):
        hb.solve(system, 40.0, H,
                 external_force={"pinion.theta_z": FourierSeries.constant(1.0, 3)})


# ---- invariants and diagnostics --------------------------------------------------------------
def test_residual_norm_matches_time_grid_and_error_estimate_tracks_truth(pair):
    system, info = pair
    reference = hb.solve(system, 50.0, hb.HarmonicSet.closure(system, 3))
    assert reference.residual_norm < 1e-12
    for depth in (0, 1):
        st = hb.solve(system, 50.0, hb.HarmonicSet.closure(system, depth))
        # eq. (34) residual on a fine grid of the common period, physical matrices
        t = np.arange(4096) * st.period / 4096
        _, q = st.time_history(t)
        _, v = st.time_history(t, derivative=1)
        _, a = st.time_history(t, derivative=2)
        R, F = [], []
        for j, tj in enumerate(t):
            th = 2 * np.pi * 50.0 * tj
            f = system.ste_force(th)
            R.append(np.linalg.solve(system.M, system.M @ a[:, j] + system.damping(th) @ v[:, j]
                                     + system.stiffness(th) @ q[:, j] - f))
            F.append(np.linalg.solve(system.M, f))
        grid = np.sqrt(np.mean(np.sum(np.square(R), 1)) / np.mean(np.sum(np.square(F), 1)))
        assert abs(st.residual_norm - grid) < 1e-6 * grid
        Qr = reference.Q[:, np.searchsorted(reference.harmonics, st.harmonics)]
        modal = np.linalg.cholesky(system.M).T
        dyn = modal @ reference.Q[:, 1:]
        missing = np.sum(np.abs(dyn) ** 2) - np.sum(np.abs(modal @ Qr[:, 1:]) ** 2)
        true = np.sqrt((np.sum(np.abs(modal @ (Qr[:, 1:] - st.Q[:, 1:])) ** 2) + missing)
                       / np.sum(np.abs(dyn) ** 2))
        assert true / 10 < st.error_estimate < 10 * true


def test_time_history_spectrum_and_rms_are_consistent(pair):
    system, info = pair
    st = hb.solve(system, 50.0, hb.HarmonicSet.closure(system, 1))
    t, q = st.time_history(points_per_period=8192)
    i = system.dof_index("pinion.y")
    assert abs(np.std(q[i]) - st.rms("pinion.y")) < 1e-9 * st.rms(i)
    f, amp = st.spectrum("pinion.y")
    assert np.allclose(f, st.harmonics * 50.0 / 3)
    assert abs(np.sqrt(0.5 * np.sum(amp[1:] ** 2)) - st.rms(i)) < 1e-12 * st.rms(i)
    _, v = st.time_history(t, derivative=1)
    dq = np.gradient(q[i], t)
    assert np.abs(dq[2:-2] - v[i, 2:-2]).max() < 1e-3 * np.abs(v[i]).max()


@pytest.mark.parametrize("model", ["LTV", "LTI"])
def test_speed_map_equals_pointwise_solves(pair, model):
    system, info = pair
    H = hb.HarmonicSet.paper(3, 2, info["mesh"], info["shaft"])
    speeds = np.array([5.0, 33.3, 52.0, 140.0])
    rms = hb.response_rms(system, speeds, H, "pinion.y", model=model)
    one = hb.solve if model == "LTV" else hb.lti_response
    ref = [one(system, s, H).rms("pinion.y") for s in speeds]
    assert np.allclose(rms, ref, rtol=1e-10, atol=0)
    rms_fn = hb.response_rms(system, speeds, lambda s: H, 1, model=model)
    assert np.allclose(rms_fn, ref, rtol=1e-10, atol=0)


def test_harmonic_sets():
    H = hb.HarmonicSet.paper(2, 1, 918, (34, 27))
    # n f_m + m f_s1 + m' f_s2, folded to non-negative orders
    assert {0, 7, 27, 34, 61, 918, 918 - 61, 1836 + 61}.issubset(set(H.orders.tolist()))
    assert H.orders.max() == 1836 + 61 and len(H) == 5 + 2 * 9
    printed = hb.HarmonicSet.paper(2, 1, 918, (34, 27), cross_terms=False)
    assert 61 not in printed.orders and len(printed) == 3 + 2 * 5
    assert np.array_equal(hb.HarmonicSet.complete(6, 3).orders, [0, 3, 6])
    assert np.array_equal(hb.HarmonicSet.from_orders([5, 2]).orders, [0, 2, 5])
    assert np.array_equal((hb.HarmonicSet.from_orders([5]) | hb.HarmonicSet.from_orders([7])).orders,
                          [0, 5, 7])
    assert np.array_equal(hb.HarmonicSet.from_orders([2]).two_sided(), [-2, 0, 2])


# ---- bad input --------------------------------------------------------------------------------
@pytest.mark.parametrize("make, path", [
    (lambda: hb.HarmonicSet.from_orders([]), "harmonics.orders"),
    (lambda: hb.HarmonicSet.from_orders([3, -1]), "harmonics.orders"),
    (lambda: hb.HarmonicSet.from_orders([1.5]), "harmonics.orders"),
    (lambda: hb.HarmonicSet.complete(10, 0), "harmonics.fundamental"),
    (lambda: hb.HarmonicSet.paper(-1, 2, 918, (34, 27)), "harmonics.mesh_harmonics"),
    (lambda: hb.HarmonicSet.paper(2, 2, 0, (34, 27)), "harmonics.mesh_order"),
    (lambda: hb.HarmonicSet.paper(2, 2, 918, ()), "harmonics.shaft_orders"),
])
def test_bad_harmonic_sets_raise(make, path):
    with pytest.raises(SpecError) as err:
        make()
    assert err.value.problems[0].path == path


def test_bad_solver_input_raises(pair):
    system, info = pair
    H = hb.HarmonicSet.from_orders([12])
    for speed in (0.0, -3.0, np.nan):
        with pytest.raises(SpecError, match="speed_hz"):
            hb.solve(system, speed, H)
    with pytest.raises(SpecError, match="external_force"):
        hb.solve(system, 10.0, H, external_force={"pinion.w": FourierSeries.constant(0.0, 3)})
    with pytest.raises(SpecError, match="period_revs"):
        hb.solve(system, 10.0, H, external_force={0: FourierSeries.constant(0.0, 2)})
    with pytest.raises(SpecError, match="model"):
        hb.response_rms(system, [10.0], H, 0, model="LTX")
    with pytest.raises(SpecError, match="dof"):
        hb.response_rms(system, [10.0], H, "nope")
    with pytest.raises(SpecError, match="speeds_hz"):
        hb.response_rms(system, [10.0, 0.0], H, 0)
    with pytest.raises(SpecError, match="dof"):
        hb.solve(system, 10.0, H).rms("nope")


# ---- iterative reduced solve (shaft-order stiffness) ------------------------------------------
@pytest.fixture(scope="module")
def config1_case_iv():
    from gearbox.io import description_file as description_io
    from gearbox.model import settings as model
    from gearbox.solve.harmonic_sets import paper_harmonic_set
    tx = description_io.load("config1")
    system = model.build(tx, model.ModelSettings(case="IV"))
    return system, paper_harmonic_set(tx, 4, 2, system=system)


@pytest.mark.slow
def test_iterative_speed_map_equals_direct_lu(config1_case_iv):
    """Case IV (stiffness at shaft orders: one 450-unknown class): GMRES preconditioned by the
    mesh-order blocks against LU, across resonances of the map."""
    system, H = config1_case_iv
    speeds = np.array([3.0, 28.12, 30.0, 48.5, 53.5, 120.0, 400.0, 911.0, 1800.0])
    stats = {}
    fast = hb.response_rms(system, speeds, H, "pinion.y", statistics=stats)
    exact = hb.response_rms(system, speeds, H, "pinion.y", tolerance=None)
    assert np.allclose(fast, exact, rtol=1e-10, atol=0)
    assert stats["tolerance"] == hb.SPEED_MAP_TOLERANCE and stats["direct_fallbacks"] == 0
    assert stats["iterative_solves"] == speeds.size and stats["preconditioner_gcd"] == 918
    assert 0 < stats["max_relative_residual"] <= hb.SPEED_MAP_TOLERANCE
    one = hb.solve(system, 48.5, H, tolerance=1e-12)
    ref = hb.solve(system, 48.5, H)
    assert _rel(one.Q, ref.Q) < 1e-10
    assert abs(one.residual_norm - ref.residual_norm) < 1e-8 * ref.residual_norm


def test_iterative_solve_falls_back_to_lu_when_tolerance_is_unreachable(config1_case_iv):
    system, H = config1_case_iv
    speeds = np.array([30.0, 53.5])
    stats = {}
    fast = hb.response_rms(system, speeds, H, "pinion.y", tolerance=1e-30, statistics=stats)
    exact = hb.response_rms(system, speeds, H, "pinion.y", tolerance=None)
    assert stats["direct_fallbacks"] == speeds.size
    assert np.allclose(fast, exact, rtol=1e-12, atol=0)


def test_batched_gmres_solves_independent_systems():
    from gearbox.solve.krylov import gmres_batched
    rng = np.random.default_rng(4)
    S, N = 5, 40
    A = np.eye(N) + 0.3 * (rng.standard_normal((S, N, N)) + 1j * rng.standard_normal((S, N, N))) \
        / np.sqrt(N)
    b = rng.standard_normal((S, N)) + 1j * rng.standard_normal((S, N))
    b[2] = 0.0
    x, rel, its = gmres_batched(lambda v, a: np.einsum("sij,sj->si", A[a], v), lambda v, a: v, b,
                                tolerance=1e-12, max_iterations=N)
    ref = np.linalg.solve(A, b[..., None])[..., 0]
    assert np.abs(x - ref).max() < 1e-10 * np.abs(ref).max()
    assert np.all(rel <= 1e-12) and its[2] == 0 and np.all(its[[0, 1, 3, 4]] > 1)


@pytest.mark.parametrize("tolerance", [0.0, -1e-10, 0.5, np.nan])
def test_bad_tolerance_raises(pair, tolerance):
    system, info = pair
    with pytest.raises(SpecError, match="tolerance"):
        hb.response_rms(system, [10.0], hb.HarmonicSet.from_orders([12]), 0, tolerance=tolerance)


def test_batched_gmres_reports_a_breakdown_as_not_converged():
    """A preconditioner that returns NaN for one system must not pass as converged (the caller
    then solves that speed by LU)."""
    from gearbox.solve.krylov import gmres_batched
    rng = np.random.default_rng(5)
    A = np.eye(8) + 0.1 * rng.standard_normal((3, 8, 8))
    b = rng.standard_normal((3, 8)).astype(complex)

    def broken(v, active):
        out = v.copy()
        out[active == 1] = np.nan
        return out

    with np.errstate(all="ignore"):
        x, rel, _ = gmres_batched(lambda v, a: np.einsum("sij,sj->si", A[a], v), broken, b,
                                  tolerance=1e-12, max_iterations=8, restarts=1)
    assert not rel[1] <= 1e-12 and np.all(rel[[0, 2]] <= 1e-12)
    ref = np.linalg.solve(A, b[..., None])[..., 0]
    assert np.abs(x[[0, 2]] - ref[[0, 2]]).max() < 1e-10
