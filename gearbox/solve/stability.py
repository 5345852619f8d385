"""Parametric stability of the LTV system at constant speed: Floquet multipliers (docs/model.md §5).

Over one period P of the stiffness the free response maps x(P) = Phi x(0) (the monodromy
matrix); the train is parametrically unstable where some |mu| = |eig(Phi)| > 1, and there no
harmonic-balance steady state describes what it does.

Two ways to get Phi:

- ``"collocation"``: the product of the affine sub-step maps of the exponential collocation
  integrator (:class:`gearbox.transient.exponential.ExponentialStepper`, order 6). The mean system is
  integrated exactly and only the rank-2-per-mesh variation is collocated, so the number of
  sub-steps follows the harmonics of the mesh functions, not the natural frequencies: a mesh
  cycle of configuration 1 takes about ten sub-steps at any speed. Fast enough to flag every
  point of a 2000-point speed map.
- ``"shooting"``: DOP853 on the variational equations (:func:`gearbox.solve.shooting.floquet_multipliers`),
  the independent reference the collocation product is tested against.

A stiffness with shaft orders has the whole common period as its period (918 mesh cycles for
27/34), so an exact product costs thousands of sub-steps per speed. Beyond ``max_mesh_cycles``
mesh cycles per period the collocation scanner therefore takes the multipliers of the
mesh-periodic part of the stiffness (the orders that are multiples of the mesh order), and says
so in :attr:`FloquetScanner.approximation`: the shaft-order terms are a small modulation of the
mesh-order variation that drives the principal instabilities. ``method="shooting"`` is always
exact over the full period.

A speed map does not use :meth:`FloquetScanner.max_multiplier` speed by speed but
:meth:`FloquetScanner.scan`: the cheap one-mesh-cycle scan of each uncoupled class of modes, the
exact multipliers over the whole period where the flag can differ from it (unstable speeds,
their neighbours, tongues a first-order estimate predicts between the map's speeds), and the
edges of each unstable range bisected to a stated resolution (:mod:`gearbox.solve.floquet_scan`).
Its flags are exact; :attr:`FloquetScanner.approximation` describes only
:meth:`~FloquetScanner.max_multiplier` and :meth:`~FloquetScanner.multipliers`.

Rigid modes have multiplier 1 (the free rotation is neutrally stable); modes that the meshes do
not touch are undamped and have |mu| = 1 too, so "stable" means |mu| <= 1 + tolerance. The
collocation scan integrates only the modes the meshes reach (:func:`mesh_coupled_part`); the
others have the exact multipliers exp(lambda P) of their constant coefficients (for the rigid
modes exactly 1, where the eigenvalues of the whole monodromy's Jordan block come out
1 +- 1e-7). That also keeps a Craig-Bampton system's scan small: 16 of its 36 modes for
examples/spur_pair_shafts.toml.
"""
from __future__ import annotations

from math import gcd

import numpy as np

from ..core.errors import Problem, SpecError
from ..core.threads import small_matrix_work
from ..model.system import LTVSystem
from ..transient.methods import create_stepper
from .floquet_scan import DEFAULT_RESOLUTION, ExactFloquet, FloquetScan
from .shooting import floquet_multipliers, minimal_period

METHODS = ("collocation", "shooting")


class FloquetScanner:
    """Floquet multipliers of one system at many speeds, reusing what can be reused."""

    def __init__(self, system: LTVSystem, method: str = "collocation", *, order: int = 6,
                 max_phase_step: float = 1.0, rtol: float = 1e-10, max_mesh_cycles: int = 64):
        if method not in METHODS:
            raise SpecError([Problem("stability.method", "must be one of " + ", ".join(METHODS),
                                     method)])
        self.system, self.method, self.rtol = system, method, rtol
        self.approximation = ""
        self._stepper = None            # of the whole scanned system, made for monodromy()
        self._split = None              # (coupled stepper or None, rest), made on first use
        if method == "collocation":
            scanned = system
            mesh_part = _mesh_periodic_part(system)
            if mesh_part is not None:
                full, part = _stiffness_gcd(system), _stiffness_gcd(mesh_part)
                if full and part and part // full > max_mesh_cycles:
                    scanned = mesh_part
                    self.approximation = ("mesh-periodic part of the stiffness (shaft-order "
                                          "terms left out of the Floquet scan)")
            self._scanned = scanned
            self._options = {"order": order, "max_phase_step": max_phase_step, "max_step": 1.0}

    def _coupled_split(self):
        """(stepper of the modes the meshes reach or None, eigenvalues of the others at a
        speed): the per-speed collocation integrates only the modes the meshes reach (directly
        or through the damping); the others are a constant-coefficient system whose
        multipliers are exp(lambda P) exactly (a Craig-Bampton system: 16 of 36 modes for the
        example pair). Made on first use: a speed map's :meth:`scan` does not need it."""
        if self._split is None:
            coupled, rest = mesh_coupled_part(self._scanned)
            self._split = (None if coupled is None
                           else create_stepper(coupled, "fast", **self._options), rest)
        return self._split

    @small_matrix_work
    def multipliers(self, speed_hz: float) -> np.ndarray:
        """All multipliers over the stiffness period at a speed [Hz], by decreasing modulus."""
        if self.method == "shooting":
            return floquet_multipliers(self.system, speed_hz, rtol=self.rtol)
        mu = self._collocation(speed_hz)
        return mu[np.argsort(-np.abs(mu))]

    @small_matrix_work
    def max_multiplier(self, speed_hz: float) -> float:
        """max |mu| over the stiffness period at a speed [Hz]."""
        if self.method == "shooting":
            mu = floquet_multipliers(self.system, speed_hz, rtol=self.rtol)
            return float(np.abs(mu).max()) if mu.size else 0.0
        mu = self._collocation(speed_hz)
        return float(np.abs(mu).max()) if mu.size else 0.0

    @small_matrix_work
    def monodromy(self, speed_hz: float) -> np.ndarray:
        """Phi (2 n_dof x 2 n_dof) in [q, q'] coordinates over the stiffness period."""
        f = float(speed_hz)
        if not (np.isfinite(f) and f > 0):
            raise SpecError([Problem("speed_hz", "must be finite and > 0 [Hz]", speed_hz)])
        P = minimal_period(self._scanned, f, include_force=False)
        if self._stepper is None:
            self._stepper = create_stepper(self._scanned, "fast", **self._options)
        return self._stepper.transition_matrix(P, f)

    @small_matrix_work
    def exact_multipliers(self, speed_hz: float) -> np.ndarray:
        """All multipliers over the whole stiffness period at a speed [Hz], by decreasing
        modulus, never from the mesh-periodic part: the uncoupled classes of modes each as the
        product of its sub-step maps over the period (``"collocation"``), or DOP853
        (``"shooting"``, elastic modes only)."""
        f = float(speed_hz)
        if not (np.isfinite(f) and f > 0):
            raise SpecError([Problem("speed_hz", "must be finite and > 0 [Hz]", speed_hz)])
        if self.method == "shooting":
            return floquet_multipliers(self.system, f, rtol=self.rtol)
        return self._exact_floquet().multipliers(f)

    @small_matrix_work
    def scan(self, speeds_hz, *, tolerance: float = 1e-6,
             resolution: float = DEFAULT_RESOLUTION, progress=None) -> FloquetScan:
        """Exact stability flags at many speeds [Hz] and the unstable ranges with edges
        bisected to ``resolution`` (relative speed), :func:`gearbox.solve.floquet_scan.scan`.
        ``"shooting"``: DOP853 at every speed, ranges as runs of the given speeds (no
        refinement). ``progress(k)`` is called with the number of speeds done."""
        problems = []
        if not (isinstance(tolerance, (int, float)) and np.isfinite(tolerance)
                and tolerance >= 0):
            problems.append(Problem("stability.tolerance", "must be a finite number >= 0",
                                    tolerance))
        if not (isinstance(resolution, (int, float)) and 0 < resolution < 0.1):
            problems.append(Problem("stability.resolution", "must be in (0, 0.1) (relative)",
                                    resolution))
        if problems:
            raise SpecError(problems)
        if self.method == "collocation":
            ef = self._exact_floquet()
            ef.tolerance = float(tolerance)
            for cl in ef.classes:
                cl.tol = float(tolerance)
            return ef.scan(speeds_hz, resolution=resolution, progress=progress)
        f = np.asarray(speeds_hz, dtype=float)
        mmax = np.empty(f.size)
        for j, x in enumerate(f):
            mmax[j] = self.max_multiplier(float(x))
            if progress is not None:
                progress(1)
        stable = np.where(mmax <= 1.0 + tolerance, 1.0, 0.0)
        o = np.argsort(f)
        ranges, start = [], None
        for i, j in enumerate(o):
            if stable[j] == 0.0 and start is None:
                start = float(f[j])
            if stable[j] == 0.0 and (i + 1 == o.size or stable[o[i + 1]] != 0.0):
                ranges.append((start, float(f[j])))
                start = None
        return FloquetScan(f, mmax, stable, np.ones(f.size, dtype=bool), ranges, 0.0,
                           f.size, 0)

    def _exact_floquet(self) -> ExactFloquet:
        if getattr(self, "_exact", None) is None:
            self._exact = ExactFloquet(self.system)
        return self._exact

    def _collocation(self, speed_hz: float) -> np.ndarray:
        coupled, rest = self._coupled_split()
        if coupled is None:
            return np.linalg.eigvals(self.monodromy(speed_hz))
        f = float(speed_hz)
        if not (np.isfinite(f) and f > 0):
            raise SpecError([Problem("speed_hz", "must be finite and > 0 [Hz]", speed_hz)])
        P = minimal_period(self._scanned, f, include_force=False)
        mu = np.linalg.eigvals(coupled.transition_matrix(P, f)) \
            if coupled.system.n_dof else np.zeros(0, complex)
        return np.concatenate([mu, np.exp(rest(f) * P)])


def mesh_coupled_part(system: LTVSystem):
    """(the system on the modes the meshes reach, speed [Hz] -> eigenvalues of the others), or
    (None, None) when the meshes reach every mode.

    In the mass-normalised modes of the mean system (eq. 30) the stiffness varies only through
    W Phi (rank 2 per mesh) and the modes couple otherwise only through the mean damping
    Phi^T C Phi and the gyroscopic term Omega Phi^T G1 Phi. Modes no mesh deflects and no such
    chain of couplings joins to one that does (rigid modes, bending normal to the line of action
    of a spur pair without gyroscopic term, shaft modes of other planes) form a
    constant-coefficient system: over a period P their Floquet multipliers are exp(lambda P),
    lambda the eigenvalues of [[0, I], [-Omega^2, -(C + Omega G1)]] of those modes. The rest is
    an LTV system in modal coordinates (M = I, K_support = Phi^T K_support Phi, C_support, G1,
    W Phi), without torque inputs. Coupling entries below 1e-12 of the largest are rounding of
    the modal analysis (as :func:`gearbox.solve.galerkin.forced_part` judges them).
    """
    from dataclasses import replace as _replace

    from ..model.modal import modal_split
    if not system.meshes:
        return None, None
    split = modal_split(system.M, system.mean_stiffness(), system.dof_names)
    Phi = split.shapes
    W = np.vstack([np.asarray(m.W, dtype=float) for m in system.meshes])
    B = np.abs(W @ Phi)
    tiny = 1e-12
    reach = B.max(axis=0) > tiny * max(B.max(), 1e-300)
    C = Phi.T @ system.mean_damping() @ Phi
    G = Phi.T @ np.asarray(system.G1, dtype=float) @ Phi if system.has_gyroscopic else None
    linked = np.abs(C) > tiny * max(np.abs(C).max(), 1e-300)
    if G is not None:
        linked |= np.abs(G) > tiny * max(np.abs(G).max(), 1e-300)
    while True:
        new = reach | linked[reach].any(axis=0)
        if np.array_equal(new, reach):
            break
        reach = new
    J, R = np.flatnonzero(reach), np.flatnonzero(~reach)
    if R.size == 0:
        return None, None
    PJ = Phi[:, J]
    Cs = None if system.C_support is None else PJ.T @ np.asarray(system.C_support) @ PJ
    coupled = LTVSystem(dof_names=tuple(f"mode{j + 1}" for j in J), M=np.eye(J.size),
                        K_support=PJ.T @ np.asarray(system.K_support, dtype=float) @ PJ,
                        C_support=Cs, G1=None if G is None else G[np.ix_(J, J)],
                        meshes=tuple(_replace(m, W=np.asarray(m.W) @ PJ)
                                     for m in system.meshes),
                        period_revs=system.period_revs, speed_ratios=system.speed_ratios,
                        gear_names=(), reference_gear=system.reference_gear)
    r = R.size
    A = np.zeros((2 * r, 2 * r))
    A[:r, r:] = np.eye(r)
    A[r:, :r] = -np.diag(split.omega2[R])
    A[r:, r:] = -C[np.ix_(R, R)]
    G_RR = None if G is None else G[np.ix_(R, R)]
    if G_RR is None or not np.any(G_RR):
        lam = np.linalg.eigvals(A)
        return coupled, lambda speed_hz: lam

    def rest(speed_hz):
        At = A.copy()
        At[r:, r:] -= 2.0 * np.pi * float(speed_hz) * G_RR
        return np.linalg.eigvals(At)
    return coupled, rest


def _stiffness_gcd(system: LTVSystem) -> int:
    g = 0
    for m in system.meshes:
        for s in (m.a0, m.a1, m.a2):
            for k in s.orders[s.orders > 0]:
                g = gcd(g, int(k))
    return g


def _mesh_periodic_part(system: LTVSystem):
    """The system with each mesh's stiffness restricted to multiples of its mesh order, or None
    when that changes nothing."""
    from dataclasses import replace

    # the mesh order of a mesh is the gcd of the orders of its largest stiffness harmonics
    terms, changed = [], False
    for m in system.meshes:
        a0 = m.a0
        pos = a0.orders > 0
        if not pos.any():
            terms.append(m)
            continue
        k_main = int(a0.orders[pos][np.argmax(np.abs(a0.coefficients[pos]))])
        keep = lambda s: s.restricted([k for k in s.orders if k % k_main == 0])
        new = replace(m, a0=keep(m.a0), a1=keep(m.a1), a2=keep(m.a2))
        changed |= any(len(getattr(new, a).orders) != len(getattr(m, a).orders)
                       for a in ("a0", "a1", "a2"))
        terms.append(new)
    return replace(system, meshes=tuple(terms)) if changed else None
