"""Shared preparation of the periodic solvers (harmonic balance and shooting).

Splits the mean system into rigid and elastic modal coordinates, stacks the low-rank mesh rows,
tabulates the Fourier coefficients of the stiffness matrices S_m and of the force, and validates
speeds and external forces. Pure numerics, no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from math import gcd

import numpy as np

from ..core.errors import Problem, SolverError, SpecError
from ..core.fourier import FourierSeries
from ..model.modal import modal_split
from ..model.system import LTVSystem

# Coefficients below this fraction of a function's largest one are numerical noise (FFT fits);
# they are dropped so that the exact harmonic structure (e.g. mesh order only) is recognised.
NEGLIGIBLE = 1e-13
CONDITION_LIMIT = 1e8     # complex modal eigenvectors worse than this: use direct solves


def check_speed(speed_hz, path: str = "speed_hz"):
    s = np.asarray(speed_hz, dtype=float)
    bad = ~np.isfinite(s) | (s <= 0)
    if s.size == 0 or np.any(bad):
        raise SpecError([Problem(path, "must be finite and > 0 [Hz]",
                                 s[bad].tolist() if s.size else [])])
    return s


def two_sided(orders: np.ndarray) -> np.ndarray:
    k = np.asarray(orders, dtype=np.int64)
    pos = k[k > 0]
    return np.concatenate([-pos[::-1], k[k == 0][:1] if np.any(k == 0) else [], pos]).astype(
        np.int64)


def _significant(fs: FourierSeries) -> dict:
    a = np.abs(fs.coefficients)
    if a.size == 0:
        return {}
    keep = a > NEGLIGIBLE * a.max()
    return {int(k): complex(c) for k, c, ok in zip(fs.orders, fs.coefficients, keep) if ok}


def _check_period(system: LTVSystem, fs: FourierSeries, path: str, problems: list):
    if fs.period_revs != system.period_revs:
        problems.append(Problem(path, f"period_revs must equal the system's "
                                      f"{system.period_revs}", fs.period_revs))


def external_force_coefficients(system: LTVSystem, external_force) -> dict:
    """``{dof: FourierSeries}`` -> ``{order: complex (n_dof,)}``; validated."""
    out: dict = {}
    if external_force is None:
        return out
    problems = []
    if not isinstance(external_force, dict):
        raise SpecError([Problem("external_force", "must be a dict {dof: FourierSeries}",
                                 type(external_force).__name__)])
    for dof, fs in external_force.items():
        path = f"external_force[{dof!r}]"
        if isinstance(dof, str):
            if dof not in system.dof_names:
                problems.append(Problem(path, "unknown DOF name", dof))
                continue
            i = system.dof_names.index(dof)
        elif isinstance(dof, (int, np.integer)) and 0 <= dof < system.n_dof:
            i = int(dof)
        else:
            problems.append(Problem(path, f"DOF must be a name or an index < {system.n_dof}", dof))
            continue
        if not isinstance(fs, FourierSeries):
            problems.append(Problem(path, "must be a FourierSeries", type(fs).__name__))
            continue
        _check_period(system, fs, path, problems)
        for k, c in _significant(fs).items():
            out.setdefault(k, np.zeros(system.n_dof, dtype=complex))[i] += c
    if problems:
        raise SpecError(problems)
    return out


def stiffness_orders(system: LTVSystem) -> np.ndarray:
    """Positive base orders at which some S_m (hence K and C) varies, ascending."""
    ks = set()
    for m in system.meshes:
        for fs in (m.a0, m.a1, m.a2):
            ks.update(k for k in _significant(fs) if k > 0)
    return np.array(sorted(ks), dtype=np.int64)


def excitation_orders(system: LTVSystem, external_force=None) -> np.ndarray:
    """Base orders present in the force F = sum W^T [a0 e, a1 e] + Q, ascending."""
    ks = set(external_force_coefficients(system, external_force))
    for m in system.meshes:
        for fs in m.force_coefficients():
            ks.update(_significant(fs))
    return np.array(sorted(ks), dtype=np.int64)


@dataclass(frozen=True, eq=False)
class Prepared:
    """Speed-independent data of the periodic solvers for one system and force.

    Attributes
    ----------
    M, K_support : ndarray (n, n)
    rigid : ndarray (n, n_r)
        M-orthonormal basis of the null space of the mean stiffness.
    elastic : ndarray (n, n_e)
        M-orthonormal undamped elastic modes of the mean system.
    omega2 : ndarray (n_e,)
        Their squared natural frequencies [rad^2/s^2].
    C_modal : ndarray (n_e, n_e)
        Mean damping (meshes and support) in elastic modal coordinates (not diagonal in general).
    C_support : ndarray (n, n)
        Constant support damping (bearing dampers, Rayleigh) in physical coordinates.
    G_modal, G_support : ndarray (n_e, n_e), (n, n) or None
        Gyroscopic matrix per unit *base* angular frequency w0 = Omega / period_revs (so
        period_revs G1), in elastic modal and physical coordinates; None without gyroscopic
        term. The speed-dependent parts: :func:`at_base_frequency` adds w0 G to C_modal and
        C_support for one speed.
    W : ndarray (r, n)
        Stacked mesh rows, r = 2 n_mesh. B = W elastic, shape (r, n_e).
    D : ndarray (r,)
        Mesh damping c_d of each row [s].
    S : dict
        ``{order k >= 0: (r, r) complex}``: block-diagonal Fourier coefficients of S_m(theta).
    force : dict
        ``{order k >= 0: (n,) complex}``: Fourier coefficients of F(theta) [N, N m].
    order_gcd : int
        gcd of the stiffness-variation orders (0 when the stiffness is constant).
    modal : tuple or None
        (lambda (2n_e,), V_top (n_e, 2n_e), (V^-1)[:, n_e:] (2n_e, n_e)) of the damped state
        matrix [[0, I], [-Omega^2, -C_modal]]; None when its eigenvectors are ill-conditioned.
    """

    M: np.ndarray
    K_support: np.ndarray
    rigid: np.ndarray
    elastic: np.ndarray
    omega2: np.ndarray
    C_modal: np.ndarray
    C_support: np.ndarray
    W: np.ndarray
    B: np.ndarray
    D: np.ndarray
    S: dict
    force: dict
    order_gcd: int
    modal: tuple | None
    G_modal: np.ndarray | None = None
    G_support: np.ndarray | None = None
    # at_base_frequency's results by speed: a converged speed map visits each speed once per
    # harmonic set it tries, and the damped eigen-analysis of that speed is the same each time
    speed_cache: dict | None = field(default=None, compare=False, repr=False)

    @property
    def speed_dependent(self) -> bool:
        """True when the mean system depends on the speed (gyroscopic term not yet applied)."""
        return self.G_modal is not None

    @property
    def n_dof(self) -> int:
        return self.M.shape[0]

    @property
    def n_rigid(self) -> int:
        return self.rigid.shape[1]

    @property
    def n_elastic(self) -> int:
        return self.elastic.shape[1]

    @property
    def rank(self) -> int:
        return self.W.shape[0]


def rigid_elastic(system: LTVSystem):
    """(rigid basis, elastic basis, omega^2) of the mean undamped system (eq. 30), by the one
    :func:`gearbox.model.modal.modal_split`, checked for what the periodic solvers need.

    Raises
    ------
    SpecError
        M not symmetric positive definite.
    SolverError
        Mean stiffness indefinite, or a zero-frequency mode not shared by every W_m (it would be
        excited parametrically and cannot be removed exactly).
    """
    split = modal_split(system.M, system.mean_stiffness(), system.dof_names)
    rigid, elastic = split.rigid, split.elastic
    for m in system.meshes:
        leak = np.linalg.norm(m.W @ rigid) if rigid.size else 0.0
        if leak > 1e-7 * np.linalg.norm(m.W) * max(np.linalg.norm(rigid), 1e-300):
            raise SolverError(f"mesh {m.name!r}: a zero-frequency mode of the mean stiffness "
                              f"deflects the mesh (|W phi| = {leak:.3e}); it is not a rigid mode")
    C = system.support_damping()
    if system.has_gyroscopic:
        C = C + np.asarray(system.G1, dtype=float)
    if rigid.size and np.any(C):
        # a damped rigid-body mode would not decouple: its rate would be coupled to the elastic
        # motion (validation keeps dampers beside springs and Rayleigh M projected)
        leak = np.linalg.norm(C @ rigid)
        if leak > 1e-9 * np.linalg.norm(C) * max(np.linalg.norm(rigid), 1e-300):
            raise SolverError(f"the support damping or the gyroscopic term acts on a "
                              f"zero-frequency (rigid-body) mode (|C phi| = {leak:.3e}); "
                              "dampers need a spring beside them")
    return rigid, elastic, split.elastic_omega2


def prepare(system: LTVSystem, external_force=None) -> Prepared:
    """Speed-independent data for :mod:`gearbox.solve.harmonic_balance` and :mod:`gearbox.solve.shooting`."""
    problems = []
    for i, m in enumerate(system.meshes):
        for name in ("a0", "a1", "a2", "ste"):
            _check_period(system, getattr(m, name), f"meshes[{i}].{name}", problems)
        if np.asarray(m.W).shape != (2, system.n_dof):
            problems.append(Problem(f"meshes[{i}].W", f"must have shape (2, {system.n_dof})",
                                    np.asarray(m.W).shape))
        if not np.isfinite(m.damping) or m.damping < 0:
            problems.append(Problem(f"meshes[{i}].damping", "must be finite and >= 0 [s]",
                                    m.damping))
    if problems:
        raise SpecError(problems)
    force = external_force_coefficients(system, external_force)
    rigid, elastic, omega2 = rigid_elastic(system)
    nm = len(system.meshes)
    W = (np.concatenate([np.asarray(m.W, dtype=float) for m in system.meshes])
         if nm else np.zeros((0, system.n_dof)))
    D = np.repeat([float(m.damping) for m in system.meshes], 2)
    S: dict = {}
    for i, m in enumerate(system.meshes):
        c = [_significant(fs) for fs in (m.a0, m.a1, m.a2)]
        for k in set().union(*c):
            blk = S.setdefault(k, np.zeros((2 * nm, 2 * nm), dtype=complex))
            a0, a1, a2 = (ci.get(k, 0.0) for ci in c)
            blk[2 * i:2 * i + 2, 2 * i:2 * i + 2] = [[a0, a1], [a1, a2]]
        fa, fb = (_significant(fs) for fs in m.force_coefficients())
        for k in set(fa) | set(fb):
            v = force.setdefault(k, np.zeros(system.n_dof, dtype=complex))
            v += m.W[0] * fa.get(k, 0.0) + m.W[1] * fb.get(k, 0.0)
    S.setdefault(0, np.zeros((2 * nm, 2 * nm), dtype=complex))
    g = 0
    for k in S:
        if k > 0:
            g = gcd(g, int(k))
    B = W @ elastic
    C_support = system.support_damping()
    C_modal = B.T @ (D[:, None] * S[0].real) @ B + elastic.T @ C_support @ elastic
    G_modal = G_support = None
    if system.has_gyroscopic:
        G_support = system.period_revs * np.asarray(system.G1, dtype=float)
        G_modal = elastic.T @ G_support @ elastic
    return Prepared(M=np.asarray(system.M, dtype=float), K_support=np.asarray(system.K_support,
                    dtype=float), rigid=rigid, elastic=elastic, omega2=omega2, C_modal=C_modal,
                    C_support=C_support, W=W, B=B, D=D, S=S, force=force, order_gcd=g,
                    modal=None if G_modal is not None else damped_modes(omega2, C_modal),
                    G_modal=G_modal, G_support=G_support,
                    speed_cache={} if G_modal is not None else None)


def damped_modes(omega2: np.ndarray, C_modal: np.ndarray):
    """Eigen-decomposition of the damped state matrix [[0, I], [-Omega^2, -C_modal]] for the
    receptances (see :class:`Prepared`); None when its eigenvectors are ill-conditioned."""
    n_e = omega2.size
    A = np.block([[np.zeros((n_e, n_e)), np.eye(n_e)], [-np.diag(omega2), -C_modal]])
    lam, V = np.linalg.eig(A)
    if n_e and np.linalg.cond(V) < CONDITION_LIMIT:
        Vinv = np.linalg.inv(V)
        return (lam, V[:n_e], Vinv[:, n_e:])
    return None


def at_base_frequency(prep: Prepared, w0: float) -> Prepared:
    """The mean system of one speed: w0 G added to the damping (w0 = Omega / period_revs, the
    base angular frequency [rad/s]); ``prep`` itself when it has no gyroscopic term."""
    if prep.G_modal is None:
        return prep
    key = float(w0)
    cache = prep.speed_cache
    if cache is not None and key in cache:
        return cache[key]
    C_modal = prep.C_modal + key * prep.G_modal
    out = replace(prep, C_modal=C_modal, C_support=prep.C_support + key * prep.G_support,
                  modal=damped_modes(prep.omega2, C_modal), G_modal=None, G_support=None,
                  speed_cache=None)
    if cache is not None:
        # bounded to about 256 MB: the damped eigenvectors (2 n_e x 2 n_e complex, half kept
        # twice) and the two damping matrices of each speed; a 2000-speed map of a pair on
        # Timoshenko shafts (35 elastic modes) fits
        ne, nd = prep.n_elastic, prep.n_dof
        entry = 16 * 4 * ne * ne + 8 * (ne * ne + nd * nd) + 1
        if len(cache) >= max(64, int(256e6 // entry)):
            cache.clear()
        cache[key] = out
    return out
