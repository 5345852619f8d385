"""Computed order tracking: order spectra of run-ups by resampling in the angle domain.

A run-up signal is not stationary in time, so a plain FFT smears every order over the speeds
the window spans (a 10 ms window holds 0.05 revolutions at 5 Hz). Resampled at equal steps of
shaft angle, an order is a fixed line: a window of R revolutions resolves orders to 1/R,
whatever the speed. The angle is the integral of the measured speed (trapezoidal rule); the
resampling is linear interpolation, so the sampling must resolve the highest order of interest
(orders above the time-domain Nyquist limit of a window are returned as NaN). Pure numpy.
"""
from __future__ import annotations

import numpy as np

__all__ = ["revolutions", "angle_resample", "order_spectrum", "order_map"]


def revolutions(t, speed_hz) -> np.ndarray:
    """Shaft angle [rev] at times ``t`` [s] from the speed [Hz] (trapezoidal integral, 0 at
    t[0])."""
    t, f = np.asarray(t, dtype=float), np.asarray(speed_hz, dtype=float)
    return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t))])


def _lanczos(x: np.ndarray, u: np.ndarray, a: int = 4) -> np.ndarray:
    """x (uniformly sampled) at fractional sample positions u by Lanczos-a interpolation: an
    amplitude loss below 0.5 % at 7.4 samples per cycle (tests/test_order_tracking.py), where
    linear interpolation loses about 5 %."""
    i0 = np.floor(u).astype(np.int64)
    out = np.zeros(u.shape)
    norm = np.zeros(u.shape)
    for k in range(-a + 1, a + 1):
        j = i0 + k
        d = u - j
        w = np.sinc(d) * np.sinc(d / a)
        ok = (j >= 0) & (j < x.size)
        out[ok] += w[ok] * x[j[ok]]
        norm[ok] += w[ok]
    return out / norm


def angle_resample(revs, x, samples_per_rev: int, t=None):
    """(angle grid [rev], x on it): equal angle steps of 1/samples_per_rev over the run.

    x is taken as uniformly sampled in time (``t`` only fixes that): the times of the grid
    angles come from the angle by linear interpolation (the angle is smooth), and x at those
    times by Lanczos interpolation of the time samples.
    """
    revs = np.asarray(revs, dtype=float)
    if np.any(np.diff(revs) <= 0):
        raise ValueError("the angle must increase strictly (speed > 0 throughout)")
    grid = np.arange(revs[0], revs[-1], 1.0 / int(samples_per_rev))
    u = np.interp(grid, revs, np.arange(revs.size, dtype=float))   # fractional sample index
    return grid, _lanczos(np.asarray(x, dtype=float), u)


def order_spectrum(x_angle, samples_per_rev: int):
    """(orders, single-sided peak amplitudes) of a signal sampled at equal angle steps (mean
    removed, Hann window, amplitude-corrected)."""
    n = len(x_angle)
    w = np.hanning(n)
    spec = np.fft.rfft((x_angle - np.mean(x_angle)) * w)
    return np.fft.rfftfreq(n, 1.0 / samples_per_rev), 2.0 * np.abs(spec) / w.sum()


def order_map(t, speed_hz, x, *, revs_per_window: float = 8.0, samples_per_rev: int = 256,
              overlap: float = 0.5, max_order: float | None = None):
    """Order map (waterfall) of a run-up by computed order tracking.

    Parameters
    ----------
    t : array (n,) [s];  speed_hz : array (n,) reference speed [Hz], > 0;  x : array (n,)
    revs_per_window : float
        Window length in revolutions: the order resolution is 1 / revs_per_window.
    samples_per_rev : int
        Angle-domain sampling; orders up to samples_per_rev / 2.
    overlap : float
        Fraction of a window shared with the next.
    max_order : float, optional
        Orders kept (default samples_per_rev / 2).

    Returns
    -------
    speeds : (n_w,) mean speed of each window [Hz]
    orders : (n_o,)
    amplitude : (n_w, n_o) peak amplitude [units of x]; NaN above the time-domain Nyquist
        frequency of the window (1 / (2 dt) at its highest speed).
    """
    t = np.asarray(t, dtype=float)
    f = np.asarray(speed_hz, dtype=float)
    revs = revolutions(t, f)
    grid, xa = angle_resample(revs, x, samples_per_rev)
    fa = np.interp(grid, revs, f)
    n = int(round(revs_per_window * samples_per_rev))
    hop = max(1, int(round(n * (1.0 - overlap))))
    orders = np.fft.rfftfreq(n, 1.0 / samples_per_rev)
    keep = orders <= (max_order if max_order is not None else samples_per_rev / 2)
    nyquist = 0.5 / np.min(np.diff(t))
    speeds, rows = [], []
    for a in range(0, len(xa) - n + 1, hop):
        _, amp = order_spectrum(xa[a:a + n], samples_per_rev)
        amp = amp.copy()
        amp[orders * fa[a:a + n].max() > nyquist] = np.nan
        speeds.append(fa[a:a + n].mean())
        rows.append(amp[keep])
    return np.array(speeds), orders[keep], np.array(rows).reshape(len(rows), int(keep.sum()))
