"""The reduced (Woodbury) Galerkin solve of the harmonic balance, batched over speeds (paper §5).

With the receptance H_k of the mean damped system the Galerkin unknowns reduce to the mesh
deflections z_k = W Q_k (eq. 35 after the Woodbury identity):

    z_k + W H_k W^T sum_l dS_{k-l} (I + i l w0 D) z_l = W H_k F_k,

one system of size 2 n_mesh c per residue class of c two-sided orders. Pure numerics: no I/O.
"""
from __future__ import annotations

import numpy as np

from .errors import SolverError
from ._periodic import Prepared

_MEMORY_ELEMENTS = 4_000_000  # complex elements per batched block matrix chunk (~64 MB)


def classes(prep: Prepared, hs: np.ndarray):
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


def solve_reduced(prep: Prepared, hs: np.ndarray, w0: np.ndarray, C_out: np.ndarray,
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
    for idx in classes(prep, hs):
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


def rigid_coordinates(prep: Prepared, hs: np.ndarray, w0: np.ndarray, F_hs: np.ndarray) -> np.ndarray:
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


def force_matrix(prep: Prepared, orders: np.ndarray) -> np.ndarray:
    """F_k for the given (two-sided) orders, shape (n_dof, n)."""
    F = np.zeros((prep.n_dof, orders.size), dtype=complex)
    for i, k in enumerate(orders):
        v = prep.force.get(abs(int(k)))
        if v is not None:
            F[:, i] = v if k >= 0 else np.conj(v)
    return F


def one_sided(hs: np.ndarray, H: np.ndarray) -> np.ndarray:
    return np.searchsorted(hs, H)
