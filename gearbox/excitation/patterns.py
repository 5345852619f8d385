"""Involute mesh-cycle patterns: geometric contact length and loaded STE over one mesh cycle.

Coordinates. The contact zone in the plane of action is a rectangle: x in [0, eps_alpha] along
the path of contact, measured in transverse base pitches p_bt, and y in [0, 1] across the face
(fraction of the face width b). A contact line is inclined at the base helix angle beta_b to
the face-width direction, so across the face it advances eps_beta = b tan(beta_b) / p_bt base
pitches and is b / cos(beta_b) long. Lines follow each other one base pitch apart and move by one
base pitch per mesh cycle. The mesh-cycle position tau in [0, 1) is chosen so that at tau = 0 the
leading end of a line (for spur: a whole new tooth pair) enters the zone at x = 0: line k spans
x in [tau + k - eps_beta, tau + k]. For spur gears 1 < eps_alpha < 2 this puts the double-pair
zone at tau in [0, eps_alpha - 1) and the single-pair zone at [eps_alpha - 1, 1).

Fourier convention: f(tau) = sum_n c_n exp(2 pi i n tau), c_n = integral_0^1 f exp(-2 pi i n tau),
which is :class:`~gearbox.core.fourier.FourierSeries`'s convention once tau is written in base orders
(:func:`cycle_series`).

Pure numerics, no I/O. Functions take a ``kin`` with the attributes of
:class:`~gearbox.excitation.functions.MeshKinematics` (face_width, contact_ratio, overlap_ratio,
base_helix_angle).
"""
from __future__ import annotations

import math

import numpy as np

from ..core.fourier import FourierSeries

_HELICAL_STE_SAMPLES = 4096


def _box(n: np.ndarray, width: float) -> np.ndarray:
    """Fourier coefficients of the indicator of [0, width) (period 1): (1 - e^{-2 pi i n w})/(2 pi i n)."""
    n = np.asarray(n, dtype=float)
    out = np.empty(n.shape, dtype=complex)
    zero = n == 0
    out[zero] = width
    w = 2.0 * np.pi * n[~zero]
    out[~zero] = (1.0 - np.exp(-1j * w * width)) / (1j * w)
    return out


def default_relief_length(contact_ratio: float) -> float:
    """Long tip relief: over the double-pair zone, min(eps_alpha - 1, eps_alpha / 2) base pitches."""
    return min(contact_ratio - 1.0, contact_ratio / 2.0)


def contact_length_cycle_coefficients(kin, max_mesh_order: int) -> np.ndarray:
    """Closed-form c_n, n = 0..max_mesh_order, of the geometric contact length [m].

    Spur: Gamma = b * (number of pairs in contact), a two-level pattern,
    c_n = b (1 - exp(-2 pi i n eps_alpha)) / (2 pi i n), c_0 = b eps_alpha.
    Helical: Gamma is the periodised convolution of the zone [0, eps_alpha] with a line of
    projected length eps_beta (a trapezoid), c_n = b/cos(beta_b) * B_n(eps_alpha) B_n(eps_beta)
    / eps_beta with B_n(w) the coefficient of the box [0, w); c_0 = b eps_alpha / cos(beta_b).
    """
    n = np.arange(int(max_mesh_order) + 1)
    b, ea = kin.face_width, kin.contact_ratio
    if kin.base_helix_angle == 0:
        return b * _box(n, ea)
    eb = kin.overlap_ratio
    return b / math.cos(kin.base_helix_angle) * _box(n, ea) * _box(n, eb) / eb


def cycle_series(coefficients, mesh_order: int, period_revs: int,
                 mesh_phase: float = 0.0) -> FourierSeries:
    """FourierSeries of a mesh-cycle pattern: harmonic n -> base order n*mesh_order.

    tau = mesh_order theta / (2 pi period_revs) + mesh_phase / (2 pi), so c_n gains
    exp(i n mesh_phase).
    """
    c = np.asarray(coefficients, dtype=complex)
    n = np.arange(c.size)
    return FourierSeries(n * int(mesh_order), c * np.exp(1j * n * mesh_phase), period_revs)


def _lines(kin, tau):
    """Indices k of the lines/pairs that can touch the zone, broadcast against tau."""
    tau = np.mod(np.asarray(tau, dtype=float), 1.0)
    kmax = int(math.ceil(kin.contact_ratio + kin.overlap_ratio)) + 1
    return tau[..., None] + np.arange(kmax + 1)


def contact_length_pattern(kin, tau) -> np.ndarray:
    """Geometric contact length Gamma(tau) [m], tau in mesh cycles (any real; periodic)."""
    lead = _lines(kin, tau)
    b, ea = kin.face_width, kin.contact_ratio
    if kin.base_helix_angle == 0:
        return b * np.sum((lead >= 0) & (lead < ea), axis=-1)
    eb = kin.overlap_ratio
    inside = np.clip(lead, 0, ea) - np.clip(lead - eb, 0, ea)
    return b / math.cos(kin.base_helix_angle) * np.sum(inside, axis=-1) / eb


def _relief(x, ea: float, amount: float, length: float):
    """Linear tip relief along the path: amount at x = 0 and x = eps_alpha, zero `length` inside."""
    x = np.asarray(x, dtype=float)
    return amount * (np.maximum(0.0, 1.0 - x / length) + np.maximum(0.0, 1.0 - (ea - x) / length))


def _relief_integral(x, ea: float, amount: float, length: float):
    """Integral of the relief from 0 to clip(x, 0, eps_alpha) [m * base pitches]."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, ea)

    def ramp(u):  # integral_0^u max(0, 1 - v/length) dv for u >= 0
        return 0.5 * length * (1.0 - np.maximum(0.0, 1.0 - u / length) ** 2)

    return amount * (ramp(x) + ramp(ea) - ramp(ea - x))


def loaded_ste_pattern(kin, tau, static_deflection: float, tip_relief: float = 0.0,
                       relief_length: float | None = None) -> np.ndarray:
    """Loaded STE e(tau) [m] of the built-in model.

    Stiffness per unit contact length uniform and every line loaded: the approach e satisfies
    K integral (e - s) dl = W over the contact lines, s the tip relief, so
    e = (static_deflection * Gamma_mean + integral s dl) / Gamma(tau) with
    static_deflection = W / (K Gamma_mean), Gamma_mean = b eps_alpha / cos(beta_b).
    Exact while e >= s everywhere on the lines (for spur: relief not larger than the single-pair
    deflection static_deflection*eps_alpha); with static_deflection = 0 it is the mean relief
    over the lines, i.e. the relief pattern of a lightly loaded mesh.

    Parameters
    ----------
    kin : MeshKinematics-like
    tau : array_like
        Mesh-cycle position(s) [cycles].
    static_deflection : float
        [m]
    tip_relief : float
        Relief at both tips [m].
    relief_length : float, optional
        Relief length [base pitches]; default :func:`default_relief_length`.
    """
    ea = kin.contact_ratio
    length = default_relief_length(ea) if relief_length is None else relief_length
    lead = _lines(kin, tau)
    gamma = contact_length_pattern(kin, tau)
    mean_gamma = kin.face_width * ea / math.cos(kin.base_helix_angle)
    if not tip_relief:
        relief = 0.0
    elif kin.base_helix_angle == 0:
        inside = (lead >= 0) & (lead < ea)
        relief = np.sum(np.where(inside, _relief(lead, ea, tip_relief, length), 0.0), axis=-1)
        relief = relief * kin.face_width
    else:
        eb = kin.overlap_ratio
        relief = np.sum(_relief_integral(lead, ea, tip_relief, length)
                        - _relief_integral(lead - eb, ea, tip_relief, length), axis=-1)
        relief = relief * kin.face_width / math.cos(kin.base_helix_angle) / eb
    return (static_deflection * mean_gamma + relief) / gamma


def _linear_segment_coefficients(n: np.ndarray, a: float, b: float, va: float, vb: float):
    """integral_a^b v(t) exp(-2 pi i n t) dt for v linear from va at a to vb at b."""
    q = (vb - va) / (b - a)
    p = va - q * a
    out = np.empty(n.shape, dtype=complex)
    zero = n == 0
    out[zero] = p * (b - a) + 0.5 * q * (b * b - a * a)
    w = 2.0 * np.pi * n[~zero]

    def F(t):  # antiderivative of (p + q t) exp(-i w t)
        return np.exp(-1j * w * t) * (1j * (p + q * t) / w + q / w ** 2)

    out[~zero] = F(b) - F(a)
    return out


def loaded_ste_cycle_coefficients(kin, max_mesh_order: int, static_deflection: float,
                                  tip_relief: float = 0.0,
                                  relief_length: float | None = None) -> np.ndarray:
    """c_n, n = 0..max_mesh_order, of :func:`loaded_ste_pattern` [m].

    Spur: the pattern is piecewise linear in tau between the breakpoints where a pair enters or
    leaves contact or a relief ramp starts, so the coefficients are integrated exactly segment by
    segment. Helical: 4096 (or more) samples per cycle and an FFT (the pattern is continuous, so
    aliasing decays fast).
    """
    n = np.arange(int(max_mesh_order) + 1)
    if static_deflection == 0 and tip_relief == 0:
        return np.zeros(n.size, dtype=complex)
    ea = kin.contact_ratio
    length = default_relief_length(ea) if relief_length is None else relief_length
    if kin.base_helix_angle > 0:
        samples = max(_HELICAL_STE_SAMPLES, 1 << int(math.ceil(math.log2(16 * (n[-1] + 1)))))
        tau = np.arange(samples) / samples
        c = np.fft.rfft(loaded_ste_pattern(kin, tau, static_deflection, tip_relief, length))
        return c[: n.size] / samples
    breaks = np.unique(np.concatenate([[0.0, 1.0], np.mod([ea, length, ea - length], 1.0)]))
    out = np.zeros(n.size, dtype=complex)
    for a, b in zip(breaks[:-1], breaks[1:]):
        if b - a < 1e-12:
            continue
        t = np.array([a + 0.25 * (b - a), a + 0.75 * (b - a)])
        v = loaded_ste_pattern(kin, t, static_deflection, tip_relief, length)
        slope = (v[1] - v[0]) / (t[1] - t[0])
        out += _linear_segment_coefficients(n, a, b, v[0] + slope * (a - t[0]),
                                            v[0] + slope * (b - t[0]))
    return out
