"""GMRES solve of the large coupled harmonic classes of the reduced Galerkin system (paper §5).

When the stiffness varies at shaft orders (Table 5 cases III, IV) every harmonic couples to
every other: one class of thousands of orders, solved at each speed of a map by GMRES
(:mod:`gearbox.solve.krylov`, batched over speeds) on

    G z = P,   G = I + R dS (I + i w0 l D),

R the mean-system receptance at the mesh rows per order, dS the sparse Toeplitz matrix of the
stiffness variation (:func:`sparse_toeplitz`), right-preconditioned with the exact G restricted
to the couplings k - l = 0 mod g_p (:func:`preconditioner_gcd`, the mesh order): blocks of the
mesh harmonics of one shaft-order sideband, inverted per speed.

The response is real: z_{-k} = conj(z_k), and so are the operator and the right-hand side
(R_{-k} = conj R_k, dS_{-j} = conj dS_j, P_{-k} = conj P_k). A class closed under k -> -k (the
one class of cases III/IV) therefore keeps every Krylov vector of complex GMRES
conjugate-symmetric and every inner product real: complex GMRES there is real GMRES on half of
the unknowns. The solve runs in that form: the unknowns of one block of each conjugate pair of
preconditioner blocks (scaled by sqrt 2, so that the real inner product is the two-sided one
and the tolerance means what it meant), real inner products and rotations, the operator's rows
for those unknowns only (its columns for the other half by conjugation), and half the blocks
inverted. The same iterates to rounding at half the operator and preconditioner work and a
quarter of the orthogonalisation; a class that is not closed under negation (solved once for
itself and its conjugate class) takes complex GMRES.

Pure numerics: no I/O.
"""
from __future__ import annotations

from math import gcd

import numpy as np

from ..core.errors import SolverError
from .krylov import gmres_batched
from .periodic import Prepared

ITERATIVE_MIN_SIZE = 96       # classes with fewer reduced unknowns are always solved directly


def toeplitz_blocks(prep: Prepared, ks: np.ndarray) -> np.ndarray:
    """dS_{k-l} blocks (variation only) for one class of orders ks (..., c), shape
    (..., c, c, r, r)."""
    r = prep.rank
    diff = ks[..., :, None] - ks[..., None, :]
    top = max(prep.S)
    table = np.zeros((top + 1, r, r), dtype=complex)
    for k, Sk in prep.S.items():
        if k > 0:
            table[k] = Sk
    d = np.abs(diff)
    T = table[np.minimum(d, top)] * (d <= top)[..., None, None]
    return np.where((diff < 0)[..., None, None], np.conj(T), T)



def preconditioner_gcd(prep: Prepared) -> int:
    """Base order g_p whose multiples form the block-diagonal preconditioner of the iterative
    solve: the gcd over meshes of the order of each mesh's largest stiffness variation (its
    mesh order, |a0_k| largest, whatever the strength of the shaft-order terms). 0 when the
    stiffness is constant."""
    g = 0
    # every row (a restricted Prepared, see forced_part, may keep one row of a mesh); the
    # rocking row's largest a2 variation is at the mesh order too
    for i in range(prep.rank):
        big = {k: abs(Sk[i, i]) for k, Sk in prep.S.items() if k > 0}
        if big and max(big.values()) > 0:
            g = gcd(g, max(big, key=big.get))
    return g


def sparse_toeplitz(prep: Prepared, ks: np.ndarray):
    """dS_{k-l} (variation only) for the orders ks (c,) as a sparse (c r, c r) CSR matrix.

    Only the orders of dS are stored: a few hundred thousand entries instead of (c r)^2 (e.g.
    90k against 6.4M at 631 base orders, case IV). Row block k, column block l.
    """
    from scipy import sparse  # here: importing gearbox costs no scipy
    r, c = prep.rank, ks.size
    orders = np.array([k for k in prep.S if k > 0], dtype=np.int64)
    if orders.size == 0 or c == 0:
        return sparse.csr_matrix((c * r, c * r), dtype=complex)
    signed = np.concatenate([orders, -orders])
    blocks = np.concatenate([np.array([prep.S[int(k)] for k in orders]),
                             np.conj(np.array([prep.S[int(k)] for k in orders]))])
    # position of each order in ks by a table over the orders' range (a few times c entries)
    lo = int(ks.min())
    table = np.full(int(ks.max()) - lo + 1, -1, dtype=np.int64)
    table[ks - lo] = np.arange(c)
    lval = ks[:, None] - signed[None, :] - lo                     # l = k - j, shifted
    inside = (lval >= 0) & (lval < table.size)
    pos = np.where(inside, table[np.where(inside, lval, 0)], -1)
    ki, si = np.nonzero(pos >= 0)
    li = pos[ki, si]
    if r == 1:             # one row: CSR at once (ki is sorted: np.nonzero is row-major)
        v = blocks[si, 0, 0]
        nz = v != 0
        ki, li, v = ki[nz], li[nz], v[nz]
        indptr = np.searchsorted(ki, np.arange(c + 1))
        return sparse.csr_matrix((v, li, indptr), shape=(c, c))
    rows, cols, vals = [], [], []
    for a in range(r):
        for b in range(r):
            v = blocks[si, a, b]
            nz = v != 0
            rows.append(ki[nz] * r + a)
            cols.append(li[nz] * r + b)
            vals.append(v[nz])
    return sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(c * r, c * r))


def splits(prep: Prepared, ks: np.ndarray, N: int) -> bool:
    """Whether classes ks (n_cls, c) are large and split into several preconditioner blocks."""
    gp = preconditioner_gcd(prep)
    return N >= ITERATIVE_MIN_SIZE and gp > 0 and np.unique(ks[0] % gp).size > 1


def apply_sparse(prep, ks, A0, w, z):
    """sum_l dS_{k-l} (I + i l w0 D) z_l for z (s, n, c, r) -> (s, n, c, r), A0 sparse."""
    s_, n, c, r = z.shape
    y = np.empty_like(z)
    for m in range(n):
        lD = (ks[m][:, None] * prep.D[None, :]).ravel()
        x = z[:, m].reshape(s_, c * r) * (1.0 + 1j * w[:, None] * lD)
        y[:, m] = (A0[m] @ x.T).T.reshape(s_, c, r)
    return y


def _layout(kc: np.ndarray, gp: int):
    """Preconditioner blocks of one class of orders kc (c,) sorted, and their conjugate pairs.

    Returns (blocks, symmetric): blocks a list of (positions into kc, partner positions) for
    each residue modulo gp that is solved (every residue when kc is not closed under negation,
    else one of each pair {kk, -kk mod gp}); the partner positions are those of -k, member by
    member, or None for a block that is its own conjugate or has no partner solved apart.
    ``symmetric``: kc is closed under negation (the real form applies).
    """
    key = kc % gp
    symmetric = np.array_equal(-kc[::-1], kc)
    blocks = []
    for kk in np.unique(key):
        pk = (-int(kk)) % gp
        if symmetric and pk < kk:
            continue                                  # the conjugate of a block taken already
        pos = np.nonzero(key == kk)[0]
        partner = np.searchsorted(kc, -kc[pos]) if symmetric and pk != kk else None
        blocks.append((pos, partner))
    return blocks, symmetric


def iterative_plan(prep, kc: np.ndarray, A) -> dict:
    """The speed-independent part of the GMRES solve of one class of orders kc (c,): the
    layout of the solved unknowns (:func:`_layout`), the operator's rows for them, the dense
    dS of each preconditioner block. Made once for every speed chunk of a map."""
    r = prep.rank
    rows = np.arange(r)
    gp = preconditioner_gcd(prep)
    layout, real = _layout(kc, gp)
    by_size: dict = {}
    for pos, partner in layout:
        by_size.setdefault(pos.size, []).append((pos, partner))
    # the solved unknowns ordered block by block (blocks of a size together), so that each
    # block is a contiguous slice: the preconditioner then reshapes instead of gathering
    groups, order, part, src, weight, off = [], [], [], [], [], 0
    for size, group in by_size.items():
        pos = np.array([p for p, _ in group])                         # (n_b, size)
        sub = (pos[..., None] * r + rows).reshape(pos.shape[0], size * r)
        # dS_{k-l} of the block's orders, dense (the entries of A at rows and columns sub)
        A0b = toeplitz_blocks(prep, kc[pos]).transpose(0, 1, 3, 2, 4).reshape(
            pos.shape[0], size * r, size * r)                         # (n_b, q, q)
        groups.append((off, pos, sub, A0b))
        for b, (p, partner) in enumerate(group):
            order.append(p)
            # a block with a conjugate partner stands for both: weight sqrt 2
            weight.append(np.full(p.size, np.sqrt(2.0) if partner is not None else 1.0))
            if partner is not None:
                part.append(partner)
                src.append(off // r + b * size + np.arange(size))
        off += sub.size
    order = np.concatenate(order)                                     # class positions solved
    perm = (order[:, None] * r + rows).ravel()                        # unknowns, r innermost
    scale = np.repeat(np.concatenate(weight), r)                      # (n_u,)
    if part:
        part_perm = (np.concatenate(part)[:, None] * r + rows).ravel()
        src_u = (np.concatenate(src)[:, None] * r + rows).ravel()      # solved unknown of each
    else:
        part_perm = src_u = np.zeros(0, dtype=np.int64)
    full = np.concatenate([perm, part_perm])                          # every unknown, once
    # rows of the solved unknowns, columns of every unknown: the partners' columns act on
    # the conjugates of the solved unknowns
    return {"real": real, "groups": groups, "order": order, "perm": perm, "scale": scale,
            "src_u": src_u, "full": full, "Ah": A[perm][:, full],
            "lD": (kc[:, None] * prep.D[None, :]).ravel(), "gp": gp}


def solve_iterative(prep, ks, A0, R, P, w, tolerance, statistics, guess=None, plans=None):
    """GMRES on G z = P, G = I + R dS (I + i w l D), one class at a time, speeds batched.

    dS is the sparse Toeplitz matrix A0 of :func:`sparse_toeplitz`. Preconditioner: the exact G
    restricted to couplings k - l = 0 mod g_p (block diagonal after sorting the class by
    k mod g_p; each block inverted per speed, blocks of equal size batched). A class closed
    under negation is solved in its real form (module docstring). ``guess`` (s, n, c, r),
    optional: GMRES's initial z. ``plans``, optional: a list (one entry per class, None until
    made) that keeps each class's :func:`iterative_plan` for the next speed chunk. Speeds
    where GMRES does not reach ``tolerance`` are solved by LU. Returns z (s, n, c, r).
    """
    s_, n, c, r = P.shape
    N = c * r
    z = np.empty_like(P)
    for m in range(n):
        A = A0[m].tocsr()
        plan = plans[m] if plans is not None and plans[m] is not None else \
            iterative_plan(prep, ks[m], A)
        if plans is not None:
            plans[m] = plan
        real, order, scale, src_u, full = (plan[k] for k in ("real", "order", "scale", "src_u",
                                                              "full"))
        perm, Ah, lD, gp = plan["perm"], plan["Ah"], plan["lD"], plan["gp"]
        Rm = R[:, m]                                                  # (s, c, r, r)
        blocks = []                                                   # (start, n_b, q, inverses)
        for off, pos, sub, A0b in plan["groups"]:
            size = pos.shape[1]
            TEb = A0b[None] * (1.0 + 1j * w[:, None, None, None] * lD[sub][None, :, None, :])
            Rb = Rm[:, pos]                                           # (s, n_b, size, r, r)
            Gb = np.einsum("sbkac,sbkcq->sbkaq", Rb,
                           TEb.reshape(s_, pos.shape[0], size, r, size * r))
            q = size * r
            Gb = Gb.reshape(s_, pos.shape[0], q, q) + np.eye(q)
            with np.errstate(all="ignore"):
                try:
                    inv = np.linalg.inv(Gb)
                except np.linalg.LinAlgError:         # a singular block: LU for every speed
                    inv = np.full_like(Gb, np.nan)
            blocks.append((off, pos.shape[0], q, inv))
        nu = perm.size
        Ef = (1.0 + 1j * w[:, None] * lD[full]) / np.concatenate([scale, scale[src_u]])[None]
        Rs = Rm[:, order]                                             # (s, n_p, r, r)
        Rs = Rs.reshape(s_, nu) * scale if r == 1 else Rs             # one row: a scalar per k
        chosen = {}                   # per-speed factors of the active speeds, by active set

        def gathered(act):
            key = act.tobytes()
            if key not in chosen:     # a GMRES cycle keeps its active set: gathered once
                chosen.clear()
                every = act.size == s_
                chosen[key] = (Ef if every else Ef[act], Rs if every else Rs[act],
                               [(o, nb, q, inv if every else inv[act])
                                for o, nb, q, inv in blocks])
            return chosen[key]

        def operator(xv, act):
            E, Ra, _ = gathered(act)
            x = xv.view(complex) if real else xv
            xf = np.concatenate([x, np.conj(x[:, src_u])], axis=1) if src_u.size else x
            y = (Ah @ (xf * E).T).T
            out = np.empty(x.shape, dtype=complex)          # C order: a float view of it
            if r == 1:
                np.multiply(Ra, y, out=out)
            else:
                np.multiply((Ra @ y.reshape(-1, nu // r, r, 1)).reshape(-1, nu), scale, out=out)
            out += x
            return out.view(float) if real else out

        def preconditioner(xv, act):
            x = xv.view(complex) if real else xv
            y = np.empty(x.shape, dtype=complex)
            for o, nb, q, inv in gathered(act)[2]:
                seg = x[:, o:o + nb * q].reshape(-1, nb, q, 1)
                y[:, o:o + nb * q] = (inv @ seg).reshape(-1, nb * q)
            return y.view(float) if real else y

        b = P[:, m].reshape(s_, N)
        x0 = None if guess is None else \
            np.ascontiguousarray(guess[:, m].reshape(s_, N)[:, perm] * scale)
        bs = np.ascontiguousarray(b[:, perm] * scale)
        if real:
            bs = bs.view(float)
            x0 = None if x0 is None else x0.view(float)
        with np.errstate(all="ignore"):
            xs, rel, its = gmres_batched(operator, preconditioner, bs, tolerance=tolerance,
                                         x0=x0)
        xs = (xs.view(complex) if real else xs) / scale
        x = np.empty_like(b)
        x[:, full] = np.concatenate([xs, np.conj(xs[:, src_u])], axis=1)
        bad = np.nonzero(~(rel <= tolerance))[0]                     # NaN included
        for j in bad:                                                 # LU where GMRES failed
            Ad = A.toarray() * (1.0 + 1j * w[j] * lD)[None, :]
            G = np.eye(N) + np.einsum("kab,kbn->kan", Rm[j], Ad.reshape(c, r, N)).reshape(N, N)
            try:
                x[j] = np.linalg.solve(G, b[j])
            except np.linalg.LinAlgError as exc:
                raise SolverError(f"singular harmonic balance matrix at w0 = {w[j]} rad/s") \
                    from exc
        if statistics is not None:
            statistics["iterative_solves"] = statistics.get("iterative_solves", 0) + s_
            statistics["direct_fallbacks"] = statistics.get("direct_fallbacks", 0) + bad.size
            statistics["max_iterations"] = max(statistics.get("max_iterations", 0),
                                               int(its.max(initial=0)))
            ok = rel[~np.isin(np.arange(rel.size), bad)]
            statistics["max_relative_residual"] = max(
                statistics.get("max_relative_residual", 0.0), float(ok.max(initial=0.0)))
            statistics["tolerance"] = tolerance
            statistics["preconditioner_gcd"] = gp
        z[:, m] = x.reshape(s_, c, r)
    return z
