"""Exact periodic solution and Floquet multipliers of the LTV equations by shooting (paper §5).

Harmonic balance cannot see parametric instability; the monodromy matrix can. In elastic modal
coordinates eta (rigid coordinates removed exactly, see :func:`gearbox.solve.periodic.rigid_elastic`)
with the velocity scaled per mode, x = [eta, eta'/omega_j], the equations are x' = A(t) x + b(t).
One integration over a period P of the fundamental matrix (x(0) = I) and of a particular solution
(x(0) = 0) gives the monodromy Phi = X(P) and x_p = x(P); the periodic state is
x0 = (I - Phi)^-1 x_p and the Floquet multipliers are eig(Phi) (stable when all |mu| <= 1).

P is the minimal period: T / gcd of the orders present in K and F (one mesh cycle for a pair with
mesh-order stiffness and STE), not always the full common period T = period_revs / f_ref.
Rigid coordinates obey r'' = phi_r^T F(t); their periodic, zero-mean solution is obtained from
three quadratures integrated alongside. The coefficient matrices are evaluated through
:meth:`LTVSystem.stiffness`, :meth:`~LTVSystem.damping` and :meth:`~LTVSystem.ste_force`,
independently of the harmonic-balance bookkeeping. Pure numerics, no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from math import gcd

import numpy as np

from ..core.errors import Problem, SolverError, SpecError
from ..core.threads import small_matrix_work
from ..model.system import LTVSystem
from .periodic import (check_speed, excitation_orders, external_force_coefficients, prepare,
                       stiffness_orders)

__all__ = ["ShootingResult", "periodic_solution", "floquet_multipliers", "minimal_period"]


def _gcd(orders) -> int:
    g = 0
    for k in orders:
        g = gcd(g, int(k))
    return g


def minimal_period(system: LTVSystem, speed_hz: float, *, external_force=None,
                   include_force: bool = True) -> float:
    """Shortest period [s] of K(theta(t)) (and of F(theta(t)) when ``include_force``).

    T / g with T = period_revs / f_ref and g the gcd of the non-zero orders present; T when
    nothing varies.
    """
    f = float(check_speed(speed_hz))
    orders = list(stiffness_orders(system))
    if include_force:
        orders += [k for k in excitation_orders(system, external_force) if k > 0]
    g = _gcd(orders)
    return system.period_revs / f / (g if g > 0 else 1)


class _Equations:
    """x' = A(t) x + b(t) in scaled elastic modal coordinates, plus rigid quadratures."""

    def __init__(self, system: LTVSystem, speed_hz: float, external_force):
        self.system = system
        self.prep = prepare(system, external_force)
        self.Omega = 2.0 * np.pi * speed_hz
        self.omega = np.sqrt(self.prep.omega2)
        ext = external_force_coefficients(system, external_force)
        self.ext = [(k, v) for k, v in ext.items()]
        self.N = system.period_revs
        P = self.prep.elastic
        self.K_support_modal = P.T @ np.asarray(system.K_support, dtype=float) @ P
        self.C_support_modal = P.T @ (system.support_damping() + system.gyroscopic(speed_hz)) @ P
        self.B_mesh = [np.asarray(m.W, dtype=float) @ P for m in system.meshes]

    def force(self, theta: float) -> np.ndarray:
        F = self.system.ste_force(theta)
        for k, v in self.ext:
            F = F + (1.0 if k == 0 else 2.0) * np.real(v * np.exp(1j * k * theta / self.N))
        return F

    def matrices(self, t: float):
        """A(t) (2n_e, 2n_e), b(t) (2n_e,) and the rigid force phi_r^T F (n_r,)."""
        th = self.Omega * t
        w, ne = self.omega, self.omega.size
        # K = K_support + sum W^T S(theta) W evaluated in the time domain (eqs. 15, 21, 29)
        Ke, Ce = self.K_support_modal.copy(), self.C_support_modal.copy()
        F = np.zeros(self.system.n_dof)
        for m, Bm in zip(self.system.meshes, self.B_mesh):
            Sm = m.S(th)
            Km = Bm.T @ Sm @ Bm
            Ke += Km
            Ce += m.damping * Km
            F += m.W.T @ (Sm[:, 0] * float(m.ste(th)))
        for k, v in self.ext:
            F = F + (1.0 if k == 0 else 2.0) * np.real(v * np.exp(1j * k * th / self.N))
        A = np.zeros((2 * ne, 2 * ne))
        A[:ne, ne:] = np.diag(w)
        A[ne:, :ne] = -Ke / w[:, None]
        A[ne:, ne:] = -(Ce * w[None, :]) / w[:, None]
        b = np.concatenate([np.zeros(ne), (self.prep.elastic.T @ F) / w])
        return A, b, self.prep.rigid.T @ F


def _integrate(eq: _Equations, period: float, columns: int, rtol: float, rigid: bool):
    """Integrate [X (2ne x columns), x_p, G1, G2, G3] over one period with DOP853."""
    ne, nr = eq.omega.size, eq.prep.n_rigid
    n2 = 2 * ne

    def rhs(t, y):
        A, b, fr = eq.matrices(t)
        X = y[:n2 * columns].reshape(n2, columns)
        out = [(A @ X).ravel()]
        if rigid:
            xp = y[n2 * columns:n2 * (columns + 1)]
            G = y[n2 * (columns + 1):].reshape(3, nr)
            out += [A @ xp + b, fr, G[0], G[1]]
        return np.concatenate(out)

    y0 = [np.eye(n2, columns).ravel()]
    if rigid:
        y0 += [np.zeros(n2), np.zeros(3 * nr)]
    from scipy.integrate import solve_ivp  # here: importing gearbox costs no scipy
    sol = solve_ivp(rhs, (0.0, period), np.concatenate(y0), method="DOP853", rtol=rtol,
                    atol=rtol * 1e-3)
    if not sol.success:
        raise SolverError(f"shooting integration failed: {sol.message}")
    return sol.y[:, -1], sol.nfev


@dataclass(frozen=True, eq=False)
class ShootingResult:
    """Periodic solution and Floquet multipliers over one (minimal) period.

    Attributes
    ----------
    speed_hz : float
        Reference speed [Hz].
    period : float
        Integrated period P [s].
    q0, v0 : ndarray (n_dof,)
        Displacement and velocity of the periodic solution at t = 0 [m, rad; m/s, rad/s].
    monodromy : ndarray (2 n_e, 2 n_e)
        Phi in scaled elastic coordinates [eta, eta'/omega].
    multipliers : ndarray (2 n_e,)
        eig(Phi), sorted by decreasing modulus (rigid modes excluded: they are removed exactly).
    max_multiplier : float
        max |mu|.
    stable : bool
        max |mu| <= 1 + stability_tolerance.
    evaluations : int
        Right-hand-side evaluations of the integrator.
    """

    speed_hz: float
    period: float
    q0: np.ndarray
    v0: np.ndarray
    monodromy: np.ndarray
    multipliers: np.ndarray
    max_multiplier: float
    stable: bool
    evaluations: int
    rtol: float
    _equations: _Equations = field(repr=False)

    def time_history(self, t) -> np.ndarray:
        """q(t) [m, rad], shape (n_dof, n_t), for times t >= 0 [s] (taken modulo the period)."""
        eq = self._equations
        prep, w = eq.prep, eq.omega
        ne, nr = w.size, prep.n_rigid
        tt = np.mod(np.asarray(t, dtype=float).ravel(), self.period)
        order = np.argsort(tt)
        M = prep.M
        eta0 = prep.elastic.T @ M @ self.q0
        x0 = np.concatenate([eta0, (prep.elastic.T @ M @ self.v0) / w,
                             prep.rigid.T @ M @ self.q0, prep.rigid.T @ M @ self.v0])

        def rhs(t, y):
            A, b, fr = eq.matrices(t)
            return np.concatenate([A @ y[:2 * ne] + b, y[2 * ne + nr:], fr])

        from scipy.integrate import solve_ivp
        sol = solve_ivp(rhs, (0.0, self.period), x0, method="DOP853", rtol=self.rtol,
                        atol=self.rtol * 1e-3 * np.abs(x0).max(), t_eval=tt[order],
                        dense_output=False)
        if not sol.success:
            raise SolverError(f"shooting time history failed: {sol.message}")
        y = np.empty((x0.size, tt.size))
        y[:, order] = sol.y
        return prep.elastic @ y[:ne] + prep.rigid @ y[2 * ne:2 * ne + nr]


def _stable(mu, tol):
    m = float(np.abs(mu).max()) if mu.size else 0.0
    return m, bool(m <= 1.0 + tol)


@small_matrix_work
def periodic_solution(system: LTVSystem, speed_hz: float, *, period: float | None = None,
                      external_force=None, rtol: float = 1e-12,
                      stability_tolerance: float = 1e-6) -> ShootingResult:
    """Exact periodic solution by shooting with the monodromy matrix.

    Parameters
    ----------
    system : LTVSystem
    speed_hz : float
        Reference speed f_ref [Hz].
    period : float, optional
        Period to integrate [s]; default :func:`minimal_period`. Must be a period of K and F.
    external_force : dict, optional
        ``{dof: FourierSeries}`` added to the STE force (see :func:`gearbox.solve.harmonic_balance.solve`).
    rtol : float
        DOP853 relative tolerance (absolute tolerance rtol * 1e-3 on O(1) fundamental-matrix
        entries).
    stability_tolerance : float
        Slack on |mu| <= 1 for the ``stable`` flag (undamped decoupled modes have |mu| = 1).

    Raises
    ------
    SolverError
        I - Phi singular (a multiplier equal to 1: resonance with the period) or a non-zero mean
        force on a rigid mode (no periodic solution exists).
    """
    f = float(check_speed(speed_hz))
    P = minimal_period(system, f, external_force=external_force) if period is None else period
    if not np.isfinite(P) or P <= 0:
        raise SpecError([Problem("period", "must be finite and > 0 [s]", period)])
    eq = _Equations(system, f, external_force)
    ne, nr = eq.omega.size, eq.prep.n_rigid
    n2 = 2 * ne
    y, nfev = _integrate(eq, P, n2, rtol, rigid=True)
    Phi = y[:n2 * n2].reshape(n2, n2)
    xp = y[n2 * n2:n2 * (n2 + 1)]
    G1, G2, G3 = y[n2 * (n2 + 1):].reshape(3, nr)
    I_Phi = np.eye(n2) - Phi
    if n2 and np.linalg.cond(I_Phi) > 1e12:
        raise SolverError(f"I - Phi is singular at {f} Hz: a Floquet multiplier equals 1 "
                          "(resonance with the period)")
    x0 = np.linalg.solve(I_Phi, xp) if n2 else xp
    if nr:
        # impulse of the rigid force over the period, against the size of the whole force
        probe = [np.abs(eq.force(th)).max() * np.abs(eq.prep.rigid).max() for th in np.linspace(0, 6.28, 7)]
        if np.abs(G1).max() > 1e-8 * P * max(probe) and np.abs(G1).max() > 0:
            raise SolverError(f"non-zero mean force on a rigid mode (impulse {G1} over a period): "
                              "the train accelerates, no periodic solution exists")
    rv0 = -G2 / P                      # periodic rigid velocity: r(P) = r(0)
    r0 = -(rv0 * P / 2 + G3 / P)       # zero-mean gauge, as in harmonic balance
    P_e = eq.prep.elastic
    q0 = P_e @ x0[:ne] + eq.prep.rigid @ r0
    v0 = P_e @ (x0[ne:] * eq.omega) + eq.prep.rigid @ rv0
    mu = np.linalg.eigvals(Phi) if n2 else np.zeros(0, complex)
    mu = mu[np.argsort(-np.abs(mu))]
    mmax, stable = _stable(mu, stability_tolerance)
    return ShootingResult(f, P, q0, v0, Phi, mu, mmax, stable, nfev, rtol, eq)


@small_matrix_work
def floquet_multipliers(system: LTVSystem, speed_hz: float, *, rtol: float = 1e-10) -> np.ndarray:
    """Floquet multipliers over the stiffness period T / gcd(stiffness orders) (elastic modes).

    Sorted by decreasing modulus; |mu| > 1 flags parametric instability at this speed.
    """
    f = float(check_speed(speed_hz))
    P = minimal_period(system, f, include_force=False)
    eq = _Equations(system, f, None)
    n2 = 2 * eq.omega.size
    if n2 == 0:
        return np.zeros(0, complex)
    y, _ = _integrate(eq, P, n2, rtol, rigid=False)
    mu = np.linalg.eigvals(y.reshape(n2, n2))
    return mu[np.argsort(-np.abs(mu))]
