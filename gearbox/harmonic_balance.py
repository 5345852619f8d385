"""Periodic steady state of the LTV equations by multi-term harmonic balance (paper §5, eqs. 31-38).

At constant reference speed f_ref [Hz] (Omega = 2 pi f_ref, theta = Omega t) every coefficient of

    M q'' + C(theta) q' + K(theta) q = F(theta),    K = K_support + W^T S(theta) W,  C = W^T D S W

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

Rigid modes (null space of the mean stiffness, shared by every W_m) decouple exactly: their k = 0
component is a gauge (set to 0) and for k != 0  -k^2 w0^2 r_k = phi_r^T F_k. No grounding spring.

Pure numerics: no I/O. The shooting verification lives in :mod:`gearbox.shooting`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from math import gcd
from typing import Callable

import numpy as np
import scipy.linalg

from .errors import Problem, SolverError, SpecError
from .fourier import FourierSeries
from .system import LTVSystem

from ._periodic import (Prepared, check_speed, excitation_orders, prepare, stiffness_orders,
                        two_sided)

__all__ = ["HarmonicSet", "SteadyState", "solve", "solve_full", "newton_iterate", "lti_system",
           "lti_response", "speed_map", "prepare", "stiffness_orders", "excitation_orders"]

_MEMORY_ELEMENTS = 4_000_000  # complex elements per batched block matrix chunk (~64 MB)


# ---------------------------------------------------------------------------------------------
# harmonic sets
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class HarmonicSet:
    """Non-negative base orders kept in the response (order 0, the mean, is always included).

    Attributes
    ----------
    orders : ndarray of int, shape (n_h,)
        Distinct base orders, ascending, ``orders[0] == 0``. Order k is k / period_revs cycles per
        reference revolution.
    """

    orders: np.ndarray

    def __post_init__(self):
        raw = np.asarray(self.orders).ravel()
        problems = []
        if raw.size == 0:
            problems.append(Problem("harmonics.orders", "must not be empty", []))
        elif not np.all(np.isfinite(raw.astype(float))) or np.any(raw.astype(float) % 1 != 0):
            problems.append(Problem("harmonics.orders", "must be integers", raw.tolist()))
        elif np.any(raw < 0):
            problems.append(Problem("harmonics.orders", "must be >= 0",
                                    raw[raw < 0].astype(int).tolist()))
        if problems:
            raise SpecError(problems)
        k = np.unique(np.concatenate([[0], raw.astype(np.int64)]))
        object.__setattr__(self, "orders", k)

    # construction -------------------------------------------------------------------------
    @classmethod
    def from_orders(cls, orders) -> "HarmonicSet":
        """A user list of base orders."""
        return cls(np.asarray(list(orders)))

    @classmethod
    def complete(cls, max_order: int, fundamental: int = 1) -> "HarmonicSet":
        """All multiples of ``fundamental`` up to ``max_order`` (a complete Fourier basis).

        ``fundamental`` is the base order of the excitation's fundamental: 1 for the exact common
        period (34 pinion revolutions of a 27/34 pair), the mesh order for mesh-only excitation.
        """
        problems = []
        if int(fundamental) != fundamental or fundamental < 1:
            problems.append(Problem("harmonics.fundamental", "must be an integer >= 1",
                                    fundamental))
        if int(max_order) != max_order or max_order < 0:
            problems.append(Problem("harmonics.max_order", "must be an integer >= 0", max_order))
        if problems:
            raise SpecError(problems)
        return cls(np.arange(0, int(max_order) + 1, int(fundamental)))

    @classmethod
    def paper(cls, mesh_harmonics: int, shaft_harmonics: int, mesh_order: int,
              shaft_orders, cross_terms: bool = True) -> "HarmonicSet":
        """The paper's (n_s, n_m) set, eq. (38): |n f_m + m f_s1 + m' f_s2 + ...|.

        Parameters
        ----------
        mesh_harmonics : int
            n_m; n = 0 .. n_m (n = 0 gives the shaft orders themselves).
        shaft_harmonics : int
            n_s; every shaft index runs over -n_s .. n_s.
        mesh_order : int
            Base order of mesh order 1 (f_m).
        shaft_orders : sequence of int
            Base orders of shaft order 1 of each gear (f_s1, f_s2, ...).
        cross_terms : bool
            True: combinations of all shafts' sidebands (MODEL.md §5 reading of eq. 38); False:
            one shaft at a time, as eq. (38) is printed (sum over l of n f_m + m f_s^l).
        """
        so = np.atleast_1d(np.asarray(shaft_orders))
        problems = []
        for name, v in (("mesh_harmonics", mesh_harmonics), ("shaft_harmonics", shaft_harmonics)):
            if int(v) != v or v < 0:
                problems.append(Problem(f"harmonics.{name}", "must be an integer >= 0", v))
        if int(mesh_order) != mesh_order or mesh_order < 1:
            problems.append(Problem("harmonics.mesh_order", "must be an integer >= 1", mesh_order))
        if so.size == 0 or np.any(so < 1) or np.any(so.astype(float) % 1 != 0):
            problems.append(Problem("harmonics.shaft_orders", "must be integers >= 1",
                                    so.tolist()))
        if problems:
            raise SpecError(problems)
        ns = int(shaft_harmonics)
        m = np.arange(-ns, ns + 1)
        if cross_terms:
            side = np.zeros(1, dtype=np.int64)
            for s in so.astype(np.int64):
                side = (side[:, None] + s * m[None, :]).ravel()
        else:
            side = np.concatenate([[0]] + [s * m for s in so.astype(np.int64)])
        n = np.arange(int(mesh_harmonics) + 1) * int(mesh_order)
        return cls(np.abs((n[:, None] + side[None, :]).ravel()))

    @classmethod
    def closure(cls, system: LTVSystem, depth: int, *, external_force=None,
                max_order: int | None = None) -> "HarmonicSet":
        """Orders generated from the excitation orders by ``depth`` convolutions with the stiffness.

        Start from {0} and the orders of F (STE force a0 e, a1 e and external force); each step
        adds |k +- s| for every stiffness-variation order s. With ``max_order`` the set is capped.
        """
        if int(depth) != depth or depth < 0:
            raise SpecError([Problem("harmonics.depth", "must be an integer >= 0", depth)])
        s = stiffness_orders(system)
        k = np.unique(np.concatenate([[0], excitation_orders(system, external_force)]))
        for _ in range(int(depth)):
            if s.size == 0:
                break
            k = np.unique(np.abs(np.concatenate([k, (k[:, None] + s[None, :]).ravel(),
                                                 (k[:, None] - s[None, :]).ravel()])))
            if max_order is not None:
                k = k[k <= max_order]
        return cls(k)

    # use ---------------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.orders.size)

    def __or__(self, other: "HarmonicSet") -> "HarmonicSet":
        return HarmonicSet(np.concatenate([self.orders, other.orders]))

    def two_sided(self) -> np.ndarray:
        """Orders -k_max .. k_max of the two-sided (complex) basis, shape (2 n_h - 1,)."""
        return two_sided(self.orders)


def _as_set(harmonics) -> HarmonicSet:
    return harmonics if isinstance(harmonics, HarmonicSet) else HarmonicSet.from_orders(harmonics)


# ---------------------------------------------------------------------------------------------
# result
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class SteadyState:
    """Periodic steady-state response, q(t) = Q_0 + 2 Re sum_{k>0} Q_k exp(i k w0 t).

    Attributes
    ----------
    harmonics : ndarray of int, shape (n_h,)
        Base orders k (ascending, first 0).
    Q : ndarray of complex, shape (n_dof, n_h)
        Displacement coefficients [m, rad].
    speed_hz : float
        Reference-gear speed f_ref [Hz].
    period_revs : int
        Reference revolutions in the common period.
    dof_names : tuple of str
    residual_norm : float
        r.m.s. over the period of M^-1 R(t), R = M q'' + C q' + K q - F the residual of eq. (34),
        relative to the r.m.s. of M^-1 F (the eq. (37) mean-square norm). Evaluated exactly
        (Parseval over every order the residual contains), equal to a fine-grid evaluation.
    error_estimate : float
        Truncation error estimate: the mean-system response to the residual at the orders just
        outside the set (one block-Jacobi correction of the enlarged set), r.m.s. in
        mass-normalised modal coordinates, relative to the dynamic response.
    model : str
        "LTV" or "LTI".
    """

    harmonics: np.ndarray
    Q: np.ndarray
    speed_hz: float
    period_revs: int
    dof_names: tuple
    residual_norm: float = float("nan")
    error_estimate: float = float("nan")
    model: str = "LTV"

    @property
    def period(self) -> float:
        """Common period T [s]."""
        return self.period_revs / self.speed_hz

    @property
    def base_angular_frequency(self) -> float:
        """w0 = 2 pi f_ref / period_revs [rad/s]."""
        return 2.0 * np.pi * self.speed_hz / self.period_revs

    @property
    def frequencies_hz(self) -> np.ndarray:
        """Frequency of each harmonic [Hz], shape (n_h,)."""
        return self.harmonics * self.speed_hz / self.period_revs

    def coefficients(self, derivative: int = 0) -> np.ndarray:
        """(i k w0)^p Q_k: displacement (p=0), velocity (1), acceleration (2), shape (n_dof, n_h)."""
        return self.Q * (1j * self.harmonics * self.base_angular_frequency) ** int(derivative)

    @property
    def velocity(self) -> np.ndarray:
        """Velocity coefficients [m/s, rad/s], shape (n_dof, n_h)."""
        return self.coefficients(1)

    def _index(self, dof) -> int:
        if isinstance(dof, str):
            try:
                return self.dof_names.index(dof)
            except ValueError:
                raise SpecError([Problem("dof", "unknown DOF name", dof)]) from None
        if int(dof) != dof or not -self.Q.shape[0] <= dof < self.Q.shape[0]:
            raise SpecError([Problem("dof", f"must be a DOF index < {self.Q.shape[0]}", dof)])
        return int(dof)

    def time_history(self, t=None, *, points_per_period: int = 256, derivative: int = 0):
        """Evaluate the response.

        Parameters
        ----------
        t : array_like, optional
            Times [s]; default ``points_per_period`` equally spaced points over one period.
        derivative : int
            0 displacement, 1 velocity, 2 acceleration.

        Returns
        -------
        t : ndarray (n_t,) [s]
        q : ndarray (n_dof, n_t)
        """
        if t is None:
            t = np.arange(int(points_per_period)) * self.period / int(points_per_period)
        t = np.asarray(t, dtype=float)
        weight = np.where(self.harmonics == 0, 1.0, 2.0)
        phase = np.exp(1j * np.multiply.outer(self.harmonics * self.base_angular_frequency, t))
        return t, np.real((self.coefficients(derivative) * weight) @ phase)

    def rms(self, dof=None):
        """r.m.s. of the dynamic part (k > 0) of one DOF (name or index), or of all (array)."""
        ms = 2.0 * np.sum(np.abs(self.Q[:, self.harmonics > 0]) ** 2, axis=1)
        return np.sqrt(ms) if dof is None else float(np.sqrt(ms[self._index(dof)]))

    def spectrum(self, dof):
        """(frequencies [Hz], single-sided amplitudes): |Q_0| at 0 Hz, 2|Q_k| (peak) above."""
        i = self._index(dof)
        amp = np.where(self.harmonics == 0, 1.0, 2.0) * np.abs(self.Q[i])
        return self.frequencies_hz, amp


# ---------------------------------------------------------------------------------------------
# the reduced (Woodbury) Galerkin solve, batched over speeds
# ---------------------------------------------------------------------------------------------
def _classes(prep: Prepared, hs: np.ndarray):
    """Residue classes of the two-sided orders modulo the gcd of the stiffness orders.

    Returns a list of index arrays into ``hs``, one per pair of conjugate classes (the class
    holding -k of each member is solved by conjugation).
    """
    g = prep.order_gcd
    key = hs % g if g > 0 else hs
    conj_key = (-hs) % g if g > 0 else -hs
    done, out = set(), []
    for kk in np.unique(key):
        if kk in done:
            continue
        ck = int(conj_key[np.nonzero(key == kk)[0][0]])
        done.update({int(kk), ck})
        out.append(np.nonzero(key == kk)[0])
    return out


def _toeplitz(prep: Prepared, ks: np.ndarray) -> np.ndarray:
    """dS_{k-l} blocks (variation only) for one class, shape (c, c, r, r)."""
    c, r = ks.size, prep.rank
    T = np.zeros((c, c, r, r), dtype=complex)
    diff = ks[:, None] - ks[None, :]
    for i, j in zip(*np.nonzero(diff)):
        d = int(diff[i, j])
        Sd = prep.S.get(abs(d))
        if Sd is not None:
            T[i, j] = Sd if d > 0 else np.conj(Sd)
    return T


def _receptances(prep: Prepared, omega: np.ndarray, f_eta: np.ndarray, C_out: np.ndarray):
    """Mean-system receptance products for harmonics at angular frequencies omega (..., c).

    Returns R = B H B^T (..., c, r, r), P = B H f (..., c, r), Yf = C_out H f (..., c, o),
    Yg = C_out H B^T (..., c, o, r), with H the elastic modal receptance and f = f_eta
    (broadcastable to (..., c, n_e)).
    """
    B = prep.B
    if prep.modal is not None:
        lam, Vtop, Vbot_inv = prep.modal
        d = 1.0 / (1j * omega[..., None] - lam)                       # (S, c, 2n_e)
        U, L = B @ Vtop, Vbot_inv @ B.T                               # (r, 2n_e), (2n_e, r)
        LF = f_eta @ Vbot_inv.T                                       # (c, 2n_e)
        CV = C_out @ Vtop
        dLF = d * LF
        R = (U * d[..., None, :]) @ L
        P = dLF @ U.T
        Yf = dLF @ CV.T
        Yg = (CV * d[..., None, :]) @ L
        return R, P, Yf, Yg
    # direct fallback for (nearly) defective damped eigenvectors
    n_e = prep.n_elastic
    Z = (np.diag(prep.omega2) - omega[..., None, None] ** 2 * np.eye(n_e)
         + 1j * omega[..., None, None] * prep.C_modal)
    rhs = np.concatenate([f_eta[..., None], np.broadcast_to(B.T, f_eta.shape[:-1] + B.T.shape)],
                         axis=-1)
    X = np.linalg.solve(Z, np.broadcast_to(rhs, Z.shape[:-2] + rhs.shape[-2:]))
    return B @ X[..., 1:], (B @ X[..., :1])[..., 0], (C_out @ X[..., :1])[..., 0], C_out @ X[..., 1:]


def _solve_reduced(prep: Prepared, hs: np.ndarray, w0: np.ndarray, C_out: np.ndarray,
                   F_hs: np.ndarray) -> np.ndarray:
    """Elastic response C_out eta_k for every two-sided order, shape (S, o, n_hs).

    F_hs (n_dof, n_hs) are the force coefficients; w0 (S,) base angular frequencies [rad/s].
    Classes without force have the exact solution 0; classes of equal size are batched.
    """
    S, o, r = w0.size, C_out.shape[0], prep.rank
    out = np.zeros((S, o, hs.size), dtype=complex)
    f_eta_all = (prep.elastic.T @ F_hs).T                             # (n_hs, n_e)
    index = {int(k): i for i, k in enumerate(hs)}
    groups: dict = {}
    for idx in _classes(prep, hs):
        if np.any(f_eta_all[idx]):
            groups.setdefault(idx.size, []).append(idx)
    for c, members in groups.items():
        idx = np.array(members)                                       # (n_cls, c)
        ks = hs[idx]
        N = c * r
        T0 = np.array([_toeplitz(prep, k) for k in ks])               # (n_cls, c, c, r, r)
        T1 = T0 * (ks[:, None, :, None, None] * prep.D)
        coupled = bool(np.any(T0))
        f_eta = f_eta_all[idx]                                        # (n_cls, c, n_e)
        chunk = max(1, _MEMORY_ELEMENTS // max(1, idx.shape[0] * c * c * r * r * 3))
        for s0 in range(0, S, chunk):
            w = w0[s0:s0 + chunk]
            R, P, Yf, Yg = _receptances(prep, w[:, None, None] * ks, f_eta, C_out)
            if coupled:
                TE = T0 + 1j * w[:, None, None, None, None, None] * T1   # (s, n, c, c, r, r)
                # block (k, l) = R_k dS_{k-l} E_l; r = 2 per mesh, so sum explicitly
                TEm = TE.transpose(0, 1, 2, 4, 3, 5).reshape(w.size, idx.shape[0], c, r, N)
                G = (R @ TEm).reshape(w.size, idx.shape[0], N, N) + np.eye(N)
                try:
                    z = np.linalg.solve(G, P.reshape(w.size, idx.shape[0], N, 1))
                except np.linalg.LinAlgError as exc:
                    raise SolverError(f"singular harmonic balance matrix at w0 = {w} rad/s") \
                        from exc
                z = z[..., 0].reshape(w.size, idx.shape[0], c, r)
                g = (TEm.reshape(w.size, idx.shape[0], N, N)
                     @ z.reshape(w.size, idx.shape[0], N, 1)).reshape(w.size, idx.shape[0], c, r)
                vals = Yf - np.einsum("snkob,snkb->snko", Yg, g, optimize=True)
            else:
                vals = Yf
            for n, cls in enumerate(idx):
                out[s0:s0 + chunk, :, cls] = vals[:, n].transpose(0, 2, 1)
                conj_idx = [index[-int(k)] for k in hs[cls]]
                out[s0:s0 + chunk, :, conj_idx] = np.conj(vals[:, n].transpose(0, 2, 1))
    return out


def _rigid(prep: Prepared, hs: np.ndarray, w0: np.ndarray, F_hs: np.ndarray) -> np.ndarray:
    """Rigid-mode coordinates r_k = -phi_r^T F_k / (k w0)^2, r_0 = 0 (gauge), shape (S, n_r, n_hs)."""
    fr = prep.rigid.T @ F_hs                                          # (n_r, n_hs)
    if prep.n_rigid and np.any(hs == 0):
        f0 = np.abs(fr[:, hs == 0]).max()
        scale = np.abs(prep.M @ prep.rigid).max() * max(np.abs(F_hs).max(), 1e-300)
        if f0 > 1e-9 * scale:
            raise SolverError(f"mean force {f0:.3e} on a rigid (zero-frequency) mode: the train "
                              "accelerates, no periodic solution exists")
    kw = np.multiply.outer(w0, hs)                                    # (S, n_hs)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = -fr[None] / (kw ** 2)[:, None, :]
    r[:, :, hs == 0] = 0.0
    return r


def _force_matrix(prep: Prepared, orders: np.ndarray) -> np.ndarray:
    """F_k for the given (two-sided) orders, shape (n_dof, n)."""
    F = np.zeros((prep.n_dof, orders.size), dtype=complex)
    for i, k in enumerate(orders):
        v = prep.force.get(abs(int(k)))
        if v is not None:
            F[:, i] = v if k >= 0 else np.conj(v)
    return F


def _one_sided(hs: np.ndarray, H: np.ndarray) -> np.ndarray:
    return np.searchsorted(hs, H)


def solve(system: LTVSystem, speed_hz: float, harmonics, *, external_force=None,
          prepared: Prepared | None = None) -> SteadyState:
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

    Returns
    -------
    SteadyState
    """
    H = _as_set(harmonics).orders
    f = float(check_speed(speed_hz))
    prep = prepared if prepared is not None else prepare(system, external_force)
    w0 = np.array([2.0 * np.pi * f / system.period_revs])
    hs = two_sided(H)
    F_hs = _force_matrix(prep, hs)
    eta = _solve_reduced(prep, hs, w0, np.eye(prep.n_elastic), F_hs)[0]
    Q = prep.elastic @ eta + prep.rigid @ _rigid(prep, hs, w0, F_hs)[0]
    Q = Q[:, _one_sided(hs, H)]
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
    pos = {int(k): i for i, k in enumerate(hs)}
    g = np.zeros((prep.rank, targets.size), dtype=complex)
    for j, Sj in prep.S.items():
        for jj, Sjj in ((j, Sj),) if j == 0 else ((j, Sj), (-j, np.conj(Sj))):
            idx = np.array([pos.get(int(k - jj), -1) for k in targets])
            ok = idx >= 0
            g[:, ok] += Sjj @ Ez[:, idx[ok]]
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
    R = (_force_matrix(prep, targets) - prep.K_support @ Qt + (kw ** 2) * (prep.M @ Qt)
         - _mesh_force(prep, hs, Qs, w0, targets))
    F = _force_matrix(prep, targets)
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


def solve_full(system: LTVSystem, speed_hz: float, harmonics, *, external_force=None) -> SteadyState:
    """Reference Galerkin solve in physical coordinates, size n_dof |H two-sided| (+ gauge).

    The block-Toeplitz matrix uses the total S_{k-l} (mean included) and K_support directly; the
    rigid modes are fixed by the gauge phi_r^T M Q_0 = 0 through Lagrange multipliers. Slow; for
    verifying :func:`solve`.
    """
    H = _as_set(harmonics).orders
    f = float(check_speed(speed_hz))
    prep = prepare(system, external_force)
    w0 = 2.0 * np.pi * f / system.period_revs
    hs = two_sided(H)
    n, nh, nr = prep.n_dof, hs.size, prep.n_rigid
    A = np.zeros((n * nh + nr, n * nh + nr), dtype=complex)
    WT = prep.W.T
    for a, k in enumerate(hs):
        A[a * n:(a + 1) * n, a * n:(a + 1) * n] += prep.K_support - (k * w0) ** 2 * prep.M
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
    rhs = np.concatenate([_force_matrix(prep, hs).T.ravel(), np.zeros(nr)])
    x = scipy.linalg.solve(A, rhs)
    Q = x[:n * nh].reshape(nh, n).T[:, _one_sided(hs, H)]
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
    F^+ = (F^T F)^-1 F^T (MODEL.md §8: the printed F^T (F F^T)^-1 is singular when there are more
    samples than coefficients). The Jacobian is eq. (36a). For this linear system the first
    Newton step lands on the solution; the default sample count makes the projection alias-free,
    so that solution equals :func:`solve`'s.

    Returns
    -------
    state : SteadyState
    history : list of float
        Projected residual norm |F^+ R| before each iteration and after the last [N/(kg^0.5)].
    """
    H = _as_set(harmonics).orders
    f = float(check_speed(speed_hz))
    prep = prepare(system, external_force)
    N = system.period_revs
    w0 = 2.0 * np.pi * f / N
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
    Cj = np.array([Pe.T @ system.damping(th) @ Pe for th in theta])
    # the force is sampled with all its orders: those outside H are part of the residual
    ks_f = two_sided(np.unique(np.concatenate([[0], sorted(prep.force)])).astype(np.int64))
    F_hs = _force_matrix(prep, ks_f)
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
    Q = prep.elastic @ eta + (prep.rigid @ _rigid(prep, hs, np.array([w0]),
                                                  _force_matrix(prep, hs))[0])[:, _one_sided(hs, H)]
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
def lti_system(system: LTVSystem) -> LTVSystem:
    """The LTI model of MODEL.md §6: mean stiffness, excitation a0_mean e(theta) (and a1_mean e)."""
    N = system.period_revs
    meshes = tuple(dataclasses.replace(m, a0=FourierSeries.constant(m.a0.mean, N),
                                       a1=FourierSeries.constant(m.a1.mean, N),
                                       a2=FourierSeries.constant(m.a2.mean, N))
                   for m in system.meshes)
    return dataclasses.replace(system, meshes=meshes)


def lti_response(system: LTVSystem, speed_hz: float, harmonics, *,
                 external_force=None) -> SteadyState:
    """LTI response: receptance of the mean system, all modes, to kbar e(theta) (+ Q)."""
    st = solve(lti_system(system), speed_hz, harmonics, external_force=external_force)
    return dataclasses.replace(st, model="LTI")


def speed_map(system: LTVSystem, speeds_hz, harmonics, dof, *, model: str = "LTV",
              external_force=None) -> np.ndarray:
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

    Returns
    -------
    ndarray (n_s,)
        r.m.s. of q_dof - mean over the period [m or rad]. Speeds are solved in batches (one
        batched LU per harmonic class), without diagnostics.
    """
    if model not in ("LTV", "LTI"):
        raise SpecError([Problem("model", "must be 'LTV' or 'LTI'", model)])
    speeds = check_speed(speeds_hz, "speeds_hz").ravel()
    sys_ = lti_system(system) if model == "LTI" else system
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
        sets = [_as_set(harmonics(s)).orders for s in speeds]
    else:
        sets = [_as_set(harmonics).orders] * speeds.size
    groups: dict = {}
    for j, H in enumerate(sets):
        groups.setdefault(tuple(H.tolist()), []).append(j)
    out = np.empty(speeds.size)
    for key, js in groups.items():
        H = np.array(key, dtype=np.int64)
        hs = two_sided(H)
        F_hs = _force_matrix(prep, hs)
        w0 = 2.0 * np.pi * speeds[js] / system.period_revs
        q = _solve_reduced(prep, hs, w0, prep.elastic[i:i + 1], F_hs)[:, 0]        # (S, n_hs)
        q = q + np.einsum("r,srk->sk", prep.rigid[i], _rigid(prep, hs, w0, F_hs))
        out[js] = np.sqrt(np.sum(np.abs(q[:, hs != 0]) ** 2, axis=1))
    if not np.all(np.isfinite(out)):
        raise SolverError("non-finite response in the speed map (undamped resonance)")
    return out
