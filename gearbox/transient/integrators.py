"""Numerical kernels of the time integrators of :mod:`gearbox.transient.stepper` (pure numpy, no I/O).

The stepper integrates the LTV equations of motion (eq. 29, low-rank form of
:mod:`gearbox.model.system`)

    M q'' + C(theta) q' + K(theta) q = F_ste(theta) + Q(t)

This module holds what the methods share or precompute:

- :class:`CoefficientTable`: every mesh's a0, a1, a2 and e(theta) evaluated at many angles with
  one vectorized call (the hot loop must not pay ``FourierSeries.__call__`` per value);
- :func:`expm` (the mean-system modal basis is :func:`gearbox.model.modal.modal_split`): a
  scaling-and-squaring matrix exponential, both numpy only, so that the fast method itself needs
  no scipy;
- :class:`CollocationMatrices`: the exponential-collocation matrices of one sub-step size h.

Nothing here knows about communication steps, inputs or state handling.
"""
from __future__ import annotations

import copy
import math

import numpy as np

from ..model.modal import modal_split


# ---------------------------------------------------------------------------------------------
# mesh coefficient functions
# ---------------------------------------------------------------------------------------------
class CoefficientTable:
    """All mesh functions of a system as one dense harmonic table.

    ``values(theta)`` returns an array of shape ``theta.shape + (n_mesh, 6)`` holding, for each
    angle, ``[a0, a1, a2, e, a0 e, a1 e]`` of each mesh [N/m, N, N m, m, N, N m] (docs/model.md §2);
    the products are exact Fourier series (the STE force of eq. 11).

    Parameters
    ----------
    meshes : sequence of MeshTerm
    """

    def __init__(self, meshes):
        series = [f for m in meshes for f in (m.a0, m.a1, m.a2, m.ste, m.a0 * m.ste,
                                              m.a1 * m.ste)]
        self.n_mesh = len(meshes)
        lcm = math.lcm(*[s.period_revs for s in series]) if series else 1
        # angles are reduced modulo the common period before the phase is formed, so that a
        # long run (theta ~ 1e5 rad) does not lose digits in nu * theta
        self.period_rad = 2.0 * math.pi * lcm
        orders = np.array(sorted({int(k) * (lcm // s.period_revs) for s in series
                                  for k in s.orders}), dtype=np.int64)
        self.nu = orders / lcm                      # cycles per reference radian
        col = {int(k): i for i, k in enumerate(orders)}
        P = np.zeros((orders.size, len(series)), dtype=complex)
        for j, s in enumerate(series):
            for k, c in zip(s.orders, s.coefficients):
                w = 1.0 if k == 0 else 2.0
                P[col[int(k) * (lcm // s.period_revs)], j] += w * c
        # f(theta) = Re sum_k P_k exp(i nu_k theta)
        self._P = P
        self._orders = orders
        self._inu = 1j * self.nu
        # Many orders (e.g. a2 ~ Gamma^3 with shaft sidebands: thousands): baby-step giant-step,
        # exp(i k phi) = exp(i L q phi) exp(i r phi) with k = L q + r, costs ~2 sqrt(k_max)
        # exponentials instead of one per order (exact up to rounding).
        self._lcm = lcm
        self._bsgs = None
        if orders.size > 200:
            L = int(math.ceil(math.sqrt(orders.max() + 1)))
            self._bsgs = (1j * L * np.arange(orders.max() // L + 1), 1j * np.arange(L),
                          orders // L, orders % L)
        self._means = np.array([s.mean for s in series]).reshape(self.n_mesh, 6)
        # values_shifted takes Re(E P) as a real product of (re, im)-interleaved views: a small
        # table against the rows [Re P_k; -Im P_k]; a large one (where forming E costs more
        # than the product) against conj(e0 P) of the series that are not identically zero
        if self._bsgs is None:
            self._P_interleaved = np.empty((2 * orders.size, len(series)))
            self._P_interleaved[0::2], self._P_interleaved[1::2] = P.real, -P.imag
        else:
            self._nonzero = np.nonzero(np.any(P != 0, axis=0))[0]
            self._conj_P_rows = np.ascontiguousarray(np.conj(P[:, self._nonzero]).T)

    @property
    def means(self) -> np.ndarray:
        """Mean values, shape (n_mesh, 6)."""
        return self._means

    def max_rate(self, rel_amplitude: float = 0.01) -> float:
        """Highest significant harmonic of any mesh function [cycles per reference revolution].

        A harmonic counts when its amplitude is at least ``rel_amplitude`` times the largest
        harmonic (order > 0) of the same function: products such as Gamma^3 in a2 create high
        orders of negligible size that should not set the step.
        """
        if self.n_mesh == 0 or self.nu.size == 0:
            return 0.0
        # columns a0, a1, a2, e of each mesh (the products a0 e, a1 e follow from them)
        amp = np.abs(self._P.reshape(-1, self.n_mesh, 6)[:, :, :4].reshape(self.nu.size, -1))
        amp = amp * (self.nu[:, None] > 0)
        top = amp.max(axis=0, initial=0.0)
        keep = (amp >= rel_amplitude * top[None, :]) & (amp > 0)
        rows = np.nonzero(keep.any(axis=1))[0]
        return float(self.nu[rows].max()) if rows.size else 0.0

    def phase_factors(self, offsets) -> np.ndarray:
        """exp(i nu_k offset) of every order, shape ``offsets.shape + (n_orders,)`` (complex):
        the factors :meth:`values_shifted` multiplies by. offsets [rad] should be small (a
        sub-step's phase advance), so that the products are accurate to rounding."""
        return np.exp(np.multiply.outer(np.asarray(offsets, dtype=float), self._inu))

    def values_shifted(self, theta0: float, factors: np.ndarray) -> np.ndarray:
        """:meth:`values` at the angles theta0 + offsets, with ``factors`` =
        :meth:`phase_factors` (offsets), shape ``offsets.shape + (n_mesh, 6)``.

        exp(i nu (theta0 + d)) = exp(i nu theta0) exp(i nu d): at a constant speed the node
        offsets of a sub-step are the same every step, so their factors are computed once and
        each step evaluates the exponentials at one angle only. No approximation: the result
        differs from :meth:`values` by the rounding of the phases nu theta, which both carry
        (~4e-12 of a function's largest value for configuration 1, case IV, ~2300 orders).
        """
        th = math.remainder(theta0, self.period_rad)
        if self._bsgs is None:
            E = factors * np.exp(th * self._inu)
            v = E.view(np.float64) @ self._P_interleaved
            return v.reshape(factors.shape[:-1] + (self.n_mesh, 6))
        giant, baby, q, r = self._bsgs
        phi = th / self._lcm
        e0 = np.exp(phi * giant)[q] * np.exp(phi * baby)[r]
        # Re sum_k F_k e0_k P_k = sum_k (Re F_k Re Q_k - Im F_k Im Q_k), Q_k = e0_k P_k: one
        # real product of the (re, im)-interleaved views of F and conj(Q) = conj(e0) conj(P)
        conj_q = np.conj(e0) * self._conj_P_rows                  # (n_nonzero, n_orders)
        F = factors.reshape(-1, factors.shape[-1]).view(np.float64)
        nz = self._nonzero
        if nz.size == self._P.shape[1]:
            v = F @ conj_q.view(np.float64).T
        else:
            v = np.zeros((F.shape[0], self._P.shape[1]))
            v[:, nz] = F @ conj_q.view(np.float64).T
        return v.reshape(factors.shape[:-1] + (self.n_mesh, 6))

    def values_on_grid(self, n: int, offsets) -> np.ndarray:
        """:meth:`values` at theta = period_rad (j + o) / n, j = 0 .. n-1, for each offset o in
        ``offsets``: shape (n, len(offsets), n_mesh, 6).

        On a uniform grid over the common period the sum over orders is an inverse DFT: order k
        lands in bin k mod n with the factor exp(2 pi i k o / n), exactly (no aliasing error for
        integer j whatever n), so the cost is n log n instead of n times the number of orders
        (thousands for the a2 series of Table 5 cases III/IV).
        """
        n = int(n)
        off = np.atleast_1d(np.asarray(offsets, dtype=float))
        X = np.zeros((off.size, n, self._P.shape[1]), dtype=complex)
        rot = np.exp(2j * np.pi * np.multiply.outer(off, self._orders) / n)   # (n_o, n_orders)
        for i in range(off.size):
            np.add.at(X[i], self._orders % n, rot[i][:, None] * self._P)
        v = (np.fft.ifft(X, axis=1) * n).real                                 # (n_o, n, cols)
        return v.transpose(1, 0, 2).reshape(n, off.size, self.n_mesh, 6)

    def values(self, theta) -> np.ndarray:
        th = np.remainder(theta, self.period_rad)
        if self._bsgs is None:
            v = (np.exp(np.multiply.outer(th, self._inu)) @ self._P).real
        else:
            giant, baby, q, r = self._bsgs
            phi = th / self._lcm
            E = (np.exp(np.multiply.outer(phi, giant))[..., q]
                 * np.exp(np.multiply.outer(phi, baby))[..., r])
            v = (E @ self._P).real
        return v.reshape(np.shape(th) + (self.n_mesh, 6))


def theta_profile(theta0: float, speed0_hz: float, speed1_hz: float, duration: float, tau):
    """Reference angle at times tau after the start of a step with a linear speed ramp [rad].

    theta(tau) = theta0 + 2 pi (f0 tau + (f1 - f0) tau^2 / (2 T)): the exact integral of a speed
    that goes linearly from f0 to f1 [Hz] over the step of duration T [s].
    """
    tau = np.asarray(tau, dtype=float)
    return theta0 + 2.0 * math.pi * tau * (speed0_hz + 0.5 * (speed1_hz - speed0_hz) * tau / duration)


def ltv_rhs(W, cd, K_support, M_inv, table, torque_dofs, t0, t1, theta0, inputs,
            C_support=None, G1=None):
    """Right-hand side f(t, x) of eq. (29) in first-order form over one interval [t0, t1].

    Written straight from the system matrices (no modal basis, no exponentials) so that the
    scipy methods are an independent check of the exponential method. x = [q; q'];
    theta(t) follows :func:`theta_profile`; inputs are a :class:`gearbox.transient.step_io.StepInputs`.
    ``C_support``: the constant support damping (None: none); ``G1``: the gyroscopic matrix
    per unit reference speed (None: none), applied at the speed of the moment (the ramp of
    :func:`theta_profile`).
    """
    n = K_support.shape[0]
    Q = np.zeros(n)
    Q[torque_dofs] = inputs.torque
    add = inputs.ste_mode == "add"
    dt = t1 - t0

    def rhs(t, x):
        q, v = x[:n], x[n:]
        vals = table.values(theta_profile(theta0, inputs.speed_hz, inputs.end_speed_hz, dt,
                                          t - t0))
        a0, a1, a2 = vals[:, 0], vals[:, 1], vals[:, 2]
        e = inputs.ste + vals[:, 3] if add else inputs.ste
        z = W @ q + cd * (W @ v)                        # compression and its damped rate
        g = np.empty(W.shape[0])
        g[0::2] = a0 * (z[0::2] - e) + a1 * z[1::2]     # S (W q + c_d W q' - [e; 0])
        g[1::2] = a1 * (z[0::2] - e) + a2 * z[1::2]
        f = Q - K_support @ q - W.T @ g
        if C_support is not None:
            f = f - C_support @ v
        if G1 is not None:
            speed = inputs.speed_hz + (inputs.end_speed_hz - inputs.speed_hz) * (t - t0) / dt
            f = f - (2.0 * math.pi * speed) * (G1 @ v)
        return np.concatenate([v, M_inv @ f])
    return rhs


def mesh_rows(system) -> tuple[np.ndarray, np.ndarray]:
    """Stacked W of all meshes, shape (2 n_mesh, n), and each row's damping c_d [s]."""
    if not system.meshes:
        return np.zeros((0, system.n_dof)), np.zeros(0)
    W = np.vstack([np.asarray(m.W, dtype=float) for m in system.meshes])
    cd = np.repeat([float(m.damping) for m in system.meshes], 2)
    return W, cd


# ---------------------------------------------------------------------------------------------
# linear algebra (numpy only)
# ---------------------------------------------------------------------------------------------
def expm(X: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor polynomial.

    The matrix is scaled by 2^-s so that its 1-norm is <= 1/4; the degree-18 Taylor remainder is
    then below 1e-28 relative, far under double precision. Used once per sub-step size.
    """
    X = np.asarray(X, dtype=float)
    norm = np.abs(X).sum(axis=0).max() if X.size else 0.0
    s = max(0, int(math.ceil(math.log2(norm / 0.25)))) if norm > 0.25 else 0
    Y = X / 2.0 ** s
    E = np.eye(X.shape[0])
    term = np.eye(X.shape[0])
    for k in range(1, 19):
        term = term @ Y / k
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


def lobatto_nodes(order: int) -> np.ndarray:
    """Gauss-Lobatto nodes on [0, 1] whose collocation has classical order ``order`` (2, 4, 6)."""
    if order == 2:
        return np.array([0.0, 1.0])
    if order == 4:
        return np.array([0.0, 0.5, 1.0])
    if order == 6:
        r = 0.5 / math.sqrt(5.0)
        return np.array([0.0, 0.5 - r, 0.5 + r, 1.0])
    raise ValueError(f"order must be 2, 4 or 6, got {order!r}")


def lagrange_monomials(nodes: np.ndarray) -> np.ndarray:
    """L[j, k]: coefficient of x^k in the Lagrange basis polynomial l_j of ``nodes``."""
    V = np.vander(nodes, increasing=True)           # V[i, k] = nodes_i^k
    return np.linalg.inv(V).T                        # l_j(x) = sum_k L[j,k] x^k, l_j(c_i) = d_ij


# ---------------------------------------------------------------------------------------------
# exponential collocation matrices of one sub-step
# ---------------------------------------------------------------------------------------------
class CollocationMatrices:
    """Matrices of one exponential-collocation sub-step of size h, in physical coordinates.

    For x = [q; q'] the mean system x' = A x + B u + B_t tau is integrated exactly and the
    low-rank input u(t) (one 2-vector per mesh) is replaced on the step by its interpolation
    polynomial p through the nodes c_j h (variation of constants):

        x(c h) = e^{c h A} x_n + sum_j [int_0^{c h} e^{(c h - s) A} B l_j(s/h) ds] u_j
                 + [int_0^{c h} e^{(c h - s) A} ds] B_t tau

    Attributes (r = 2 n_mesh, g = number of torque inputs, s = number of nodes)
    ----------
    E : (2n, 2n)             e^{hA}
    H : (s, 2n, r)           input weights of node j in x_{n+1}
    Ht : (2n, g)             constant-torque weight in x_{n+1}
    CzE : (s-1, r, 2n)       Cz e^{c_i h A} for the nodes i >= 1
    G : (s-1, s, r, r)       Cz [input weight of node j in the stage i]
    Gt : (s-1, r, g)         Cz [torque weight in the stage i]
    """

    def __init__(self, model: "ModalModel", h: float, nodes: np.ndarray):
        self.h = float(h)
        s = nodes.size
        n2, r, g = model.A.shape[0], model.B.shape[1], model.Bt.shape[1]
        L = lagrange_monomials(nodes)
        fact = np.array([math.factorial(k) for k in range(s)], dtype=float)
        # Augmented generator [[A, B, 0.., Bt], [0, 0, I, ..], ..]: its exponential at time t
        # carries int_0^t e^{(t-s)A} B s^k/k! ds in block column k (Van Loan's construction).
        N = n2 + s * r + g
        Abar = np.zeros((N, N))
        Abar[:n2, :n2] = model.A
        Abar[:n2, n2:n2 + r] = model.B
        for k in range(s - 1):
            a = n2 + k * r
            Abar[a:a + r, a + r:a + 2 * r] = np.eye(r)
        Abar[:n2, n2 + s * r:] = model.Bt
        To, Ti, Cz = model.T_out, model.T_in, model.Cz

        def weights(c):
            Ex = expm(c * self.h * Abar)
            Ec = Ex[:n2, :n2]
            Ik = [Ex[:n2, n2 + k * r:n2 + (k + 1) * r] for k in range(s)]
            # monomials in s/h: (s/h)^k = k!/h^k * s^k/k!
            Wj = [sum(L[j, k] * fact[k] / self.h ** k * Ik[k] for k in range(s)) for j in range(s)]
            return To @ Ec @ Ti, [To @ w for w in Wj], To @ Ex[:n2, n2 + s * r:]

        self.E, Hj, self.Ht = weights(1.0)
        self.H = np.array(Hj)
        CzE, G, Gt = [], [], []
        for c in nodes[1:]:
            Ec, Wj, Wt = (self.E, Hj, self.Ht) if c == 1.0 else weights(c)
            CzE.append(Cz @ Ec)
            G.append([Cz @ w for w in Wj])
            Gt.append(Cz @ Wt)
        self.CzE = np.array(CzE)
        self.G = np.array(G).reshape(s - 1, s, r, r)
        self.Gt = np.array(Gt).reshape(s - 1, r, g)


class ModalModel:
    """The mean system in a well-scaled modal state, with its maps to physical coordinates.

    y = [Lam eta; eta'] with q = Phi eta (mass-normalized modes of the mean system, eq. 30) and
    Lam = diag(omega_i) (omega of the lowest elastic mode for the rigid ones), so that every entry
    of the generator A_y is of the size of a natural frequency and the exponential is accurate.

    Attributes
    ----------
    A : (2n, 2n)   generator in y;   B : (2n, r) mesh inputs;   Bt : (2n, g) torque inputs
    T_in : (2n, 2n) y = T_in x;      T_out : (2n, 2n) x = T_out y
    Cz : (r, 2n)   z = Cz x = W q + c_d W q', the quantity the mesh variation multiplies
    lam, Phi : modal eigenvalues [rad^2/s^2] and shapes

    ``speed_hz``: the reference speed of the gyroscopic term Omega G1 (systems that have one);
    the basis is the undamped one, the same at every speed, so models of different speeds act
    on the same physical state.
    """

    def __init__(self, system, torque_dofs: np.ndarray, speed_hz: float = 0.0):
        n = system.n_dof
        M = np.asarray(system.M, dtype=float)
        split = modal_split(M, system.mean_stiffness(), system.dof_names)
        lam, Phi = split.omega2, split.shapes
        omega = np.sqrt(lam)
        positive = omega[omega > 0]
        omega_ref = float(positive.min()) if positive.size else 1.0
        scale = np.where(omega > 0, omega, omega_ref)
        # the gyroscopic term at this (constant) speed joins the mean damping: 0 without one
        Cm = Phi.T @ (system.mean_damping() + system.gyroscopic(speed_hz)) @ Phi
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.diag(scale)
        A[n:, :n] = -np.diag(lam / scale)
        A[n:, n:] = -Cm
        W, cd = mesh_rows(system)
        F_t = np.zeros((n, torque_dofs.size))
        F_t[torque_dofs, np.arange(torque_dofs.size)] = 1.0
        self.A = A
        self.B = np.vstack([np.zeros((n, W.shape[0])), Phi.T @ W.T])
        self.Bt = np.vstack([np.zeros((n, torque_dofs.size)), Phi.T @ F_t])
        PhiTM = Phi.T @ M
        Z = np.zeros((n, n))
        self.T_in = np.block([[scale[:, None] * PhiTM, Z], [Z, PhiTM]])
        self.T_out = np.block([[Phi / scale[None, :], Z], [Z, Phi]])
        self.Cz = np.hstack([W, cd[:, None] * W])
        self.lam, self.Phi = lam, Phi
        self._speed_hz = float(speed_hz)
        self._G = (Phi.T @ np.asarray(system.G1, dtype=float) @ Phi
                   if system.has_gyroscopic else None)

    def at_speed(self, speed_hz: float) -> "ModalModel":
        """The same model with the gyroscopic term at another speed: only the damping block of
        A changes (the basis is the undamped one), so no eigen-analysis is repeated."""
        if self._G is None:
            return self
        out = copy.copy(self)
        out.A = self.A.copy()
        out.A[self.lam.size:, self.lam.size:] -= (2.0 * math.pi * (float(speed_hz)
                                                                  - self._speed_hz)) * self._G
        out._speed_hz = float(speed_hz)
        return out


def _solver():
    """Batched dense solve without numpy.linalg's per-call wrapper cost (~10 us at this size).

    Falls back to ``np.linalg.solve`` when numpy's internal gufunc is not available. A singular
    system gives non-finite values, which the stepper reports as a SolverError.
    """
    try:
        from numpy.linalg import _umath_linalg
        fn = _umath_linalg.solve
        fn(np.eye(2)[None], np.ones((1, 2, 1)))
        return fn
    except Exception:                                  # pragma: no cover - other numpy builds
        return np.linalg.solve


_solve = _solver()


def _solver1():
    """Single dense solve A x = b, b a vector, without the wrapper cost (see :func:`_solver`)."""
    try:
        from numpy.linalg import _umath_linalg
        fn = _umath_linalg.solve1
        fn(np.eye(2), np.ones(2))
        return fn
    except Exception:                                  # pragma: no cover - other numpy builds
        return np.linalg.solve


_solve1 = _solver1()


class SubstepMaps:
    """Affine maps x_{j+1} = T_j x_j + b_j of a batch of collocation sub-steps.

    With u_j = -D_j z_j + f_j at the nodes (D_j block-diagonal from the 2x2 mesh variations dS,
    f_j = [a0 e, a1 e] per mesh) the collocation equations of :class:`CollocationMatrices` are,
    for the unknown nodes i >= 1 (z' stacked; u_0 eliminated through z_0 = Cz x_n),

        (I + G'' D'') z' = (CzE' - G'_0 D_0 Cz) x_n + c,   c = G'_0 f_0 + G'' f'' + G_t tau
        x_{n+1} = (E - H_0 D_0 Cz) x_n + H_0 f_0 + H'' f'' + H_t tau - H'' D'' z'

    Every matrix there is affine in the vector v = [1, mesh functions at the nodes, input STE
    times a0 and a1 at the nodes, torque], so all of them come out of one product v @ ``big``
    with a matrix precomputed once per h (one for each STE mode); a batch of sub-steps then
    costs that product, one batched solve of size (s-1) 2 n_mesh and two small products.
    The mesh functions are the 6 columns of :class:`CoefficientTable` (a0, a1, a2, e, a0 e,
    a1 e); with the products a0 e, a1 e tabulated as Fourier series, f is linear in v too.
    """

    N_COL = 6

    def __init__(self, mats: CollocationMatrices, Cz: np.ndarray, n_mesh: int,
                 means: np.ndarray):
        s = mats.H.shape[0]
        sp, r, n2, g = s - 1, 2 * n_mesh, mats.E.shape[0], mats.Ht.shape[1]
        q = sp * r
        self.shape = (sp, r, n2)
        # output layout: lhs (q, q) | HD (n2, q) | rc (q, n2+1) | T (n2, n2) | b (n2,)
        o = np.cumsum([0, q * q, n2 * q, q * (n2 + 1), n2 * n2, n2])
        self._slices = [slice(o[i], o[i + 1]) for i in range(5)]
        nc = self.N_COL
        i_val = lambda node, m, col: 1 + (node * n_mesh + m) * nc + col
        i_ste = lambda node, m, comp: 1 + s * n_mesh * nc + (node * n_mesh + m) * 2 + comp
        i_tau = 1 + s * n_mesh * (nc + 2)
        nv = i_tau + g
        self.n_values = s * n_mesh * nc
        big = np.zeros((nv, o[-1]))
        lhs, HD, rc, T, b = [big[:, sl].reshape((nv,) + shp) for sl, shp in zip(
            self._slices, [(q, q), (n2, q), (q, n2 + 1), (n2, n2), (n2,)])]
        Gp0 = mats.G[:, 0].reshape(q, r)
        Gpp = mats.G[:, 1:].transpose(0, 2, 1, 3).reshape(q, q)
        Hp = mats.H[1:].transpose(1, 0, 2).reshape(n2, q)
        H0 = mats.H[0]
        # constant parts
        lhs[0] += np.eye(q)
        rc[0, :, :n2] += mats.CzE.reshape(q, n2)
        T[0] += mats.E
        for m in range(n_mesh):
            for k in range(3):                       # dS entries: a0, a1, a2 minus their means
                Dk = np.zeros((r, r))
                i, j = 2 * m + (k == 2), 2 * m + (k >= 1)
                Dk[i, j] = Dk[j, i] = 1.0
                terms = [(0, -(H0 @ Dk @ Cz), -(Gp0 @ Dk @ Cz), None, None)]
                for nd in range(1, s):
                    Dpp = np.zeros((q, q))
                    Dpp[(nd - 1) * r:nd * r, (nd - 1) * r:nd * r] = Dk
                    terms.append((nd, None, None, Gpp @ Dpp, Hp @ Dpp))
                for nd, dT, drc, dl, dh in terms:
                    row = i_val(nd, m, k)
                    for target, val, sl in ((T, dT, None), (rc, drc, np.s_[:, :n2]),
                                            (lhs, dl, None), (HD, dh, None)):
                        if val is None:
                            continue
                        if sl is None:
                            target[row] += val
                            target[0] -= means[m, k] * val
                        else:
                            target[row][sl] += val
                            target[0][sl] -= means[m, k] * val
        # forcing f at node nd, mesh m, component comp enters c and x_{n+1}
        Gf = np.hstack([Gp0, Gpp])                    # (q, s r)
        Hf = np.hstack([H0, Hp])                      # (n2, s r)
        add, rep = big.copy(), big
        for nd in range(s):
            for m in range(n_mesh):
                for comp in range(2):
                    col = nd * r + 2 * m + comp
                    for B, rows in ((add, (i_val(nd, m, 4 + comp), i_ste(nd, m, comp))),
                                    (rep, (i_ste(nd, m, comp),))):
                        for row in rows:
                            B[row, self._slices[2]].reshape(q, n2 + 1)[:, n2] += Gf[:, col]
                            B[row, self._slices[4]] += Hf[:, col]
        for B in (add, rep):
            B[i_tau:, self._slices[2]].reshape(g, q, n2 + 1)[:, :, n2] += mats.Gt.reshape(q, g).T
            B[i_tau:, self._slices[4]] += mats.Ht.T
        self.big = {"add": add, "replace": rep}
        self.E, self.Ht, self.n_v, self.i_ste, self.i_tau = mats.E, mats.Ht, nv, i_ste(0, 0, 0), i_tau
        self.s, self.n_mesh, self.h = s, n_mesh, mats.h
        # One sub-step applied to a known state (:meth:`step`): T x and R x come from the few
        # entries of v that T and R depend on (1 and the node-0 variation), contracted with x
        # first, so T (2n x 2n) is never formed; the rest of big gives lhs, HD, c and b.
        self._v = np.zeros(nv)
        self._v[0] = 1.0
        self._v_ste = self._v[self.i_ste:self.i_tau].reshape(s, n_mesh, 2)
        self._direct = {}
        for mode, B in self.big.items():
            Bt = B[:, self._slices[3]].reshape(nv, n2, n2)
            Br = B[:, self._slices[2]].reshape(nv, q, n2 + 1)[:, :, :n2]
            rows = np.nonzero(np.any(Bt != 0, axis=(1, 2)) | np.any(Br != 0, axis=(1, 2)))[0]
            if rows.size and np.array_equal(rows, np.arange(rows[0], rows[-1] + 1)):
                rows = slice(int(rows[0]), int(rows[-1]) + 1)   # a view, not a gather
            Bx = np.concatenate([Bt[rows], Br[rows]], axis=1)          # (k, n2 + q, n2)
            k = Bx.shape[0]
            # [T x; R x] = sum_i v_i Bx_i x = Bx' (v_rows (x) x): one product with the outer product
            Bx = np.ascontiguousarray(Bx.transpose(1, 0, 2).reshape(n2 + q, k * n2))
            c_cols = np.arange(self._slices[2].start + n2, self._slices[2].stop, n2 + 1)
            Bo = np.ascontiguousarray(np.hstack([B[:, self._slices[0]], B[:, self._slices[1]],
                                                 B[:, c_cols], B[:, self._slices[4]]]))
            self._direct[mode] = (rows, k, Bx, Bo)

    def maps(self, vals: np.ndarray, ste: np.ndarray, torque: np.ndarray, mode: str):
        """T (p, 2n, 2n) and b (p, 2n) of p sub-steps.

        vals : (p, s, n_mesh, 6) mesh functions at the nodes;  ste : (n_mesh,) input STE [m];
        torque : (g,) [N m];  mode : "add" | "replace".
        """
        sp, r, n2 = self.shape
        q = sp * r
        p = vals.shape[0]
        v = np.empty((p, self.n_v))
        v[:, 0] = 1.0
        v[:, 1:self.i_ste] = vals.reshape(p, -1)
        v[:, self.i_ste:self.i_tau] = (vals[..., :2] * ste[:, None]).reshape(p, -1)
        v[:, self.i_tau:] = torque
        out = v @ self.big[mode]
        sl = self._slices
        lhs = out[:, sl[0]].reshape(p, q, q)
        HD = out[:, sl[1]].reshape(p, n2, q)
        rc = out[:, sl[2]].reshape(p, q, n2 + 1)
        # H'' D'' z' with z' = (I + G'' D'')^-1 [R x + c], for T and b at once
        Y = HD @ _solve(lhs, rc)
        T = out[:, sl[3]].reshape(p, n2, n2) - Y[:, :, :n2]
        b = out[:, sl[4]] - Y[:, :, n2]
        return T, b

    def step(self, x: np.ndarray, vals: np.ndarray, ste: np.ndarray, torque: np.ndarray,
             mode: str) -> np.ndarray:
        """x_{n+1} = T x_n + b of one sub-step, without forming T (the same map as
        :meth:`maps` with p = 1, equal to rounding; cheaper when x_n is known).

        x : (2n,) state at the start;  vals : (s, n_mesh, 6) mesh functions at the nodes;
        ste : (n_mesh,) input STE [m];  torque : (g,) [N m];  mode : "add" | "replace".
        Returns a new array (2n,).
        """
        sp, r, n2 = self.shape
        q = sp * r
        v = self._v                                   # v[0] = 1 stays; the rest is overwritten
        v[1:self.i_ste] = vals.reshape(-1)
        np.multiply(vals[..., :2], ste[:, None], out=self._v_ste)
        v[self.i_tau:] = torque
        rows, k, Bx, Bo = self._direct[mode]
        xr = Bx @ np.multiply.outer(v[rows], x).reshape(-1)      # [T x; R x]
        o = v @ Bo                                              # lhs | HD | c | b
        lhs = o[:q * q].reshape(q, q)
        HD = o[q * q:q * q + n2 * q].reshape(n2, q)
        z = _solve1(lhs, xr[n2:] + o[q * q + n2 * q:q * q + n2 * q + q])
        return xr[:n2] + o[q * q + n2 * q + q:] - HD @ z
