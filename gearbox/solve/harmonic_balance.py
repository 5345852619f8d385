"""Periodic steady state of the LTV equations by multi-term harmonic balance (paper §5, eqs. 31-38).

At constant reference speed f_ref [Hz] (Omega = 2 pi f_ref, theta = Omega t) every coefficient of

    M q'' + C(theta) q' + K(theta) q = F(theta),    K = K_support + W^T S(theta) W,
                                                    C = C_support + Omega G1 + W^T D S(theta) W

is periodic with the common period T = period_revs / f_ref, base angular frequency
w0 = Omega / period_revs. The response is sought as

    q(t) = Q_0 + 2 Re sum_{k in H, k > 0} Q_k exp(i k w0 t),

H a set of non-negative base orders (:class:`HarmonicSet`). Because the system is linear the paper's
Newton iteration (eqs. 35-36) converges in one step, so :func:`solve` performs one direct Galerkin
solve; :func:`newton_iterate` keeps the paper's DFT-collocation form for checking. The Galerkin
matrix is block-Toeplitz in the harmonic index. Its time-varying part has rank 2 per mesh (the
stacked rows W), so with the receptance H_k of the mean damped system (complex modal expansion,
valid for non-proportional damping) the unknowns reduce to the mesh deflections z_k = W Q_k
(Woodbury identity):

    z_k + W H_k W^T sum_l dS_{k-l} (I + i l w0 D) z_l = W H_k F_k,

a system of size 2 n_mesh |H two-sided|, independent of the number of DOF. Harmonics couple only
through the orders of dS, so the set splits exactly into residue classes modulo their gcd
(one mesh cycle for mesh-order stiffness), and conjugate classes need one solve.

When the stiffness also varies at shaft orders (Table 5 cases III, IV) the gcd is 1 and every
harmonic couples to every other: one dense class (450 unknowns for configuration 1, n_m = 4,
n_s = 2). :func:`solve` factors it by LU (exact to rounding, the default); :func:`speed_map` by
default solves it by GMRES preconditioned with the exact mesh-order blocks, batched over speeds,
to the relative residual :data:`SPEED_MAP_TOLERANCE` of the reduced system, with LU for any speed
that does not reach it (:mod:`gearbox.solve.galerkin`, :mod:`gearbox.solve.galerkin_gmres`,
:mod:`gearbox.solve.krylov`).

Modules: :mod:`gearbox.solve.harmonic_sets` (HarmonicSet, SteadyState), :mod:`gearbox.solve.periodic`
(speed-independent preparation), :mod:`gearbox.solve.galerkin` (the reduced solve), this
module (solvers, diagnostics, the paper's Newton form, LTI model, speed maps).

Rigid modes (null space of the mean stiffness, shared by every W_m) decouple exactly: their k = 0
component is a gauge (set to 0) and for k != 0  -k^2 w0^2 r_k = phi_r^T F_k. No grounding spring.

Pure numerics: no I/O. The shooting verification lives in :mod:`gearbox.solve.shooting`.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..core.errors import Problem, SolverError, SpecError
from ..core.threads import small_matrix_work
from ..model.system import LTVSystem
from .galerkin import force_matrix, one_sided, rigid_coordinates, solve_reduced
from .harmonic_sets import HarmonicSet, SteadyState, as_set
from .periodic import (Prepared, at_base_frequency, check_speed, excitation_orders, prepare,
                       stiffness_orders, two_sided)

__all__ = ["HarmonicSet", "SteadyState", "solve", "solve_full", "newton_iterate",
           "lti_response", "response_rms", "prepare", "stiffness_orders", "excitation_orders",
           "SPEED_MAP_TOLERANCE"]

SPEED_MAP_TOLERANCE = 1e-12   # relative residual of the iterative reduced solve in speed maps


@small_matrix_work
def solve(system: LTVSystem, speed_hz: float, harmonics, *, external_force=None,
          prepared: Prepared | None = None, tolerance: float | None = None) -> SteadyState:
    """Periodic steady state by harmonic balance at one speed (eqs. 31-35, one linear solve).

    Parameters
    ----------
    system : LTVSystem
    speed_hz : float
        Reference-gear speed f_ref [Hz].
    harmonics : HarmonicSet or sequence of int
        Base orders kept.
    external_force : dict, optional
        ``{dof name or index: FourierSeries}`` generalized force Q(theta) [N, N m] over the
        system's common period, added to the STE force.
    prepared : Prepared, optional
        Result of :func:`prepare` for this system and force (reuse across calls).
    tolerance : float, optional
        None (default): every coupled harmonic class is solved by LU (exact to rounding). A
        value: large classes (shaft-order stiffness) by preconditioned GMRES to this relative
        residual of the reduced system, LU where it does not converge (see :func:`speed_map`).

    Returns
    -------
    SteadyState
    """
    H = as_set(harmonics).orders
    f = float(check_speed(speed_hz))
    prep = prepared if prepared is not None else prepare(system, external_force)
    w0 = np.array([2.0 * np.pi * f / system.period_revs])
    prep = at_base_frequency(prep, w0[0])          # the gyroscopic term at this speed
    hs = two_sided(H)
    F_hs = force_matrix(prep, hs)
    eta = solve_reduced(prep, hs, w0, np.eye(prep.n_elastic), F_hs, _tolerance(tolerance))[0]
    Q = prep.elastic @ eta + prep.rigid @ rigid_coordinates(prep, hs, w0, F_hs)[0]
    Q = Q[:, one_sided(hs, H)]
    if not np.all(np.isfinite(Q)):
        raise SolverError(f"non-finite harmonic balance solution at {f} Hz (undamped resonance)")
    res, err = _diagnostics(prep, H, Q, float(w0[0]))
    return SteadyState(H, Q, f, system.period_revs, tuple(system.dof_names), res, err)


# ---------------------------------------------------------------------------------------------
# the full Galerkin solve (reference for the reduction) and diagnostics
# ---------------------------------------------------------------------------------------------
def _mesh_force(prep: Prepared, hs: np.ndarray, Qs: np.ndarray, w0: float, targets: np.ndarray):
    """W^T sum_l S_{k-l} (I + i l w0 D) W Q_l (total S, mean included) at target orders."""
    z = prep.W @ Qs
    Ez = z + 1j * w0 * hs * (prep.D[:, None] * z)
    # g_t = sum_j S_j Ez_{t-j} is a discrete convolution over the integer orders: one direct
    # np.convolve per non-zero (row, column) entry of the r x r blocks (exact products, no
    # Python loop over orders)
    Ks = max(prep.S)
    Kq = int(np.abs(hs).max())
    Sg = np.zeros((prep.rank, prep.rank, 2 * Ks + 1), dtype=complex)
    for k, Sk in prep.S.items():
        Sg[:, :, Ks + k] += Sk
        if k > 0:
            Sg[:, :, Ks - k] += np.conj(Sk)
    Eg = np.zeros((prep.rank, 2 * Kq + 1), dtype=complex)
    Eg[:, hs + Kq] = Ez
    t = targets + Ks + Kq                                            # index in the full convolution
    inside = (t >= 0) & (t < 2 * (Ks + Kq) + 1)
    g = np.zeros((prep.rank, targets.size), dtype=complex)
    for a in range(prep.rank):
        for b in range(prep.rank):
            if np.any(Sg[a, b]) and np.any(Eg[b]):
                g[a, inside] += np.convolve(Sg[a, b], Eg[b])[t[inside]]
    return prep.W.T @ g


def _diagnostics(prep: Prepared, H: np.ndarray, Q: np.ndarray, w0: float):
    """(residual_norm, error_estimate) of a solution; see :class:`SteadyState`."""
    hs = two_sided(H)
    Qs = np.concatenate([np.conj(Q[:, :0:-1]), Q], axis=1) if H.size > 1 else Q
    s = np.array(sorted(prep.S), dtype=np.int64)
    s2 = np.concatenate([-s, s])
    targets = np.unique(np.abs(np.concatenate([(H[:, None] + s2[None, :]).ravel(), H,
                                               np.array(sorted(prep.force), dtype=np.int64)])))
    Qt = np.zeros((prep.n_dof, targets.size), dtype=complex)
    inH = np.isin(targets, H)
    Qt[:, inH] = Q[:, np.searchsorted(H, targets[inH])]
    kw = targets * w0
    R = (force_matrix(prep, targets) - prep.K_support @ Qt + (kw ** 2) * (prep.M @ Qt)
         - 1j * kw * (prep.C_support @ Qt) - _mesh_force(prep, hs, Qs, w0, targets))
    F = force_matrix(prep, targets)
    weight = np.where(targets == 0, 1.0, 2.0)
    MR, MF = np.linalg.solve(prep.M, R), np.linalg.solve(prep.M, F)
    f_ms = np.sum(weight * np.sum(np.abs(MF) ** 2, axis=0))
    residual = float(np.sqrt(np.sum(weight * np.sum(np.abs(MR) ** 2, axis=0)) / f_ms)) \
        if f_ms > 0 else 0.0
    out = ~inH
    if not np.any(out):
        return residual, 0.0
    ko, Ro = targets[out], R[:, out]
    Z = (np.diag(prep.omega2)[None] - (ko * w0)[:, None, None] ** 2 * np.eye(prep.n_elastic)
         + 1j * (ko * w0)[:, None, None] * prep.C_modal[None])
    d_eta = np.linalg.solve(Z, (prep.elastic.T @ Ro).T[..., None])[..., 0]
    d_r = (prep.rigid.T @ Ro) / (ko * w0) ** 2
    num = 2.0 * (np.sum(np.abs(d_eta) ** 2) + np.sum(np.abs(d_r) ** 2))
    modal = np.concatenate([prep.elastic, prep.rigid], axis=1).T @ prep.M @ Q[:, H > 0]
    den = 2.0 * np.sum(np.abs(modal) ** 2)
    return residual, float(np.sqrt(num / den)) if den > 0 else 0.0


@small_matrix_work
def solve_full(system: LTVSystem, speed_hz: float, harmonics, *, external_force=None) -> SteadyState:
    """Reference Galerkin solve in physical coordinates, size n_dof |H two-sided| (+ gauge).

    The block-Toeplitz matrix uses the total S_{k-l} (mean included) and K_support directly; the
    rigid modes are fixed by the gauge phi_r^T M Q_0 = 0 through Lagrange multipliers. Slow; for
    verifying :func:`solve`.
    """
    H = as_set(harmonics).orders
    f = float(check_speed(speed_hz))
    w0 = 2.0 * np.pi * f / system.period_revs
    prep = at_base_frequency(prepare(system, external_force), w0)
    hs = two_sided(H)
    n, nh, nr = prep.n_dof, hs.size, prep.n_rigid
    A = np.zeros((n * nh + nr, n * nh + nr), dtype=complex)
    WT = prep.W.T
    for a, k in enumerate(hs):
        A[a * n:(a + 1) * n, a * n:(a + 1) * n] += (prep.K_support - (k * w0) ** 2 * prep.M
                                                     + 1j * k * w0 * prep.C_support)
        for b, l in enumerate(hs):
            j = int(k - l)
            Sj = prep.S.get(abs(j))
            if Sj is None:
                continue
            Sj = Sj if j >= 0 else np.conj(Sj)
            A[a * n:(a + 1) * n, b * n:(b + 1) * n] += WT @ (Sj * (1 + 1j * l * w0 * prep.D)) @ prep.W
    a0 = int(np.nonzero(hs == 0)[0][0])
    G = prep.M @ prep.rigid
    A[a0 * n:(a0 + 1) * n, n * nh:] = G
    A[n * nh:, a0 * n:(a0 + 1) * n] = G.T
    rhs = np.concatenate([force_matrix(prep, hs).T.ravel(), np.zeros(nr)])
    import scipy.linalg  # here: importing gearbox costs no scipy (FMU hosts, start-up)
    x = scipy.linalg.solve(A, rhs)
    Q = x[:n * nh].reshape(nh, n).T[:, one_sided(hs, H)]
    res, err = _diagnostics(prep, H, Q, w0)
    return SteadyState(H, Q, f, system.period_revs, tuple(system.dof_names), res, err)


# ---------------------------------------------------------------------------------------------
# the paper's Newton iteration on the DFT collocation form (eqs. 32-36)
# ---------------------------------------------------------------------------------------------
def newton_iterate(system: LTVSystem, speed_hz: float, harmonics, *, external_force=None,
                   initial: SteadyState | None = None, max_iterations: int = 10,
                   tolerance: float = 1e-12, samples: int | None = None):
    """Harmonic balance by Newton iteration on the collocation residual (eqs. 32-36).

    The unknowns are the real Fourier coefficients a (cos/sin pairs, eq. 33) of the elastic modal
    coordinates; the residual R(t_j) = q'' + C q' + K q - F of eq. (34) is sampled at ``samples``
    equally spaced instants of the common period and projected with the pseudo-inverse
    F^+ = (F^T F)^-1 F^T (docs/model.md §8: the printed F^T (F F^T)^-1 is singular when there are more
    samples than coefficients). The Jacobian is eq. (36a). For this linear system the first
    Newton step lands on the solution; the default sample count makes the projection alias-free,
    so that solution equals :func:`solve`'s.

    Returns
    -------
    state : SteadyState
    history : list of float
        Projected residual norm |F^+ R| before each iteration and after the last [N/(kg^0.5)].
    """
    H = as_set(harmonics).orders
    f = float(check_speed(speed_hz))
    N = system.period_revs
    w0 = 2.0 * np.pi * f / N
    prep = at_base_frequency(prepare(system, external_force), w0)
    s_max = max(prep.S) if prep.S else 0
    m = int(samples) if samples is not None else 2 * int(H.max()) + int(s_max) + 2
    kpos = H[H > 0]
    nc = 1 + 2 * kpos.size
    if m < nc:
        raise SpecError([Problem("samples", f"must be >= number of coefficients {nc}", m)])
    t = np.arange(m) * (N / f) / m
    ph = np.multiply.outer(t, kpos * w0)
    Fm = np.concatenate([np.ones((m, 1)), np.cos(ph), np.sin(ph)], axis=1)        # eq. (33a)
    Dm = np.zeros((nc, nc))                     # d/dt of (alpha cos + beta sin), eq. (33b)
    n1 = kpos.size
    Dm[1 + n1 + np.arange(n1), 1 + np.arange(n1)] = -kpos * w0
    Dm[1 + np.arange(n1), 1 + n1 + np.arange(n1)] = kpos * w0
    Fp = np.linalg.solve(Fm.T @ Fm, Fm.T)                                         # (F^T F)^-1 F^T
    Pe = prep.elastic
    theta = 2.0 * np.pi * f * t
    Kj = np.array([Pe.T @ system.stiffness(th) @ Pe for th in theta])             # (m, ne, ne)
    Cg = system.gyroscopic(f)
    Cj = np.array([Pe.T @ (system.damping(th) + Cg) @ Pe for th in theta])
    # the force is sampled with all its orders: those outside H are part of the residual
    ks_f = two_sided(np.unique(np.concatenate([[0], sorted(prep.force)])).astype(np.int64))
    F_hs = force_matrix(prep, ks_f)
    f_t = np.real(np.exp(1j * np.multiply.outer(t, ks_f * w0)) @ F_hs.T) @ Pe     # (m, ne)
    ne = prep.n_elastic
    FD, FD2 = Fm @ Dm, Fm @ Dm @ Dm
    # Jacobian (eq. 36a) as a map on vec(a) with a of shape (nc, ne)
    J = (np.einsum("cd,ab->cadb", Dm @ Dm, np.eye(ne))
         + np.einsum("cj,jab,jd->cadb", Fp, Cj, FD) + np.einsum("cj,jab,jd->cadb", Fp, Kj, Fm))
    J = J.reshape(nc * ne, nc * ne)

    def residual(a):
        q, v, acc = Fm @ a, FD @ a, FD2 @ a
        R = acc + np.einsum("jab,jb->ja", Cj, v) + np.einsum("jab,jb->ja", Kj, q) - f_t
        return Fp @ R

    a = np.zeros((nc, ne))
    if initial is not None:
        a = _real_coefficients(Pe.T @ prep.M @ initial.Q, initial.harmonics, H)
    history = []
    for _ in range(int(max_iterations)):
        r = residual(a)
        history.append(float(np.linalg.norm(r)))
        if history[-1] <= tolerance * max(np.linalg.norm(Fp @ f_t), 1e-300):
            break
        a = a - np.linalg.solve(J, r.ravel()).reshape(nc, ne)
    else:
        history.append(float(np.linalg.norm(residual(a))))
    eta = np.concatenate([a[:1].astype(complex), 0.5 * (a[1:1 + n1] - 1j * a[1 + n1:])]).T
    hs = two_sided(H)
    Q = prep.elastic @ eta + (prep.rigid @ rigid_coordinates(prep, hs, np.array([w0]),
                                                  force_matrix(prep, hs))[0])[:, one_sided(hs, H)]
    res, err = _diagnostics(prep, H, Q, w0)
    return SteadyState(H, Q, f, N, tuple(system.dof_names), res, err), history


def _real_coefficients(X: np.ndarray, orders: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Complex coefficients X (n, len(orders)) -> real [mean, cos..., sin...] rows for set H."""
    kpos = H[H > 0]
    out = np.zeros((1 + 2 * kpos.size, X.shape[0]))
    lookup = {int(k): i for i, k in enumerate(orders)}
    if 0 in lookup:
        out[0] = X[:, lookup[0]].real
    for i, k in enumerate(kpos):
        if int(k) in lookup:
            c = X[:, lookup[int(k)]]
            out[1 + i], out[1 + kpos.size + i] = 2 * c.real, -2 * c.imag
    return out


# ---------------------------------------------------------------------------------------------
# LTI model and speed maps (paper §6)
# ---------------------------------------------------------------------------------------------
def lti_response(system: LTVSystem, speed_hz: float, harmonics, *,
                 external_force=None) -> SteadyState:
    """LTI response: receptance of the mean system, all modes, to kbar e(theta) (+ Q)."""
    st = solve(system.time_averaged(), speed_hz, harmonics, external_force=external_force)
    return dataclasses.replace(st, model="LTI")


def _tolerance(tolerance):
    if tolerance is None:
        return None
    t = float(tolerance)
    if not np.isfinite(t) or not 0 < t < 1e-2:
        raise SpecError([Problem("tolerance", "must be None or a relative residual in (0, 1e-2)",
                                 tolerance)])
    return t


def response_coefficients(prep: Prepared, period_revs: int, speeds_hz: np.ndarray,
                          harmonics, dof_indices, *, tolerance: float | None = SPEED_MAP_TOLERANCE,
                          statistics: dict | None = None, reduced: dict | None = None
                          ) -> np.ndarray:
    """Two-sided coefficients q_k of some DOFs at many speeds, one harmonic set (eq. 31).

    Parameters
    ----------
    prep : Prepared
        :func:`prepare` of the system (mean system for LTI).
    period_revs : int
        Reference revolutions in the system's common period.
    speeds_hz : ndarray (n_s,)
    harmonics : HarmonicSet or sequence of int
    dof_indices : sequence of int
    tolerance : float or None
        As in :func:`response_rms`.
    reduced : dict, optional
        Receives the mesh deflections of the solve, and starts GMRES from those it holds
        (:func:`gearbox.solve.galerkin.solve_reduced`).

    Returns
    -------
    ndarray of complex, shape (n_s, n_dofs, 2 |H| - 1)
        Coefficients at the orders ``harmonics.two_sided()`` [m or rad]; the waveform is
        sum_k q_k exp(i k w0 t) and its mean square over the period sum_k |q_k|^2.
    """
    H = as_set(harmonics).orders
    hs = two_sided(H)
    idx = np.asarray(list(dof_indices), dtype=np.int64)
    F_hs = force_matrix(prep, hs)
    w0 = 2.0 * np.pi * np.asarray(speeds_hz, dtype=float) / period_revs
    q = solve_reduced(prep, hs, w0, prep.elastic[idx], F_hs, _tolerance(tolerance), statistics,
                      reduced)
    return q + np.einsum("dr,srk->sdk", prep.rigid[idx], rigid_coordinates(prep, hs, w0, F_hs))


@small_matrix_work
def response_rms(system: LTVSystem, speeds_hz, harmonics, dof, *, model: str = "LTV",
                 external_force=None, tolerance: float | None = SPEED_MAP_TOLERANCE,
                 statistics: dict | None = None) -> np.ndarray:
    """r.m.s. of the dynamic response of one DOF against speed (paper §6, Figs. 16-17).

    Parameters
    ----------
    system : LTVSystem
    speeds_hz : array_like (n_s,)
        Reference-gear speeds [Hz].
    harmonics : HarmonicSet, sequence of int, or callable
        The set, or ``speed_hz -> HarmonicSet`` (speeds sharing a set are solved together).
    dof : str or int
        DOF name or index.
    model : {"LTV", "LTI"}

    tolerance : float or None
        Relative residual ||P - G z|| / ||P|| to which large coupled classes (stiffness varying
        at shaft orders, Table 5 cases III and IV) are solved by GMRES preconditioned with the
        mesh-order blocks (default :data:`SPEED_MAP_TOLERANCE`, 1e-12; measured error
        against LU < 1e-11 relative on configuration 1). Speeds where GMRES does not reach it are
        solved by LU. None: LU everywhere (exact to rounding, ~20x slower for cases III/IV).
    statistics : dict, optional
        Filled with ``tolerance``, ``iterative_solves``, ``direct_fallbacks``,
        ``max_iterations``, ``max_relative_residual`` and ``preconditioner_gcd`` when the
        iterative path is used.

    Returns
    -------
    ndarray (n_s,)
        r.m.s. of q_dof - mean over the period [m or rad]. Speeds are solved in batches (one
        batched LU or batched GMRES per harmonic class), without diagnostics.
    """
    if model not in ("LTV", "LTI"):
        raise SpecError([Problem("model", "must be 'LTV' or 'LTI'", model)])
    speeds = check_speed(speeds_hz, "speeds_hz").ravel()
    tol = _tolerance(tolerance)
    sys_ = system.time_averaged() if model == "LTI" else system
    if isinstance(dof, str):
        if dof not in system.dof_names:
            raise SpecError([Problem("dof", "unknown DOF name", dof)])
        i = system.dof_names.index(dof)
    elif isinstance(dof, (int, np.integer)) and 0 <= dof < system.n_dof:
        i = int(dof)
    else:
        raise SpecError([Problem("dof", f"must be a DOF name or an index < {system.n_dof}", dof)])
    prep = prepare(sys_, external_force)
    if callable(harmonics) and not isinstance(harmonics, HarmonicSet):
        sets = [as_set(harmonics(s)).orders for s in speeds]
    else:
        sets = [as_set(harmonics).orders] * speeds.size
    groups: dict = {}
    for j, H in enumerate(sets):
        groups.setdefault(tuple(H.tolist()), []).append(j)
    out = np.empty(speeds.size)
    for key, js in groups.items():
        H = np.array(key, dtype=np.int64)
        hs = two_sided(H)
        F_hs = force_matrix(prep, hs)
        w0 = 2.0 * np.pi * speeds[js] / system.period_revs
        q = solve_reduced(prep, hs, w0, prep.elastic[i:i + 1], F_hs, tol, statistics)[:, 0]
        q = q + np.einsum("r,srk->sk", prep.rigid[i], rigid_coordinates(prep, hs, w0, F_hs))
        out[js] = np.sqrt(np.sum(np.abs(q[:, hs != 0]) ** 2, axis=1))
    if not np.all(np.isfinite(out)):
        raise SolverError("non-finite response in the speed map (undamped resonance)")
    return out
