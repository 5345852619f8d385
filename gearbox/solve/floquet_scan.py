"""Parametric stability over a list of speeds: exact flags and unstable ranges (docs/model.md §5).

The flag of a speed is max |mu| <= 1 + tolerance over the period of the whole stiffness. For a
stiffness with shaft orders that period is the common period (918 mesh cycles for 27/34 teeth),
whose exact monodromy costs thousands of sub-steps; a map therefore works in three passes:

1. *Cheap pass*: each uncoupled class of modes (:mod:`gearbox.solve.floquet_blocks`) over one
   mesh cycle, with the mesh-periodic part of its stiffness (the orders that are multiples of
   the mesh order), at every map speed (:mod:`gearbox.solve.mesh_cycle`). Where the stiffness
   has no shaft orders this is already the exact multiplier. A class proven below the max |mu|
   of the modes outside every class (at least the rigid rotation's 1) by repeated squaring of
   its monodromy (:func:`gearbox.solve.mesh_cycle.inside_radius`) cannot set the result and
   takes that bound instead of its eigenvalues.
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
from .collocation_shooting import CollocationShooting
from .floquet_blocks import decompose
from .mesh_cycle import MeshCycle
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

    def cheap_values(self, speeds, floor=None) -> np.ndarray:
        """:meth:`cheap_value` at many speeds at once (:func:`mesh_cycle_multipliers`); with
        ``floor`` (B,), a bound below it where the class is proven to stay below it
        (:meth:`MeshCycle.__call__`)."""
        mu = self.mesh_cycle()(speeds, floor)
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
            # a class proven below the free modes' max |mu| (the rigid rotation's 1) does not
            # set the result, and its eigenvalues are not needed
            cheap[c, sl] = cl.cheap_values(f_sorted[sl], free[sl])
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
