"""The monodromy of one mesh cycle at many speeds at once (docs/model.md §5).

The batched pass of the Floquet scan (:mod:`gearbox.solve.floquet_scan`): the exponential
collocation of :class:`gearbox.solve.collocation_shooting.CollocationShooting` (same nodes,
same sub-step rule, the mean system integrated exactly and only the mesh variation collocated),
for a whole array of speeds in each numpy call. Pure numerics, no I/O; numpy only.

What one sub-step j of size h needs from the mean generator A (in the well-scaled modal state
of :class:`gearbox.transient.integrators.ModalModel`) is, with c_i the collocation nodes,

- E = e^{hA} and H_k, the map of the input's node value k to the state at the step's end;
- at the nodes c_i, i >= 1, only what the mesh rows see: the rows Cz e^{c_i h A} and the r x r
  blocks Cz W_{c_i, k} (r: the mesh rows of the class, one or two a mesh).

The collocation equations of the step, (I + G'' D'') z' = (CzE' - G'_0 D_0 Cz) x, have their
right-hand side in the span of the s r rows R = [Cz; Cz e^{c_1 h A}; ...], the same for every
sub-step of a speed, so they are solved for the s r columns of R instead of the 2n state
columns, and the sub-step map is E minus one rank-(s r) product:
T_j = E - U_j R, U_j = [H_0 D_j0, ..., H_k D_jk] [[I, 0], Z_j]. All sub-steps of a group of
speeds are solved in one batched call, and the group is small enough for its maps to stay in
the cache while they are multiplied.
"""
from __future__ import annotations

import math

import numpy as np

from ..transient.integrators import CoefficientTable, ModalModel, lagrange_monomials, lobatto_nodes

#: doubles per (n2 x n2) stack of one sub-step's maps in a group of speeds
_CACHE_ELEMENTS = 65_536

#: largest 1-norm condition number of the eigenvectors of the mean generator for the node maps
#: by eigen-decomposition (their error is about this times the rounding); beyond it, by the
#: exponential of the augmented generator
EIG_CONDITION_LIMIT = 1e6


def mesh_cycle_multipliers(system, speeds_hz, order: int, *, collocation_order: int = 6,
                           max_phase_step: float = 1.0) -> np.ndarray:
    """max |mu| of the homogeneous equations over the period N / (order f) at many speeds f
    [Hz]: the exponential collocation of :class:`CollocationShooting` (same nodes, same
    sub-step rule), batched over the speeds (:class:`MeshCycle`)."""
    return MeshCycle(system, order, collocation_order=collocation_order,
                     max_phase_step=max_phase_step)(speeds_hz)


class MeshCycle:
    """:func:`mesh_cycle_multipliers` of one system, its speed-independent part made once (a
    scan keeps one per class: it evaluates a few speeds at a time while it settles and
    bisects).

    Over one period the sub-step count and the node angles do not depend on the speed (the
    period is a fixed angle), so the mesh functions are evaluated once; only the sub-step size
    h = P / n_sub, and with a gyroscopic term the mean system, change with the speed. Without
    one, the node maps of all speeds come from one eigen-decomposition of the mean generator
    and the phi-functions of its eigenvalues (:func:`_cycle_maps`), and a mean system too close
    to defective takes the batched exponential of the augmented generator instead
    (:func:`_cycle_maps_expm`). With one, every speed takes the exponentials: two of them a
    speed cost about half of an eigen-analysis of its mean generator and its inverse.
    """

    def __init__(self, system, order: int, *, collocation_order: int = 6,
                 max_phase_step: float = 1.0):
        self.system = system
        self.nodes = nodes = lobatto_nodes(collocation_order)
        s = nodes.size
        self.model = model = ModalModel(system, np.zeros(0, dtype=np.int64))
        table = CoefficientTable(system.meshes)
        n_mesh = len(system.meshes)
        r = model.B.shape[1]
        self.angle = angle = 2.0 * math.pi * system.period_revs / order   # the period [rad]
        rate = table.max_rate()
        self.n_sub = n_sub = (max(1, math.ceil(angle * rate / max_phase_step * (1 - 1e-12)))
                              if rate > 0 else 1)
        theta = (np.arange(n_sub)[:, None] + nodes[None, :]) * (angle / n_sub)
        vals = table.values(theta)                                    # (n_sub, s, n_mesh, 6)
        D = np.zeros((n_sub, s, r, r))
        dv = vals[..., :3] - table.means[None, None, :, :3]
        for m in range(n_mesh):
            D[:, :, 2 * m, 2 * m] = dv[:, :, m, 0]
            D[:, :, 2 * m, 2 * m + 1] = D[:, :, 2 * m + 1, 2 * m] = dv[:, :, m, 1]
            D[:, :, 2 * m + 1, 2 * m + 1] = dv[:, :, m, 2]
        # a mesh row that deflects nothing (the rocking row of a class of in-plane modes) has
        # zero input and zero output columns: its terms are exactly zero, and it is left out
        live = np.any(model.Cz != 0, axis=1) | np.any(model.B != 0, axis=0)
        if not live.all():
            D = D[:, :, live][:, :, :, live]
        # the pass works in the modal state y = T_in x (T_out = T_in^-1): the monodromy there is
        # similar to the one in physical coordinates, with the same multipliers, and the maps
        # back to x are left out of every sub-step
        self.D, self.Bin, self.Cz = D, model.B[:, live], model.Cz[live] @ model.T_out
        self.L = lagrange_monomials(nodes)
        n = model.lam.size
        if system.has_gyroscopic:
            # the mean generator at speed f is A - 2 pi f G (ModalModel.at_speed: only the
            # damping block moves, the basis is the undamped one), formed here for all speeds
            self._G = np.zeros_like(model.A)
            self._G[n:, n:] = model.Phi.T @ np.asarray(system.G1, dtype=float) @ model.Phi
            self._parts = None
        else:
            # one mean generator serves every speed: its eigen-analysis is made once, not at
            # each call (a scan calls for every round of its bisection)
            self._G = None
            self._parts = _eigen_parts(model.A, self.Bin)
        self._skip_bound = 0             # groups to go before inside_radius is tried again

    def generators(self, speeds_hz) -> np.ndarray:
        """The mean generator (2n, 2n), or one per speed (B, 2n, 2n) with a gyroscopic term."""
        if self._G is None:
            return self.model.A
        f = np.asarray(speeds_hz, dtype=float)
        return self.model.A[None] - (2.0 * math.pi * f)[:, None, None] * self._G[None]

    def __call__(self, speeds_hz, floor=None) -> np.ndarray:
        """max |mu| at each speed [Hz]. ``floor`` (a value or one a speed): where the
        multipliers are proven below it (:func:`inside_radius`), that bound instead, below the
        floor, in place of the eigenvalues (a scan passes the |mu| of the modes outside every
        class, at least the rigid rotation's 1: a class below it does not set the result)."""
        f = np.asarray(speeds_hz, dtype=float)
        floor = None if floor is None else np.broadcast_to(np.asarray(floor, float), f.shape)
        # speeds in groups whose (n2 x n2) maps of one sub-step stay within the cache (~0.5 MB):
        # the pass is bound by memory traffic beyond it (a third faster for the 30 x 30 maps of a
        # spinning Craig-Bampton class than in groups of 500)
        group = max(16, _CACHE_ELEMENTS // max(self.model.A.shape[0], 1) ** 2)
        if f.size > group:
            return np.concatenate([self(f[i:i + group],
                                        None if floor is None else floor[i:i + group])
                                   for i in range(0, f.size, group)])
        Cz = self.Cz
        h = self.angle / (2.0 * math.pi * f) / self.n_sub             # (B,)
        A = self.generators(f)
        if self._parts is None:
            # a mean generator per speed: its exponentials cost less than its eigen-analysis
            E, H, CzE, CzW = _cycle_maps_expm(A, self.Bin, Cz, h, self.nodes, self.L)
            bad = np.zeros(0, dtype=np.int64)
        else:
            E, H, CzE, CzW = _cycle_maps(self._parts, Cz, h, self.nodes, self.L)
            bad = np.flatnonzero(~np.isfinite(E).all(axis=(1, 2)))
        if bad.size:
            # (nearly) defective mean systems: the exponential of the augmented generator
            Ab = A[bad] if A.ndim == 3 else np.broadcast_to(A, (bad.size,) + A.shape)
            E[bad], H[bad], CzE[bad], CzW[bad] = _cycle_maps_expm(Ab, self.Bin, Cz, h[bad],
                                                                  self.nodes, self.L)
        Phi = _monodromy(E, H, CzE, CzW, self.D, Cz)
        out = np.zeros(f.size)
        if Phi.shape[1] == 0:
            return out
        todo = np.ones(f.size, dtype=bool)
        if floor is not None and Phi.shape[1] >= BOUND_MIN_SIZE:
            if self._skip_bound:
                self._skip_bound -= 1
            else:
                inside, bound = inside_radius(Phi, floor)
                out[inside] = bound[inside]
                todo = ~inside
                # a class whose multipliers sit on the unit circle (undamped modes) is not
                # proven inside: the next groups go to the eigenvalues directly (tried again
                # after eight)
                self._skip_bound = 0 if inside.mean() >= 0.25 else 8
        if todo.any():
            out[todo] = np.abs(np.linalg.eigvals(Phi[todo])).max(axis=1)
        return out


#: classes of fewer states take their eigenvalues at once (cheaper than the squarings of
#: :func:`inside_radius` at that size)
BOUND_MIN_SIZE = 12
#: most squarings :func:`inside_radius` tries (Phi^(2^30)), the squarings before it judges
#: from the rate at which the bound falls whether it gets there (before, the transient growth
#: of ||Phi^K|| hides the rate), and the relative margin below the floor that a bound must keep
#: (far above the rounding of the squarings, some n u in log |mu|)
MAX_SQUARINGS, JUDGED_FROM, BOUND_MARGIN = 30, 15, 1e-12


def inside_radius(Phi: np.ndarray, floor: np.ndarray):
    """Speeds whose multipliers are all proven below ``floor`` (B,) without their eigenvalues.

    max |mu| <= ||Phi^K||^(1/K) for every K and norm, and the bound tends to max |mu| as K
    grows (||Phi^K|| ~ c max|mu|^K), so Phi is squared (K = 2, 4, ... 2^30, each power scaled to
    1-norm 1 and the logarithm of the scale carried) until the bound is below the floor (times
    1 - 1e-12). From the 15th squaring on, a speed whose bound falls too slowly to get there
    within the squarings left (log ||Phi^K|| ~ log c + K log max|mu|) gives up. Returns (proven
    (B,) bool, the bound (B,), inf where not proven). A damped Craig-Bampton class with
    1 - max|mu| >= 1e-6 is proven in some 15 squarings, half to two thirds of the cost of
    LAPACK's eigenvalues for its 18 x 18 to 24 x 24 maps."""
    B = Phi.shape[0]
    target = np.log(np.maximum(floor, 1e-300)) + np.log1p(-BOUND_MARGIN)
    proven, bound = np.zeros(B, dtype=bool), np.full(B, np.inf)
    live = np.flatnonzero(target > -np.inf)
    P = Phi[live]
    nu = np.maximum(np.abs(P).sum(axis=-2).max(axis=-1), 1e-300)
    P = P / nu[:, None, None]
    ell = np.log(nu)                                  # log ||Phi^K||, K = 2^k, 1-norm
    for k in range(1, MAX_SQUARINGS + 1):
        P = P @ P
        nu = np.maximum(np.abs(P).sum(axis=-2).max(axis=-1), 1e-300)
        P /= nu[:, None, None]
        new = 2.0 * ell + np.log(nu)
        K = 2.0 ** k
        ok = new / K < target[live]                   # log of the bound below the floor's
        proven[live[ok]] = True
        bound[live[ok]] = np.exp(new[ok] / K)
        # with log ||Phi^K|| = log c + K rate, the power at which the bound gets below the
        # floor: K' = log c / (target - rate)
        rate = (new - ell) / (K / 2)                  # -> log max |mu|
        t = target[live]
        need = np.where(rate < t, (new - K * rate) / np.maximum(t - rate, 1e-300), np.inf)
        keep = ~ok & ((k < JUDGED_FROM) | (need <= 2.0 ** MAX_SQUARINGS))
        if not keep.any():
            break
        live, P, ell = live[keep], P[keep], new[keep]
    return proven, bound


def _monodromy(E, H, CzE, CzW, D, Cz):
    """The product T_{n-1} ... T_0 of the sub-step maps of one period at each speed.

    E (B, n2, n2), H (B, s, n2, r): the step-end maps; CzE (B, s-1, r, n2), CzW (B, s-1, s, r,
    r): the node rows seen by the mesh; D (n_sub, s, r, r): the mesh variation at the nodes of
    each sub-step; Cz (r, n2). Per step, (I + G'' D'') z' = (CzE' - G'_0 D_0 Cz) x and
    x+ = (E - H_0 D_0 Cz) x - H'' D'' z' (the collocation equations), written as
    T_j = E - U_j R with R = [Cz; CzE'] (see the module docstring)."""
    B, s, n2, r = H.shape
    n_sub = D.shape[0]
    sp, m = s - 1, s * r
    q = sp * r
    # (I + G'' D'') for every speed and sub-step
    lhs = np.einsum("bikxy,jkyz->bjixkz", CzW[:, :, 1:], D[:, 1:]).reshape(B, n_sub, q, q)
    lhs += np.eye(q)
    # its right-hand side on the rows R: -G'_0 D_0 on Cz, the identity on CzE'
    rhs = np.zeros((B, n_sub, q, m))
    rhs[..., :r] = -np.einsum("bixy,jyz->bjixz", CzW[:, :, 0], D[:, 0]).reshape(B, n_sub, q, r)
    rhs[..., r:] = np.eye(q)
    N = np.zeros((B, n_sub, m, m))
    N[:, :, :r, :r] = np.eye(r)
    N[:, :, r:] = np.linalg.solve(lhs, rhs)                           # z' = Z R
    HD = np.einsum("bknx,jkxy->bjnky", H, D).reshape(B, n_sub, n2, m)  # [H_k D_jk]
    R = np.concatenate([np.broadcast_to(Cz, (B, r, n2)), CzE.reshape(B, q, n2)], axis=1)
    U = HD @ N                                                        # (B, n_sub, n2, s r)
    # T_j = E - U_j R and Phi = T_j Phi, one sub-step after the other in buffers that stay in
    # the cache (all n_sub maps at once, or a tree of their products, move more memory)
    Phi = E - U[:, 0] @ R
    T, UR, nxt = np.empty_like(E), np.empty_like(E), np.empty_like(E)
    for j in range(1, n_sub):
        np.matmul(U[:, j], R, out=UR)
        np.subtract(E, UR, out=T)
        np.matmul(T, Phi, out=nxt)
        Phi, nxt = nxt, Phi
    return Phi


def _phi(z: np.ndarray, count: int) -> np.ndarray:
    """phi_1 ... phi_count of z elementwise, shape (count,) + z.shape: phi_0 = e^z,
    phi_j(z) = (phi_{j-1}(z) - 1/(j-1)!) / z, by that recurrence for |z| >= 1 (it loses at most
    a factor ~e / phi_count(1) of rounding there) and below by the Taylor series
    sum_i z^i / (i+count)! of phi_count (30 terms: the remainder is under 1e-32) and the
    downward recurrence phi_(j-1) = z phi_j + 1/(j-1)! (no cancellation for |z| < 1)."""
    out = np.empty((count,) + z.shape, dtype=complex)
    small = np.abs(z) < 1.0
    big = ~small
    zb = z[big]
    p = np.exp(zb)
    for j in range(1, count + 1):
        p = (p - 1.0 / math.factorial(j - 1)) / zb
        out[j - 1][big] = p
    zs = z[small]
    acc = np.zeros(zs.shape, dtype=complex)
    for i in range(29, -1, -1):                     # Horner in z of sum z^i / (i+count)!
        acc = acc * zs + 1.0 / math.factorial(i + count)
    out[count - 1][small] = acc
    for j in range(count, 1, -1):
        acc = acc * zs + 1.0 / math.factorial(j - 1)
        out[j - 2][small] = acc
    return out


def _eigen_parts(A, Bin):
    """What :func:`_cycle_maps` takes from the mean generator A = V diag(lambda) V^-1 alone
    ((n2, n2), or (B, n2, n2) per speed): its eigenvalues, V, V^-1, V^-1 B and the 1-norm
    condition number of V (made once for a speed-independent A)."""
    lam, V = np.linalg.eig(A)
    Vinv = np.linalg.inv(V)
    cond = np.abs(V).sum(axis=-2).max(axis=-1) * np.abs(Vinv).sum(axis=-2).max(axis=-1)
    return lam, V, Vinv, Vinv @ Bin, cond


def _cycle_maps(parts, Cz, h, nodes, L):
    """The node maps of the exponential collocation from the eigen-decomposition of the mean
    generator (:func:`_eigen_parts`), only as far as :func:`_monodromy` uses them.

    Over t = c h from the node values u_j of the input, interpolated by sum_j l_j(tau / h) u_j:
    x(t) = e^{tA} x0 + sum_j [sum_k L[j, k] k! h^-k t^(k+1) phi_(k+1)(tA)] B u_j (the integral
    of e^{(t - tau) A} tau^k / k!, variation of constants), so every map is V (a diagonal)
    V^-1. Returns E (B, n2, n2) = e^{hA} and H (B, s, n2, r) at the step's end, and at every
    node c_i, i >= 1, CzE (B, s-1, r, n2) = Cz e^{c_i h A} and CzW (B, s-1, s, r, r) = Cz W_{c_i}
    (r rows of the state maps instead of n2: O(r n2^2) a node), all in the coordinates of A (Cz:
    the mesh rows in them). Speeds whose eigenvectors are worse conditioned than
    :data:`EIG_CONDITION_LIMIT` are NaN."""
    lam, V, Vinv, VB, cond = parts             # V, Vinv (.., n2, n2); VB (.., n2, r)
    s = nodes.size
    Bn = h.size
    lam = np.broadcast_to(lam, (Bn, lam.shape[-1]))
    CzV = Cz @ V                               # (.., r, n2)
    fact = np.array([math.factorial(k) for k in range(s)], dtype=float)
    CzE, CzW = [], []
    for i, c in enumerate(nodes[1:], start=1):
        t = c * h                                          # (B,)
        z = t[:, None] * lam                               # (B, n2)
        ph = _phi(z, s)                                    # (s, B, n2): phi_1 .. phi_s
        ez = np.exp(z)[:, None, :]
        # weights of node j: sum_k L[j, k] k! h^-k t^(k+1) phi_(k+1)  =  h sum_k L[j,k] k! c^(k+1)
        wk = (fact * c ** np.arange(1, s + 1))[:, None, None] * ph     # (s, B, n2)
        dj = h[None, :, None] * np.einsum("jk,kbn->jbn", L, wk)        # (s, B, n2)
        weighted = dj.transpose(1, 0, 2)[..., None] * VB[..., None, :, :]    # (B, s, n2, r)
        if i == s - 1:                                     # the step's end
            E = np.real((V * ez) @ Vinv)
            H = np.real(V[..., None, :, :] @ weighted)
            CzE.append(Cz @ E)
            CzW.append(Cz @ H)
        else:
            CzE.append(np.real((CzV * ez) @ Vinv))
            CzW.append(np.real(CzV[..., None, :, :] @ weighted))
    CzE, CzW = np.stack(CzE, axis=1), np.stack(CzW, axis=1)
    bad = np.broadcast_to(~(cond <= EIG_CONDITION_LIMIT), (Bn,))
    if np.any(bad):
        E[bad] = np.nan
    return E, H, CzE, CzW


def _cycle_maps_expm(A, Bin, Cz, h, nodes, L):
    """:func:`_cycle_maps` by the exponential of the augmented generator
    Abar = [[A, B, 0], [0, J]] (J shifts the input's Taylor coefficients): any mean system,
    defective or not, and no eigen-analysis (``A`` (B, n2, n2), one per speed).

    The top rows of e^{t Abar} are [e^{tA}, I_0, ..., I_(s-1)] with I_k the integral of
    e^{(t - tau) A} B tau^k / k!, so the weight of node value j is sum_k L[j, k] k! h^-k I_k.
    The node times are reached by the semigroup e^{c_i h Abar} = e^{(c_i - c_(i-1)) h Abar}
    e^{c_(i-1) h Abar}: one exponential per distinct gap between nodes (two for the four
    Lobatto nodes of order 6, whose gaps are symmetric), the interior nodes as r rows."""
    s = nodes.size
    Bn = h.size
    n2, r = Bin.shape
    N = n2 + s * r
    Abar = np.zeros((Bn, N, N))
    Abar[:, :n2, :n2] = A
    Abar[:, :n2, n2:n2 + r] = Bin
    for k in range(s - 1):
        a = n2 + k * r
        Abar[:, a:a + r, a + r:a + 2 * r] = np.eye(r)
    gaps = np.round(np.diff(nodes), 14)
    step = {g: _expm_batched((g * h)[:, None, None] * Abar) for g in np.unique(gaps)}
    fact = np.array([math.factorial(k) for k in range(s)], dtype=float)
    hk = fact[None, :] / h[:, None] ** np.arange(s)[None, :]          # (B, s): k! h^-k
    rows = np.zeros((Bn, r, N))
    rows[:, :, :n2] = Cz
    X = None
    CzE, CzW = [], []
    for i, g in enumerate(gaps, start=1):
        X = step[g] if X is None else step[g] @ X                     # e^{c_i h Abar}
        if i < s - 1:
            rows = rows @ step[g]                                     # Cz [top rows]
            top = rows
        else:
            top = X[:, :n2]
        Ik = top[:, :, n2:].reshape(Bn, top.shape[1], s, r)           # (B, ., k, r)
        Wj = np.einsum("jk,bk,bnkr->bjnr", L, hk, Ik)                 # (B, s, ., r)
        if i < s - 1:
            CzE.append(top[:, :, :n2])
            CzW.append(Wj)
        else:
            E = X[:, :n2, :n2]
            H = Wj
            CzE.append(Cz @ E)
            CzW.append(Cz @ H)
    return E, H, np.stack(CzE, axis=1), np.stack(CzW, axis=1)


#: the exponential's Taylor polynomial of degree 18 is taken on matrices of 1-norm <= 1: its
#: remainder, sum_(k > 18) 1 / k! < 8.6e-18, is below 2.3e-17 of |e^Y| >= e^-1, under the
#: unit roundoff
_TAYLOR_DEGREE, _TAYLOR_NORM = 18, 1.0


def _expm_batched(X: np.ndarray) -> np.ndarray:
    """exp of each matrix of a stack (..., n, n): scaling to 1-norm <= 1, the Taylor
    polynomial of degree 18 by the Paterson-Stockmeyer scheme (Y^2, Y^3, Y^4 and four Horner
    steps in Y^4: seven products and no solve) and squaring, in groups of equal scaling."""
    out = np.empty_like(X)
    n = X.shape[-1]
    norm = np.abs(X).sum(axis=-2).max(axis=-1)
    sc = np.where(norm > _TAYLOR_NORM,
                  np.ceil(np.log2(np.maximum(norm, 1e-300) / _TAYLOR_NORM)), 0).astype(int)
    c = np.array([1.0 / math.factorial(k) for k in range(_TAYLOR_DEGREE + 1)])
    c = np.concatenate([c, np.zeros(4 - c.size % 4)]).reshape(-1, 4)   # blocks of Y^0..Y^3
    for k in np.unique(sc):
        sel = sc == k
        Y = X[sel] / 2.0 ** k
        P = np.empty((4,) + Y.shape)
        P[0] = np.eye(n)
        P[1] = Y
        np.matmul(Y, Y, out=P[2])
        np.matmul(P[2], Y, out=P[3])
        Y4 = P[2] @ P[2]
        flat = P.reshape(4, -1)
        E = (c[-1] @ flat).reshape(Y.shape)
        for row in c[-2::-1]:
            E = Y4 @ E
            E += (row @ flat).reshape(Y.shape)
        for _ in range(int(k)):
            E = E @ E
        out[sel] = E
    return out
