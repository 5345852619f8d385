"""The reduced (Woodbury) Galerkin solve of the harmonic balance, batched over speeds (paper §5).

With the receptance H_k of the mean damped system the Galerkin unknowns reduce to the mesh
deflections z_k = W Q_k (eq. 35 after the Woodbury identity):

    z_k + W H_k W^T sum_l dS_{k-l} (I + i l w0 D) z_l = W H_k F_k,

one system of size 2 n_mesh c per residue class of c two-sided orders. Pure numerics: no I/O.
"""
from __future__ import annotations

from math import gcd

import numpy as np

from ..core.errors import SolverError
from .galerkin_gmres import (apply_sparse, solve_iterative, sparse_toeplitz, splits,
                             toeplitz_blocks)
from .periodic import CONDITION_LIMIT, Prepared

_MEMORY_ELEMENTS = 4_000_000  # complex elements per batched block matrix chunk (~64 MB)
# receptance elements (speeds x orders x modes) per chunk of the directly solved classes: ~1 MB,
# so that the element-wise receptance arithmetic stays in cache (a third faster on
# configuration 1, case II, than 64 MB chunks; the same to the bit, each speed is computed alone)
_CACHE_ELEMENTS = 65_536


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


def _receptances(prep: Prepared, omega: np.ndarray, f_eta: np.ndarray, C_out: np.ndarray,
                 w: np.ndarray | None = None, ks: np.ndarray | None = None):
    """Mean-system receptance products for harmonics at angular frequencies omega (S, ..., c).

    Returns R = B H B^T (..., c, r, r), P = B H f (..., c, r), Yf = C_out H f (..., c, o),
    Yg = C_out H B^T (..., c, o, r), with H the elastic modal receptance and f = f_eta
    (broadcastable to (..., c, n_e)). With a gyroscopic term (``prep.G_modal``) the damping of
    speed j is C_modal + w[j] G_modal: then omega = w[:, None, None] * ks, ``w`` (S,) the base
    angular frequencies [rad/s] and ``ks`` (n_cls, c) the orders.
    """
    B = prep.B
    if prep.G_modal is not None:
        per_order = _order_modes(prep, ks)
        if per_order is None:     # a (nearly) defective order: LU at every speed and order
            Cw = prep.C_modal + w[:, None, None, None, None] * prep.G_modal
            return _direct_receptances(prep, omega, f_eta, C_out, Cw)
        lam, Vt, Vb = per_order                 # (n, c, 2n_e), (n, c, n_e, 2n_e), (n, c, 2n_e, n_e)
        # order 0 (lambda = 1 on the first half): H = Omega^-2 at every speed
        moving = (ks != 0)[None, :, :, None]
        d = lam / (1.0 - w[:, None, None, None] * lam * moving)       # (S, n, c, 2n_e)
        U, L = B @ Vt, Vb @ B.T                                       # (n, c, r, 2n_e), (.., r)
        LF = np.einsum("ncjk,nck->ncj", Vb, f_eta)                    # (n, c, 2n_e)
        CV = C_out @ Vt                                               # (n, c, o, 2n_e)
        dLF = d * LF
        R = (U * d[..., None, :]) @ L
        P = np.einsum("sncj,ncrj->sncr", dLF, U)
        Yf = np.einsum("sncj,ncoj->snco", dLF, CV)
        Yg = (CV * d[..., None, :]) @ L
        return R, P, Yf, Yg
    if prep.modal is not None:
        lam, Vtop, Vbot_inv = prep.modal
        U, CV = B @ Vtop, C_out @ Vtop                                # (r, 2n_e), (o, 2n_e)
        # modes that neither the mesh rows nor the outputs see (below 1e-12 of the largest, the
        # rounding of the modal analysis, as forced_part judges couplings) add nothing to any
        # product: left out (out of plane of a spur pair: 16 of 22 modes of configuration 1)
        seen = _seen(U) | _seen(CV)
        if not seen.all():
            lam, U, CV, Vbot_inv = lam[seen], U[:, seen], CV[:, seen], Vbot_inv[seen]
        d = 1.0 / (1j * omega[..., None] - lam)                       # (S, c, 2n_e)
        L = Vbot_inv @ B.T                                            # (2n_e, r)
        LF = f_eta @ Vbot_inv.T                                       # (c, 2n_e)
        dLF = d * LF
        # every product is one matrix product over the modes, all harmonics and speeds as its
        # rows: R_..ab = sum_m d_..m U_am L_mb, Yg_..ob = sum_m d_..m CV_om L_mb (thousands of
        # r x r products otherwise, each a separate call)
        m, r, o = lam.size, U.shape[0], CV.shape[0]
        lead = d.shape[:-1]
        d2, dLF2 = d.reshape(-1, m), dLF.reshape(-1, m)
        R = (d2 @ (U.T[:, :, None] * L[:, None, :]).reshape(m, r * r)).reshape(*lead, r, r)
        P = (dLF2 @ U.T).reshape(*lead, r)
        Yf = (dLF2 @ CV.T).reshape(*lead, o)
        Yg = (d2 @ (CV.T[:, :, None] * L[:, None, :]).reshape(m, o * r)).reshape(*lead, o, r)
        return R, P, Yf, Yg
    # direct fallback for (nearly) defective damped eigenvectors
    return _direct_receptances(prep, omega, f_eta, C_out, prep.C_modal)


def _order_modes(prep: Prepared, ks: np.ndarray):
    """Per order k, the receptance of the gyroscopic mean system as a function of the base
    angular frequency w0: at omega = k w0,

        Z(w0) = Omega^2 - omega^2 I + i omega (C + w0 G)
              = Omega^2 + w0 (i k C) + w0^2 (i k G - k^2 I)

    (G = ``prep.G_modal``) is quadratic in w0, so with S = diag(omega_n), P = S^-1 i k C S^-1,
    Q = S^-1 (i k G - k^2 I) S^-1 and mu = 1 / w0, Z^-1 = w0^-2 S^-1 (mu^2 + mu P + Q)^-1 S^-1,
    whose companion matrix [[0, I], [-Q, -P]] = V diag(lambda) V^-1 gives
    H(w0) = S^-1 V_top diag(lambda / (1 - w0 lambda)) (V^-1)_bot S^-1 (the 1 / w0 part of
    mu^2 / (mu - lambda) vanishes exactly: V_top (V^-1)_bot = 0). One eigen-analysis per order
    serves every speed of a map, as the modal receptance does without gyroscopic term; order 0
    is H = Omega^-2. Decompositions are kept in ``prep.speed_cache`` by order.

    Returns (lambda, V_top S^-1-scaled, (V^-1)_bot scaled) gathered to ks.shape, or None when
    the eigenvectors of an order are worse conditioned than CONDITION_LIMIT.
    """
    ne = prep.n_elastic
    cache = prep.speed_cache if prep.speed_cache is not None else {}
    si = 1.0 / np.sqrt(prep.omega2)
    table = {}
    for k in np.unique(ks):
        key = ("order", int(k))
        entry = cache.get(key)
        if entry is None:
            if k == 0:
                # Z = Omega^2 at every speed: lambda = 1 on one half of the coordinates
                lam = np.concatenate([np.ones(ne), np.zeros(ne)]).astype(complex)
                Vt = np.hstack([np.diag(si), np.zeros((ne, ne))]).astype(complex)
                Vb = np.vstack([np.diag(si), np.zeros((ne, ne))]).astype(complex)
                entry = (lam, Vt, Vb)
            else:
                kk = float(k)
                Pm = (1j * kk) * (si[:, None] * prep.C_modal * si[None, :])
                Qm = si[:, None] * (1j * kk * prep.G_modal - kk * kk * np.eye(ne)) * si[None, :]
                Lc = np.block([[np.zeros((ne, ne)), np.eye(ne)], [-Qm, -Pm]])
                lam, V = np.linalg.eig(Lc)
                Vinv = np.linalg.inv(V)
                cond = np.abs(V).sum(axis=0).max() * np.abs(Vinv).sum(axis=0).max()
                entry = (None if not cond < CONDITION_LIMIT else
                         (lam, si[:, None] * V[:ne], Vinv[:, ne:] * si[None, :]))
            # bounded to about 128 MB (each entry 4 n_e^2 complex)
            if len(cache) >= max(64, int(128e6 // (64 * ne * ne + 32 * ne + 1))):
                cache.clear()
            cache[key] = entry
        if entry is None:
            return None
        table[int(k)] = entry
    flat = [table[int(k)] for k in ks.ravel()]
    shape = ks.shape
    return tuple(np.array([e[i] for e in flat]).reshape(shape + flat[0][i].shape)
                 for i in range(3))


def _direct_receptances(prep: Prepared, omega: np.ndarray, f_eta: np.ndarray,
                        C_out: np.ndarray, C_modal: np.ndarray):
    """:func:`_receptances` by LU of Omega^2 - omega^2 I + i omega C_modal (C_modal
    broadcastable to omega's shape + (n_e, n_e))."""
    B = prep.B
    n_e = prep.n_elastic
    Z = (np.diag(prep.omega2) - omega[..., None, None] ** 2 * np.eye(n_e)
         + 1j * omega[..., None, None] * C_modal)
    rhs = np.concatenate([f_eta[..., None], np.broadcast_to(B.T, f_eta.shape[:-1] + B.T.shape)],
                         axis=-1)
    X = np.linalg.solve(Z, np.broadcast_to(rhs, Z.shape[:-2] + rhs.shape[-2:]))
    return B @ X[..., 1:], (B @ X[..., :1])[..., 0], (C_out @ X[..., :1])[..., 0], C_out @ X[..., 1:]


def _seen(X: np.ndarray) -> np.ndarray:
    """Columns of X with an entry above 1e-12 of its largest (none when X is zero)."""
    a = np.abs(X)
    return a.max(axis=0, initial=0.0) > 1e-12 * max(a.max(initial=0.0), 1e-300)


def forced_part(prep: Prepared, f_eta: np.ndarray) -> Prepared:
    """The mesh rows that the force reaches, as a Prepared restricted to them.

    Rows couple through the stiffness blocks S_k (any order) and through the mean damped
    system (a row deflects the modes it touches; modes couple through the modal damping). A
    group of rows that no force reaches has z = 0 exactly (its equations are homogeneous), so
    it is left out: for a spur mesh with no offset (h = 0, a1 = 0) the rocking row (a2, with
    thousands of orders in Table 5 cases III/IV) decouples from the line-of-action row and
    carries no forced response (it matters for stability only). Returns ``prep`` itself when
    every row is kept. f_eta (n_orders, n_e) is the modal force at every order.
    """
    r, ne = prep.rank, prep.n_elastic
    if r == 0 or ne == 0:
        return prep
    # entries below 1e-12 of the largest are rounding of the modal analysis (~1e-16 measured on
    # configuration 1): a coupling that small changes the response by less than the solver's
    # own tolerance
    tiny = 1e-12
    Bm = np.abs(prep.B) > tiny * max(np.abs(prep.B).max(), 1e-300)             # (r, n_e)
    Cm = np.abs(prep.C_modal) > tiny * max(np.abs(prep.C_modal).max(), 1e-300)
    if prep.G_modal is not None:      # modes coupled by the gyroscopic term at any speed
        Cm |= np.abs(prep.G_modal) > tiny * max(np.abs(prep.G_modal).max(), 1e-300)
    Sm = np.zeros((r, r), dtype=bool)
    for Sk in prep.S.values():
        Sm |= np.abs(Sk) > 0
    # graph on rows + modes; label propagation to a fixed point (sizes are a few dozen)
    n = r + ne
    adj = np.zeros((n, n), dtype=bool)
    adj[:r, :r] = Sm
    adj[:r, r:] = Bm
    adj[r:, :r] = Bm.T
    adj[r:, r:] = Cm
    adj |= np.eye(n, dtype=bool)
    seed = np.zeros(n, dtype=bool)
    fa = np.abs(f_eta)
    seed[r:] = np.any(fa > tiny * max(fa.max(initial=0.0), 1e-300), axis=0)
    reach = seed
    while True:
        new = adj[reach].any(axis=0) | reach
        if np.array_equal(new, reach):
            break
        reach = new
    rows = np.nonzero(reach[:r])[0]
    if rows.size == r:
        return prep
    import dataclasses
    S = {}
    for k, Sk in prep.S.items():
        sub = Sk[np.ix_(rows, rows)]
        if k == 0 or np.any(sub):
            S[k] = sub
    g = 0
    for k in S:
        if k > 0:
            g = gcd(g, int(k))
    return dataclasses.replace(prep, W=prep.W[rows], B=prep.B[rows], D=prep.D[rows], S=S,
                               order_gcd=g)


def solve_reduced(prep: Prepared, hs: np.ndarray, w0: np.ndarray, C_out: np.ndarray,
                  F_hs: np.ndarray, tolerance: float | None = None,
                  statistics: dict | None = None, reduced: dict | None = None) -> np.ndarray:
    """Elastic response C_out eta_k for every two-sided order, shape (S, o, n_hs).

    F_hs (n_dof, n_hs) are the force coefficients; w0 (S,) base angular frequencies [rad/s].
    Classes without force have the exact solution 0; classes of equal size are batched.

    ``tolerance`` None: every coupled class by LU (exact to rounding). A float: classes of at
    least ITERATIVE_MIN_SIZE reduced unknowns that split into sub-classes modulo
    preconditioner_gcd are solved by GMRES preconditioned with those sub-classes' exact
    blocks (both in :mod:`gearbox.solve.galerkin_gmres`), to a relative residual
    ||P - G z|| / ||P|| <= tolerance of the reduced system; speeds that do not get there are
    solved by LU. ``statistics`` (a dict) receives the counts.

    ``reduced`` (a dict), when given, receives the mesh deflections z of this solve as
    ``orders`` (sorted two-sided orders of the forced classes solved, conjugate classes left
    out) and ``z`` (S, n_orders, r) (r: the mesh rows :func:`forced_part` keeps).
    When it already holds such a solve for the same speeds (a smaller harmonic set, see
    :func:`gearbox.solve.converged.converged_rms`), GMRES starts from it (orders it lacks start
    at 0): the same solution to the tolerance, reached in fewer steps. LU ignores it.
    """
    w0 = np.asarray(w0, dtype=float)
    S, o = w0.size, C_out.shape[0]
    out = np.zeros((S, o, hs.size), dtype=complex)
    f_eta_all = (prep.elastic.T @ F_hs).T                             # (n_hs, n_e)
    prep = forced_part(prep, f_eta_all)
    r = prep.rank
    start = reduced if reduced and reduced.get("z") is not None and \
        reduced["z"].shape[0] == S and reduced["z"].shape[2] == r else None
    solved_orders, solved_z = [], []
    index = {int(k): i for i, k in enumerate(hs)}
    groups: dict = {}
    for idx in classes(prep, hs):
        if np.any(f_eta_all[idx]):
            groups.setdefault(idx.size, []).append(idx)
    for c, members in groups.items():
        idx = np.array(members)                                       # (n_cls, c)
        ks = hs[idx]
        N = c * r
        f_eta = f_eta_all[idx]                                        # (n_cls, c, n_e)
        iterative = tolerance is not None and r > 0 and splits(prep, ks, N)
        if iterative:
            # large classes: sparse Toeplitz operator, never the dense (c r)^2 matrix
            A0 = [sparse_toeplitz(prep, k) for k in ks]
            coupled = any(a.nnz for a in A0)
            plans = [None] * len(ks)           # layouts and operators, made at the first chunk
            # the Krylov basis, no G: half as large for a class solved in its real form
            symmetric = all(np.array_equal(-k[::-1], k) for k in ks)
            per_speed = idx.shape[0] * N * (40 if symmetric else 70)
        else:
            T0 = np.array([toeplitz_blocks(prep, k) for k in ks])     # (n_cls, c, c, r, r)
            T1 = T0 * (ks[:, None, :, None, None] * prep.D)
            coupled = bool(np.any(T0))
            per_speed = idx.shape[0] * c * c * r * r * 3
        if prep.speed_dependent:     # room for the LU fallback of _receptances (Z per speed)
            per_speed += idx.shape[0] * c * prep.n_elastic * (prep.n_elastic + r + 1)
        # where each class's orders and their conjugates go in the output, all classes at once
        flat = idx.ravel()
        conj_flat = np.array([index[-int(k)] for k in hs[flat]], dtype=np.int64)
        chunk = max(1, _MEMORY_ELEMENTS // max(1, per_speed))
        if not iterative and not prep.speed_dependent:
            chunk = max(1, min(chunk, _CACHE_ELEMENTS // max(1, idx.size * prep.n_elastic * 2)))
        # kept for every forced class (uncoupled ones too: their z = P is what spills out of
        # the set through the stiffness, see spill_over)
        z_all = np.zeros((S, idx.size, r), dtype=complex) if reduced is not None else None
        guess = _guess(start, ks) if iterative and coupled else None
        for s0 in range(0, S, chunk):
            w = w0[s0:s0 + chunk]
            R, P, Yf, Yg = _receptances(prep, w[:, None, None] * ks, f_eta, C_out, w, ks)
            if coupled and iterative:
                z = solve_iterative(prep, ks, A0, R, P, w, float(tolerance), statistics,
                                    None if guess is None else guess[s0:s0 + chunk], plans)
                g = apply_sparse(prep, ks, A0, w, z)
                vals = Yf - np.einsum("snkob,snkb->snko", Yg, g, optimize=True)
            elif coupled:
                TE = T0 + 1j * w[:, None, None, None, None, None] * T1   # (s, n, c, c, r, r)
                # block (k, l) = R_k dS_{k-l} E_l; r = 2 per mesh, so sum explicitly
                TEm = TE.transpose(0, 1, 2, 4, 3, 5).reshape(w.size, idx.shape[0], c, r, N)
                # one row (a spur mesh's line of action): R is a scalar per order, and the
                # product an element-wise one (the same numbers, without a call per order)
                RT = R * TEm if r == 1 else R @ TEm
                G = RT.reshape(w.size, idx.shape[0], N, N) + np.eye(N)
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
                z = P
            if z_all is not None:
                z_all[s0:s0 + chunk] = z.reshape(w.size, idx.size, r)
            block = vals.transpose(0, 3, 1, 2).reshape(w.size, o, -1)    # (s, o, n c)
            out[s0:s0 + chunk, :, flat] = block
            out[s0:s0 + chunk, :, conj_flat] = np.conj(block)
        if z_all is not None:
            solved_orders.append(ks.ravel())
            solved_z.append(z_all)
    if reduced is not None:
        orders = np.concatenate(solved_orders) if solved_orders else np.zeros(0, dtype=np.int64)
        z = np.concatenate(solved_z, axis=1) if solved_z else np.zeros((S, 0, r), dtype=complex)
        order = np.argsort(orders)
        reduced.update(orders=orders[order], z=z[:, order])
    return out


def _guess(start, ks):
    """Initial z (S, n_cls, c, r) for the classes ks (n_cls, c) from a solve of a smaller set
    (``reduced`` of :func:`solve_reduced`); None without one."""
    if start is None or start["orders"].size == 0:
        return None
    known = start["orders"]
    pos = np.minimum(np.searchsorted(known, ks), known.size - 1)
    have = known[pos] == ks                                          # (n_cls, c)
    if not have.any():
        return None
    S, r = start["z"].shape[0], start["z"].shape[2]
    g = np.zeros((S,) + ks.shape + (r,), dtype=complex)
    g[:, have] = start["z"][:, pos[have]]
    return g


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


def spill_over(prep: Prepared, hs: np.ndarray, w0: np.ndarray, C_out: np.ndarray,
               F_hs: np.ndarray, reduced: dict) -> np.ndarray:
    """First-order response outside a harmonic set: r.m.s. of each output at the orders the
    time-varying stiffness couples to the set but the set leaves out, shape (S, o).

    With z_l (l in hs) the mesh deflections of the truncated solve (``reduced`` of
    :func:`solve_reduced` for the same speeds, set and force), the reduced equation of an order
    k outside the set with no force there (every excitation order is in the set) is, to first
    order in what the set misses,

        z_k = -R_k g_k,   g_k = sum_l dS_{k-l} (I + i l w0 D) z_l,

    and the outputs' response there y_k = -C_out H_k B^T g_k (the same receptances as the
    solve). The r.m.s. is over the two-sided orders (y_{-k} = conj y_k, Parseval) [m or rad].
    Orders two or more coupling steps from the set (reached only through orders outside it)
    are not in the estimate.
    """
    from scipy import sparse  # here: importing gearbox costs no scipy
    w0 = np.asarray(w0, dtype=float)
    S, o = w0.size, C_out.shape[0]
    prep = forced_part(prep, (prep.elastic.T @ F_hs).T)
    r = prep.rank
    s = np.array([k for k, Sk in prep.S.items() if k > 0 and np.any(Sk)], dtype=np.int64)
    if S == 0 or r == 0 or s.size == 0 or reduced.get("z") is None or reduced["z"].size == 0:
        return np.zeros((S, o))
    # the truncated solution on every two-sided order (conjugate classes by conjugation,
    # classes without force are zero)
    zf = np.zeros((S, hs.size, r), dtype=complex)
    known = reduced["orders"]
    zf[:, np.searchsorted(hs, -known)] = np.conj(reduced["z"])
    zf[:, np.searchsorted(hs, known)] = reduced["z"]
    Ez = zf + 1j * (w0[:, None, None] * hs[None, :, None]) * (prep.D * zf)
    reach = np.unique(np.abs((hs[:, None] + s[None, :]).ravel()))
    out = reach[~np.isin(reach, hs)]                      # positive orders outside the set
    if out.size == 0:
        return np.zeros((S, o))
    union = np.union1d(hs, out)
    A = sparse_toeplitz(prep, union)
    rows = (np.searchsorted(union, out)[:, None] * r + np.arange(r)).ravel()
    cols = (np.searchsorted(union, hs)[:, None] * r + np.arange(r)).ravel()
    A = sparse.csr_matrix(A[rows][:, cols])
    g = (A @ Ez.reshape(S, -1).T).T.reshape(S, out.size, r)
    f_eta = np.zeros((1, out.size, prep.n_elastic))
    ms = np.zeros((S, o))
    chunk = max(1, _MEMORY_ELEMENTS // max(1, out.size * (2 * prep.n_elastic + o * r)))
    for s0 in range(0, S, chunk):
        w = w0[s0:s0 + chunk]
        _, _, _, Yg = _receptances(prep, w[:, None, None] * out[None, :], f_eta, C_out, w,
                                   out[None, :])
        y = np.einsum("skob,skb->sko", Yg[:, 0], g[s0:s0 + chunk], optimize=True)
        ms[s0:s0 + chunk] = 2.0 * np.sum(np.abs(y) ** 2, axis=1)
    return np.sqrt(ms)
