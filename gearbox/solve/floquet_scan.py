"""Parametric stability over a list of speeds: exact flags and unstable ranges (docs/model.md §5).

The flag of a speed is max |mu| <= 1 + tolerance over the period of the whole stiffness. For a
stiffness with shaft orders that period is the common period (918 mesh cycles for 27/34 teeth),
whose exact monodromy costs thousands of sub-steps; a map therefore works in three passes:

1. *Cheap pass*: each uncoupled class of modes (:mod:`gearbox.solve.floquet_blocks`) over one
   mesh cycle, with the mesh-periodic part of its stiffness (the orders that are multiples of
   the mesh order), at every map speed. Where the stiffness has no shaft orders this is already
   the exact multiplier.
2. *Candidates*, where the flag can differ from the cheap one: speeds the cheap pass finds
   unstable, and the centres of the tongues a first-order perturbation estimate predicts for
   every stiffness harmonic k (shaft orders included) and pair of modes i, j of a class,
   k Omega / N = omega_i + omega_j (sum and principal resonances), whose coupling
   |K_k,ij| / (2 sqrt(omega_i omega_j)) is at least half of sqrt(sigma_i sigma_j), the geometric
   mean of the modal decay rates (the damped tongue exists above it). A tongue narrower than
   the map's spacing is found this way (configuration 1: 209.55-209.80 Hz,
   f_mesh = f_n7 + f_n9). Each candidate class is evaluated exactly there, over the whole
   period, and so is every neighbour of an exact unstable sample (so each unstable run is
   bracketed by exact stable samples).
3. *Edges*: each change of the exact flag between neighbouring samples is bisected on
   max |mu| - 1 - tolerance down to ``resolution`` (relative speed), independent of the grid.

A class and speed not evaluated exactly keep the cheap value raised to the number of mesh
cycles in the period (its estimate over the whole period): such speeds are stable with the
margin of a damped mode that no predicted tongue reaches. Pure numerics, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..core.fourier import FourierSeries
from ..transient.integrators import CoefficientTable, ModalModel, lagrange_monomials, lobatto_nodes
from .collocation_shooting import CollocationShooting
from .floquet_blocks import decompose
from .shooting import minimal_period

#: relative speed resolution of the unstable-range edges
DEFAULT_RESOLUTION = 1e-4
#: a predicted tongue is a candidate when its coupling is at least this fraction of the
#: damping it must beat (1: the first-order estimate of the threshold itself)
PREDICTION_MARGIN = 0.5


@dataclass
class FloquetScan:
    """Stability of a list of speeds.

    speeds_hz : (n,) [Hz];  max_multiplier : (n,) max |mu| over the stiffness period (exact
    where ``exact``, else the cheap estimate);  stable : (n,) 1.0 / 0.0;  exact : (n,) bool;
    ranges : [(start, end)] [Hz] of each unstable range, each end within ``resolution``
    (relative) outside the exact edge;  resolution : relative;  evaluations : exact
    multiplier evaluations (one class, one speed, whole period);  predicted : predicted tongue
    centres inside the speed span.
    """

    speeds_hz: np.ndarray
    max_multiplier: np.ndarray
    stable: np.ndarray
    exact: np.ndarray
    ranges: list
    resolution: float
    evaluations: int = 0
    predicted: int = 0
    notes: dict = field(default_factory=dict)


def _mesh_order(system) -> int:
    """The order of each mesh's largest stiffness variation, gcd over meshes (0: constant)."""
    g = 0
    for m in system.meshes:
        for s in (m.a0, m.a2, m.a1):
            pos = s.orders > 0
            if pos.any() and np.any(s.coefficients[pos] != 0):
                g = math.gcd(g, int(s.orders[pos][np.argmax(np.abs(s.coefficients[pos]))]))
                break
    return g


def _restricted(system, order: int):
    """The system with every stiffness series restricted to multiples of ``order``."""
    keep = lambda s: s.restricted([k for k in s.orders if k % order == 0])
    return replace(system, meshes=tuple(replace(m, a0=keep(m.a0), a1=keep(m.a1),
                                                a2=keep(m.a2)) for m in system.meshes))


def _stiffness_orders(system) -> list:
    out = set()
    for m in system.meshes:
        for s in (m.a0, m.a1, m.a2):
            out.update(int(k) for k, c in zip(s.orders, s.coefficients) if k > 0 and c != 0)
    return sorted(out)


class _Class:
    """One uncoupled class: its exact (whole-period) and cheap (one mesh cycle) evaluations."""

    def __init__(self, block, order, tolerance):
        self.system = block.system
        self.tol = tolerance
        self.exact = CollocationShooting(block.system)
        orders = _stiffness_orders(block.system)
        g = 0
        for k in orders:
            g = math.gcd(g, k)
        self.full_gcd = g
        self.mesh_gcd = order if order and any(k % order for k in orders) else g
        self.cheap = (CollocationShooting(_restricted(block.system, self.mesh_gcd))
                      if self.mesh_gcd != g else self.exact)
        self.cycles = self.mesh_gcd // g if g else 1      # mesh cycles in the whole period
        self.n_exact = 0
        self._cycle = None

    def periods(self, f):
        N = self.system.period_revs
        full = N / f / (self.full_gcd or 1)
        return full, N / f / (self.mesh_gcd or 1)

    def cheap_values(self, speeds) -> np.ndarray:
        """:meth:`cheap_value` at many speeds at once (:func:`mesh_cycle_multipliers`)."""
        mu = self.mesh_cycle()(speeds)
        if self.cheap is self.exact:
            self.n_exact += mu.size
            return mu
        with np.errstate(divide="ignore"):
            return np.exp(self.cycles * np.log(mu))

    def cheap_value(self, f) -> float:
        """Estimate of max |mu| over the whole period from one mesh cycle (exact when the
        stiffness is mesh-periodic)."""
        full, mesh = self.periods(f)
        mu = self.cheap.max_multiplier(f, mesh)
        if self.cheap is self.exact:
            self.n_exact += 1
            return mu
        return math.exp(self.cycles * math.log(mu)) if mu > 0 else 0.0

    def exact_value(self, f) -> float:
        self.n_exact += 1
        return self.exact.max_multiplier(f, self.periods(f)[0])

    def exact_values(self, fs) -> list:
        """:meth:`exact_value` at several speeds; one batched pass over them
        (:func:`mesh_cycle_multipliers`) where the stiffness is mesh-periodic (the whole period
        is then one mesh cycle, and the cheap pass is the exact one)."""
        fs = [float(f) for f in fs]
        if self.cheap is not self.exact or not fs:
            return [self.exact_value(f) for f in fs]
        self.n_exact += len(fs)
        return [float(v) for v in self.mesh_cycle()(np.array(fs))]

    def mesh_cycle(self) -> "MeshCycle":
        """The batched one-mesh-cycle pass of the cheap system (made once)."""
        if self._cycle is None:
            self._cycle = MeshCycle(self.cheap.system, self.mesh_gcd or 1)
        return self._cycle

    def predicted(self, lo, hi):
        """[(centre [Hz], damped half-width [Hz])] of the first-order tongues in [lo, hi]."""
        s = self.system
        w = np.sqrt(np.clip(np.diag(s.K_support + sum(m.W.T @ m.S_mean() @ m.W
                                                      for m in s.meshes)), 0, None))
        sigma = 0.5 * np.diag(s.mean_damping())
        N = s.period_revs
        orders = _stiffness_orders(s)
        if not orders or w.size == 0:
            return []
        ks = np.array(orders)
        K = np.zeros((ks.size, w.size, w.size), dtype=complex)
        for m in s.meshes:
            w0, w1 = np.asarray(m.W[0], float), np.asarray(m.W[1], float)
            c = [_coefficients(x, ks) for x in (m.a0, m.a1, m.a2)]
            K += (c[0][:, None, None] * np.outer(w0, w0)
                  + c[1][:, None, None] * (np.outer(w0, w1) + np.outer(w1, w0))
                  + c[2][:, None, None] * np.outer(w1, w1))
        out = []
        for i in range(w.size):
            for j in range(i, w.size):
                if w[i] <= 0 or w[j] <= 0:
                    continue
                half = np.abs(K[:, i, j]) / (2.0 * math.sqrt(w[i] * w[j]))  # Omega, undamped/2
                damp = math.sqrt(max(sigma[i] * sigma[j], 0.0))
                f_c = N * (w[i] + w[j]) / (2.0 * math.pi * ks)
                ok = (half >= PREDICTION_MARGIN * damp) & (f_c >= lo) & (f_c <= hi)
                for kk in np.flatnonzero(ok):
                    x = half[kk] ** 2 / max(damp ** 2, 1e-300) - 1.0
                    wd = (sigma[i] + sigma[j]) * math.sqrt(x) if x > 0 else 0.0
                    out.append((float(f_c[kk]), float(wd * N / (2.0 * math.pi * ks[kk]))))
        return out


def _coefficients(series: FourierSeries, ks) -> np.ndarray:
    table = dict(zip((int(k) for k in series.orders), series.coefficients))
    return np.array([table.get(int(k), 0.0) for k in ks], dtype=complex)


class ExactFloquet:
    """The classes of one system, kept for many speeds: exact multipliers and :meth:`scan`."""

    def __init__(self, system, tolerance: float = 1e-6):
        self.system, self.tolerance = system, float(tolerance)
        self.dec = decompose(system)
        mesh = _mesh_order(system)
        self.classes = [_Class(b, mesh, tolerance) for b in self.dec.blocks]

    def multipliers(self, speed_hz: float) -> np.ndarray:
        """Every multiplier over the whole stiffness period, by decreasing modulus: each class
        exactly (the product of its sub-step maps over the period), 1 for each rigid
        coordinate and exp(lambda P) for the modes nothing couples."""
        f = float(speed_hz)
        P = minimal_period(self.system, f, include_force=False)
        parts = [np.linalg.eigvals(cl.exact.monodromy(f, P)) for cl in self.classes]
        mu = np.concatenate(parts + [self.dec.free_multipliers(f, P)])
        return mu[np.argsort(-np.abs(mu))]

    def scan(self, speeds_hz, *, resolution: float = DEFAULT_RESOLUTION,
             progress=None) -> FloquetScan:
        return _scan(self, speeds_hz, resolution, progress)


def scan(system, speeds_hz, *, tolerance: float = 1e-6, resolution: float = DEFAULT_RESOLUTION,
         progress=None) -> FloquetScan:
    """Exact stability flags and unstable ranges of ``system`` at ``speeds_hz`` [Hz] (any
    order). ``progress(k)``: called with the number of speeds done in the cheap pass."""
    return ExactFloquet(system, tolerance).scan(speeds_hz, resolution=resolution,
                                                progress=progress)


def _scan(ef, speeds_hz, resolution, progress):
    system, tolerance, dec, classes = ef.system, ef.tolerance, ef.dec, ef.classes
    for cl in classes:
        cl.n_exact = 0
    speeds = np.asarray(speeds_hz, dtype=float)
    order = np.argsort(speeds)
    f_sorted = speeds[order]
    n = speeds.size
    # the modes no mesh deflects: time-invariant, exact at any speed
    # the period scales as 1 / f: N / g at 1 Hz
    free = dec.free_max(f_sorted, minimal_period(system, 1.0, include_force=False) / f_sorted)
    cheap = np.ones((len(classes), n))
    for j0 in range(0, n, 500):
        sl = slice(j0, min(n, j0 + 500))
        for c, cl in enumerate(classes):
            cheap[c, sl] = cl.cheap_values(f_sorted[sl])
        if progress is not None:
            progress(sl.stop - sl.start)
    limit = 1.0 + tolerance
    ranges_all, values, exact_all = [], cheap.copy(), np.ones(n, dtype=bool)
    n_pred = 0
    for c, cl in enumerate(classes):
        samples = {float(f): (float(v), cl.cheap is cl.exact) for f, v in zip(f_sorted, cheap[c])}
        pred = cl.predicted(f_sorted[0], f_sorted[-1]) if n > 1 else []
        n_pred += len(pred)
        todo = [float(f) for f, v in zip(f_sorted, cheap[c]) if v > limit]
        for f_c, half in pred:
            todo.append(f_c)
            if half > 0:
                todo += [f_c - 0.5 * half, f_c + 0.5 * half]
        todo = [f for f in todo if f_sorted[0] <= f <= f_sorted[-1]]
        _settle(cl, samples, todo, limit)
        edges = _ranges(cl, samples, limit, resolution)
        ranges_all += edges
        for j, f in enumerate(f_sorted):
            v, ex = samples[float(f)]
            values[c, j] = v
            exact_all[j] &= ex
    mmax = np.maximum(values.max(axis=0, initial=0.0), free)
    stable = np.where(mmax <= limit, 1.0, 0.0)
    # ranges of every class merged (a speed is unstable when one class is)
    merged = []
    for a, b in sorted(ranges_all):
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(b, merged[-1][1]))
        else:
            merged.append((a, b))
    inv = np.empty(n, dtype=np.int64)
    inv[order] = np.arange(n)
    return FloquetScan(speeds, mmax[inv], stable[inv], exact_all[inv], merged, resolution,
                       sum(cl.n_exact for cl in classes), n_pred)


def _settle(cl, samples, todo, limit):
    """Evaluate ``todo`` exactly, then every neighbour of an exact unstable sample (each round
    of evaluations batched, :meth:`_Class.exact_values`)."""
    more = [f for f in dict.fromkeys(todo) if not samples.get(f, (None, False))[1]]
    while more:
        for f, v in zip(more, cl.exact_values(more)):
            samples[f] = (v, True)
        keys = sorted(samples)
        more = set()
        for i, f in enumerate(keys):
            v, ex = samples[f]
            if ex and v > limit:
                for nb in (i - 1, i + 1):
                    if 0 <= nb < len(keys) and not samples[keys[nb]][1]:
                        more.add(keys[nb])
        more = sorted(more)


def _ranges(cl, samples, limit, resolution):
    """Unstable ranges of one class with bisected edges (each end on the stable side)."""
    keys = sorted(samples)
    bad = [samples[f][0] > limit for f in keys]
    runs, brackets, start = [], [], None
    for i, f in enumerate(keys):
        if bad[i] and start is None:
            start = i
        if bad[i] and (i + 1 == len(keys) or not bad[i + 1]):
            runs.append((start, i))
            for nb, j in ((start - 1, start), (i + 1, i)):
                if 0 <= nb < len(keys):
                    brackets.append((keys[nb], keys[j]))
            start = None
    edge = dict(zip(brackets, _edges(cl, brackets, limit, resolution)))
    return [(keys[0] if i == 0 else edge[(keys[i - 1], keys[i])],
             keys[j] if j + 1 == len(keys) else edge[(keys[j + 1], keys[j])]) for i, j in runs]


def _edges(cl, brackets, limit, resolution):
    """Bisect each (stable, unstable) pair of speeds; returns the stable end of each last
    bracket (within ``resolution`` relative of the edge). The brackets are bisected together,
    one batched evaluation of their midpoints per step."""
    ab = [list(x) for x in brackets]
    while True:
        live = [k for k, (a, b) in enumerate(ab) if abs(b - a) > resolution * min(a, b)]
        if not live:
            return [a for a, _ in ab]
        mids = [0.5 * (ab[k][0] + ab[k][1]) for k in live]
        for k, m, v in zip(live, mids, cl.exact_values(mids)):
            ab[k][1 if v > limit else 0] = m


# ---------------------------------------------------------------------------------------------
# one mesh cycle at many speeds at once
# ---------------------------------------------------------------------------------------------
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
    h = P / n_sub, and with a gyroscopic term the mean system, change with the speed. The
    collocation matrices of all speeds come from the eigen-decomposition of the mean generator
    (once, or once per speed with a gyroscopic term) and the phi-functions of its eigenvalues
    (:func:`_node_maps_eig`); mean systems too close to defective take the batched exponential
    of the augmented generator instead (:func:`_node_maps_expm`).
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
        self.D, self.Bin, self.Cz = D, model.B[:, live], model.Cz[live]
        self.L = lagrange_monomials(nodes)
        # without a gyroscopic term one mean generator serves every speed: its eigen-analysis
        # is made once, not at each call (a scan calls for every round of its bisection)
        self._parts = (None if system.has_gyroscopic else
                       _eigen_parts(model.A, self.Bin, model.T_out, model.T_in))

    def __call__(self, speeds_hz) -> np.ndarray:
        f = np.asarray(speeds_hz, dtype=float)
        nodes, model, D, Cz, L = self.nodes, self.model, self.D, self.Cz, self.L
        s, n2, r, n_sub = nodes.size, model.A.shape[0], Cz.shape[0], self.n_sub
        h = self.angle / (2.0 * math.pi * f) / n_sub                  # (B,)
        B = f.size
        # the mean generator: one for all speeds, or one per speed with a gyroscopic term
        A = (np.array([model.at_speed(float(x)).A for x in f]) if self.system.has_gyroscopic
             else model.A)
        To, Ti = model.T_out, model.T_in
        # per node c_i, i >= 1: x(c h) maps in physical coordinates, Ec (B, n2, n2) from the
        # state and Wc (B, s, n2, r) from the node values of the input
        Ec, Wc = (_node_maps_eig(A, self.Bin, To, Ti, h, nodes, L) if self._parts is None
                  else _node_maps_of(self._parts, h, nodes, L))
        bad = np.flatnonzero(~np.isfinite(Ec[0]).all(axis=(1, 2)))
        if bad.size:
            # (nearly) defective mean systems: the exponential of the augmented generator
            Ab = A[bad] if A.ndim == 3 else np.broadcast_to(A, (bad.size,) + A.shape)
            Eb, Wb = _node_maps_expm(Ab, self.Bin, To, Ti, h[bad], nodes, L)
            for i in range(s - 1):
                Ec[i][bad], Wc[i][bad] = Eb[i], Wb[i]
        E, H = Ec[-1], Wc[-1]
        CzE = np.stack([Cz @ e for e in Ec], axis=1)                  # (B, s-1, r, n2)
        G = np.stack([Cz @ w for w in Wc], axis=1)                    # (B, s-1, s, r, r)
        sp = s - 1
        q = sp * r
        Phi = np.broadcast_to(np.eye(n2), (B, n2, n2)).copy()
        for j in range(n_sub):
            Dj = D[j]                                                 # (s, r, r)
            # (I + G'' D'') z' = (CzE' - G'_0 D_0 Cz) x;  x+ = (E - H_0 D_0 Cz) x - H'' D'' z'
            GD = G[:, :, 1:] @ Dj[1:]                                 # (B, sp, sp, r, r)
            lhs = np.eye(q) + GD.transpose(0, 1, 3, 2, 4).reshape(B, q, q)
            D0Cz = Dj[0] @ Cz                                         # (r, n2)
            rhs = (CzE - G[:, :, 0] @ D0Cz).reshape(B, q, n2)
            z = np.linalg.solve(lhs, rhs).reshape(B, sp, r, n2)
            HD = H[:, 1:] @ Dj[1:]                                    # (B, sp, n2, r)
            T = E - H[:, 0] @ D0Cz - (HD @ z).sum(axis=1)
            Phi = T @ Phi
        mu = np.linalg.eigvals(Phi)
        return np.abs(mu).max(axis=1) if mu.shape[1] else np.zeros(B)


#: largest 1-norm condition number of the eigenvectors of the mean generator for the node maps
#: by eigen-decomposition (their error is about this times the rounding); beyond it, by the
#: exponential of the augmented generator
EIG_CONDITION_LIMIT = 1e6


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


def _node_maps_eig(A, Bin, To, Ti, h, nodes, L):
    """Node maps of the exponential collocation by the eigen-decomposition of the mean
    generator A = V diag(lambda) V^-1 ((n2, n2), or (B, n2, n2) per speed).

    Over t = c h from the node values u_j of the input, interpolated by sum_j l_j(tau / h) u_j:
    x(t) = e^{tA} x0 + sum_j [sum_k L[j, k] k! h^-k t^(k+1) phi_(k+1)(tA)] B u_j (the integral
    of e^{(t - tau) A} tau^k / k!, variation of constants), so every map is V (a diagonal)
    V^-1: O(n2^2) per speed and node instead of the exponential of the augmented (n2 + s r)
    generator. Returns lists over the nodes i >= 1 of Ec (B, n2, n2) and Wc (B, s, n2, r);
    speeds whose eigenvectors are worse conditioned than :data:`EIG_CONDITION_LIMIT` are NaN.
    """
    return _node_maps_of(_eigen_parts(A, Bin, To, Ti), h, nodes, L)


def _eigen_parts(A, Bin, To, Ti):
    """What :func:`_node_maps_eig` takes from the mean generator alone: its eigenvalues, the
    eigenvectors mapped to physical coordinates (To V, V^-1 Ti, V^-1 B) and their 1-norm
    condition number (made once for a speed-independent A)."""
    lam, V = np.linalg.eig(A)
    Vinv = np.linalg.inv(V)
    cond = np.abs(V).sum(axis=-2).max(axis=-1) * np.abs(Vinv).sum(axis=-2).max(axis=-1)
    return lam, To @ V, Vinv @ Ti, Vinv @ Bin, cond


def _node_maps_of(parts, h, nodes, L):
    """:func:`_node_maps_eig` from the :func:`_eigen_parts` of the mean generator."""
    lam, TV, VT, VB, cond = parts              # TV, VT (.., n2, n2); VB (.., n2, r)
    s = nodes.size
    Bn = h.size
    lam = np.broadcast_to(lam, (Bn, lam.shape[-1]))
    fact = np.array([math.factorial(k) for k in range(s)], dtype=float)
    Ec, Wc = [], []
    for c in nodes[1:]:
        t = c * h                                          # (B,)
        z = t[:, None] * lam                               # (B, n2)
        ph = _phi(z, s)                                    # (s, B, n2): phi_1 .. phi_s
        Ec.append(np.real((TV * np.exp(z)[:, None, :]) @ VT))
        # weights of node j: sum_k L[j, k] k! h^-k t^(k+1) phi_(k+1)  =  h sum_k L[j,k] k! c^(k+1)
        wk = (fact * c ** np.arange(1, s + 1))[:, None, None] * ph     # (s, B, n2)
        dj = h[None, :, None] * np.einsum("jk,kbn->jbn", L, wk)        # (s, B, n2)
        weighted = dj.transpose(1, 0, 2)[..., None] * VB[..., None, :, :]    # (B, s, n2, r)
        Wc.append(np.real(TV[..., None, :, :] @ weighted))
    bad = ~(cond <= EIG_CONDITION_LIMIT)
    if np.any(bad):
        for i in range(len(Ec)):
            Ec[i][np.broadcast_to(bad, (Bn,))] = np.nan
    return Ec, Wc


def _node_maps_expm(A, Bin, To, Ti, h, nodes, L):
    """:func:`_node_maps_eig` by the exponential of the augmented generator [[A, B, 0], [0, J]]
    (J shifts the input's Taylor coefficients): any mean system, defective or not."""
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
    fact = np.array([math.factorial(k) for k in range(s)], dtype=float)
    Ec, Wc = [], []
    for c in nodes[1:]:
        Ex = _expm_batched((c * h)[:, None, None] * Abar)
        Ik = [Ex[:, :n2, n2 + k * r:n2 + (k + 1) * r] for k in range(s)]
        Wj = [sum(L[j, k] * fact[k] / h[:, None, None] ** k * Ik[k] for k in range(s))
              for j in range(s)]
        Ec.append(To @ Ex[:, :n2, :n2] @ Ti)
        Wc.append(np.stack([To @ w for w in Wj], axis=1))             # (B, s, n2, r)
    return Ec, Wc


def _expm_batched(X: np.ndarray) -> np.ndarray:
    """exp of each matrix of a stack (..., n, n): scaling to norm <= 1/4 and squaring of the
    degree-13 Taylor polynomial (its remainder, 0.25^14 / 14! = 4e-20, is far below rounding),
    in groups of equal scaling."""
    out = np.empty_like(X)
    norm = np.abs(X).sum(axis=-2).max(axis=-1)
    sc = np.where(norm > 0.25, np.ceil(np.log2(np.maximum(norm, 1e-300) / 0.25)), 0).astype(int)
    I = np.eye(X.shape[-1])
    for k in np.unique(sc):
        sel = sc == k
        Y = X[sel] / 2.0 ** k
        E = np.broadcast_to(I, Y.shape).copy()
        term = E.copy()
        for i in range(1, 14):
            term = term @ Y / i
            E = E + term
        for _ in range(int(k)):
            E = E @ E
        out[sel] = E
    return out
