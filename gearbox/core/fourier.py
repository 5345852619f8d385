"""Sparse real Fourier series in the angle of the reference gear.

Every periodic quantity of a train at constant speed (contact length, offset, STE, stiffness
coefficients, response) is a real function of the reference gear angle theta [rad] with the
common period ``2*pi*period_revs``: ``period_revs`` reference revolutions after which every gear
and every mesh are back in phase (docs/model.md §5; 34 pinion revolutions for a 27/34 pair). Its
harmonics are integer *base orders* k, i.e. k / period_revs events per reference revolution:

    f(theta) = c_0 + 2 Re sum_{k>0} c_k exp(i k theta / period_revs)

so shaft order m of a gear turning at ratio rho (revs per reference rev) is base order
m * rho * period_revs and mesh order n is n * Z * rho * period_revs. Keeping the series sparse
makes the exact common period cheap (paper eq. 38 bookkeeping, without a dense FFT grid).

This module is pure numerics: no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FourierSeries:
    """Real periodic function stored by its non-negative harmonics.

    Attributes
    ----------
    orders : ndarray of int, shape (n,)
        Distinct non-negative base orders, ascending.
    coefficients : ndarray of complex, shape (n,)
        c_k for each order; c_0 is real (the mean). Units are those of the function.
    period_revs : int
        Reference-gear revolutions in one common period.
    """

    orders: np.ndarray
    coefficients: np.ndarray
    period_revs: int = 1

    def __post_init__(self):
        k = np.asarray(self.orders, dtype=np.int64).ravel()
        c = np.asarray(self.coefficients, dtype=complex).ravel()
        if k.shape != c.shape:
            raise ValueError("orders and coefficients must have the same length")
        if np.any(k < 0):
            raise ValueError("orders must be non-negative")
        # merge duplicates and sort, so two series can be compared and added term by term
        uk, inv = np.unique(k, return_inverse=True)
        uc = np.zeros(uk.shape, dtype=complex)
        np.add.at(uc, inv, c)
        if uk.size and uk[0] == 0:
            uc[0] = uc[0].real
        object.__setattr__(self, "orders", uk)
        object.__setattr__(self, "coefficients", uc)
        object.__setattr__(self, "period_revs", int(self.period_revs))

    # construction -------------------------------------------------------------------------
    @classmethod
    def constant(cls, value: float, period_revs: int = 1) -> "FourierSeries":
        return cls(np.array([0]), np.array([complex(value)]), period_revs)

    @classmethod
    def zero(cls, period_revs: int = 1) -> "FourierSeries":
        return cls(np.array([], dtype=np.int64), np.array([], dtype=complex), period_revs)

    @classmethod
    def from_cosines(cls, terms, period_revs: int = 1, mean: float = 0.0) -> "FourierSeries":
        """From ``[(order, amplitude, phase_rad), ...]`` meaning amplitude*cos(k theta/N + phase)."""
        ks = [0] + [int(k) for k, _, _ in terms]
        cs = [complex(mean)] + [0.5 * a * np.exp(1j * p) if k > 0 else a * np.cos(p)
                               for k, a, p in terms]
        return cls(np.array(ks), np.array(cs), period_revs)

    @classmethod
    def from_samples(cls, values, max_order: int | None = None, period_revs: int = 1,
                     order_step: int = 1) -> "FourierSeries":
        """Fit to equally spaced samples over one period of ``2*pi*period_revs/order_step``.

        ``order_step`` > 1 means the samples cover one period of a faster function (e.g. one
        mesh cycle) whose harmonic n is base order n*order_step.
        """
        v = np.asarray(values, dtype=float)
        c = np.fft.rfft(v) / v.size
        n = c.size - 1 if max_order is None else min(int(max_order), c.size - 1)
        # drop the Nyquist bin for even sample counts: it has no well-defined phase
        if v.size % 2 == 0 and n == c.size - 1:
            n -= 1
        return cls(np.arange(n + 1) * order_step, c[: n + 1], period_revs)

    # algebra ------------------------------------------------------------------------------
    def _check(self, other: "FourierSeries"):
        if other.period_revs != self.period_revs:
            raise ValueError(f"period mismatch: {self.period_revs} vs {other.period_revs} revs")

    def __add__(self, other):
        if np.isscalar(other):
            other = FourierSeries.constant(float(other), self.period_revs)
        self._check(other)
        return FourierSeries(np.concatenate([self.orders, other.orders]),
                             np.concatenate([self.coefficients, other.coefficients]),
                             self.period_revs)

    __radd__ = __add__

    def __neg__(self):
        return FourierSeries(self.orders, -self.coefficients, self.period_revs)

    def __sub__(self, other):
        return self + (-other)

    def scaled(self, factor: float) -> "FourierSeries":
        return FourierSeries(self.orders, self.coefficients * float(factor), self.period_revs)

    def full(self):
        """Two-sided (orders, coefficients) including negative orders."""
        pos = self.orders > 0
        k = np.concatenate([-self.orders[pos][::-1], self.orders])
        c = np.concatenate([np.conj(self.coefficients[pos][::-1]), self.coefficients])
        return k, c

    def __mul__(self, other):
        if np.isscalar(other):
            return self.scaled(other)
        self._check(other)
        ka, ca = self.full()
        kb, cb = other.full()
        k = (ka[:, None] + kb[None, :]).ravel()
        c = (ca[:, None] * cb[None, :]).ravel()
        keep = k >= 0
        return FourierSeries(k[keep], c[keep], self.period_revs)

    __rmul__ = __mul__

    # evaluation ---------------------------------------------------------------------------
    @property
    def mean(self) -> float:
        return float(self.coefficients[0].real) if self.orders.size and self.orders[0] == 0 else 0.0

    def __call__(self, theta):
        """Value at reference angle(s) theta [rad]."""
        th = np.asarray(theta, dtype=float)
        phase = np.multiply.outer(th, self.orders / self.period_revs)
        w = np.where(self.orders == 0, 1.0, 2.0)
        return np.real(np.exp(1j * phase) @ (w * self.coefficients))

    def derivative(self, theta):
        """d f / d theta at theta [units per rad]."""
        th = np.asarray(theta, dtype=float)
        nu = self.orders / self.period_revs
        phase = np.multiply.outer(th, nu)
        return np.real(np.exp(1j * phase) @ (2.0 * 1j * nu * self.coefficients))

    def pruned(self, rel_tol: float = 0.0) -> "FourierSeries":
        """Drop harmonics with |c_k| <= rel_tol * max|c_k| (exact zeros when rel_tol = 0)."""
        a = np.abs(self.coefficients)
        keep = a > rel_tol * (a.max() if a.size else 0.0)
        if self.orders.size and self.orders[0] == 0:
            keep[0] = True
        return FourierSeries(self.orders[keep], self.coefficients[keep], self.period_revs)

    def restricted(self, orders) -> "FourierSeries":
        """Keep only the given base orders."""
        keep = np.isin(self.orders, np.asarray(list(orders), dtype=np.int64))
        return FourierSeries(self.orders[keep], self.coefficients[keep], self.period_revs)

    def rms_dynamic(self) -> float:
        """r.m.s. of f - mean over the period."""
        pos = self.orders > 0
        return float(np.sqrt(2.0 * np.sum(np.abs(self.coefficients[pos]) ** 2)))
