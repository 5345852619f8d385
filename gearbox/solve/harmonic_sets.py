"""Harmonic sets and periodic steady states of the harmonic balance (paper §5, eqs. 31, 38).

:class:`HarmonicSet` is the set H of non-negative base orders kept in the response
q(t) = Q_0 + 2 Re sum_{k in H, k > 0} Q_k exp(i k w0 t) (the paper's (n_s, n_m) sets of eq. (38),
complete Fourier bases, or closures under the stiffness orders); :class:`SteadyState` holds the
coefficients Q_k and evaluates time histories, r.m.s. values and spectra. Both are re-exported by
:mod:`gearbox.solve.harmonic_balance`. Pure numerics: no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import Problem, SpecError
from ..model.assembly import mesh_base_orders
from ..model.description import Transmission
from ..model.system import LTVSystem
from .periodic import excitation_orders, stiffness_orders, two_sided

__all__ = ["HarmonicSet", "SteadyState", "as_set", "paper_harmonic_set"]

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
            True: combinations of all shafts' sidebands (docs/model.md §5 reading of eq. 38); False:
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


def as_set(harmonics) -> HarmonicSet:
    """A HarmonicSet as given, or one made from a sequence of base orders."""
    return harmonics if isinstance(harmonics, HarmonicSet) else HarmonicSet.from_orders(harmonics)


def paper_harmonic_set(tx: Transmission, mesh_harmonics: int, shaft_harmonics: int,
                       system=None, include_excitation: bool = False) -> HarmonicSet:
    """The paper's (n_s, n_m) set of eq. (38) for every mesh of the train, united.

    Orders |n f_m + m f_si + m' f_sj|, n <= n_m, |m|, |m'| <= n_s, per mesh. When the system has
    no shaft-order content at all, shaft sidebands are dropped (they would be exactly zero).
    ``include_excitation`` adds every order the excitation itself contains (STE force a0 e,
    a1 e): a set that misses a forced order misses that part of the response entirely, and no
    residual-based error estimate can see it.
    """
    orders = mesh_base_orders(tx)
    out = HarmonicSet.from_orders([0])
    for m in tx.meshes:
        o = orders[m.name]
        ns = shaft_harmonics
        if system is not None and not _has_shaft_orders(system, o["mesh"]):
            ns = 0
        out = out | HarmonicSet.paper(mesh_harmonics, ns, o["mesh"], [o["shaft_i"], o["shaft_j"]])
    if include_excitation and system is not None:
        forced = excitation_orders(system)
        if len(forced):
            out = out | HarmonicSet.from_orders(forced)
    return out


def _has_shaft_orders(system, mesh_order: int) -> bool:
    return any(np.any(s.orders % mesh_order != 0)
               for m in system.meshes for s in (m.a0, m.a1, m.a2, m.ste))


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

    def plot(self, dof, axes=None, verify=None):
        """Order spectrum and time history of one DOF
        (:func:`gearbox.plot.results.draw_steady_state`); draws into two ``axes`` or a new
        figure and returns the two axes."""
        from ..plot.results import draw_steady_state
        return draw_steady_state(self, dof, axes, verify=verify)

    def spectrum(self, dof):
        """(frequencies [Hz], single-sided amplitudes): |Q_0| at 0 Hz, 2|Q_k| (peak) above."""
        i = self._index(dof)
        amp = np.where(self.harmonics == 0, 1.0, 2.0) * np.abs(self.Q[i])
        return self.frequencies_hz, amp
