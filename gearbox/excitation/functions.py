"""Mesh functions of a mesh excitation: Gamma(theta), h(theta), e(theta) as Fourier series.

:func:`mesh_functions` turns a :class:`~gearbox.excitation.types.MeshExcitation` (any ``model``)
into the :class:`~gearbox.excitation.types.MeshFunctions` of one mesh over the train's common
period (paper eqs. 11, 15, 38; the bookkeeping is described in :mod:`gearbox.excitation.types`).
Pure numerics: it reads no files.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.errors import Problem, SpecError
from ..core.fourier import FourierSeries
from .patterns import (contact_length_cycle_coefficients, cycle_series, default_relief_length,
                       loaded_ste_cycle_coefficients)
from .tables import table_functions, table_problems
from .types import (FUNCTION_NAMES, GearErrors, GeometricExcitation, MeshExcitation, MeshFunctions,
                    MeshKinematics)


def _fold(k: int, amplitude: float, phase: float):
    """cos(-|k| x + phase) = cos(|k| x - phase): fold negative orders (cos is even)."""
    return (k, amplitude, phase) if k >= 0 else (-k, amplitude, -phase)


def terms_series(terms, kin: MeshKinematics, mean: float = 0.0) -> FourierSeries:
    """Series of mean + sum of :class:`FourierTerm` (eq. 38 bookkeeping, folding k < 0)."""
    folded = [_fold(kin.base_order(t.mesh_order, t.shaft_order_i, t.shaft_order_j),
                    float(t.amplitude), float(t.phase)) for t in terms]
    return FourierSeries.from_cosines(folded, kin.period_revs, mean=mean)


def gear_shaft_terms(errors: GearErrors, gear: str, kin: MeshKinematics) -> FourierSeries:
    """STE of runout and cumulative pitch deviation of one gear [m] (no modulation)."""
    S = kin.shaft_order_i if gear == "i" else kin.shaft_order_j
    cosines = []
    if errors.runout:
        cosines.append((S, errors.runout * math.sin(kin.pressure_angle), errors.runout_phase))
    for m, a, phi in errors.indexing:
        cosines.append((int(m) * S, a * math.cos(kin.pressure_angle), phi))
    return FourierSeries.from_cosines(cosines, kin.period_revs)


def modulation_series(errors: GearErrors, gear: str, kin: MeshKinematics) -> FourierSeries:
    """mu * F_p(theta_g) / sum|a_m| (dimensionless, zero mean)."""
    S = kin.shaft_order_i if gear == "i" else kin.shaft_order_j
    total = sum(abs(a) for _, a, _ in errors.indexing)
    if errors.modulation_depth == 0 or total == 0:
        return FourierSeries.zero(kin.period_revs)
    mu = errors.modulation_depth / total
    return FourierSeries.from_cosines([(int(m) * S, mu * a, phi) for m, a, phi in errors.indexing],
                                      kin.period_revs)


def modulated(series: FourierSeries, modulation: FourierSeries) -> FourierSeries:
    """mean + (series - mean) * (1 + modulation): amplitude modulation of the fluctuation."""
    mean = series.mean
    fluct = series - mean
    return mean + fluct + fluct * modulation


def geometric_functions(geo: GeometricExcitation, kin: MeshKinematics) -> MeshFunctions:
    """Mesh functions of the built-in model (see :class:`GeometricExcitation`)."""
    n, N, M = geo.max_mesh_order, kin.period_revs, kin.mesh_order
    relief_length = (default_relief_length(kin.contact_ratio) if geo.tip_relief_length is None
                     else geo.tip_relief_length)
    gamma = cycle_series(contact_length_cycle_coefficients(kin, n), M, N, geo.mesh_phase)
    ste = cycle_series(loaded_ste_cycle_coefficients(kin, n, geo.static_deflection,
                                                     geo.tip_relief, relief_length),
                       M, N, geo.mesh_phase)
    if geo.profile_error:
        ste = ste + FourierSeries.from_cosines(
            [(M, geo.profile_error, geo.profile_error_phase + geo.mesh_phase)], N)
    mod = modulation_series(geo.gear_i, "i", kin) + modulation_series(geo.gear_j, "j", kin)
    gamma, ste = modulated(gamma, mod), modulated(ste, mod)
    ste = ste + gear_shaft_terms(geo.gear_i, "i", kin) + gear_shaft_terms(geo.gear_j, "j", kin)
    return MeshFunctions(gamma.pruned(), FourierSeries.constant(kin.nominal_offset, N),
                         ste.pruned())


def sampled(series: FourierSeries, n_samples: int | None = None) -> np.ndarray:
    """Values at n uniformly spaced angles over the common period (inverse FFT)."""
    kmax = int(series.orders.max()) if series.orders.size else 0
    n = max(n_samples or 0, 4 * kmax + 16)
    spec = np.zeros(n // 2 + 1, dtype=complex)
    spec[series.orders] = series.coefficients
    return np.fft.irfft(spec * n, n)


def _evaluate(exc: MeshExcitation, kin: MeshKinematics):
    p, N = exc.path, kin.period_revs
    if exc.model == "constant":
        return MeshFunctions(FourierSeries.constant(kin.nominal_contact_length, N),
                             FourierSeries.constant(kin.nominal_offset, N),
                             FourierSeries.zero(N)), []
    if exc.model == "series":
        if exc.series.period_revs != N:
            return None, [Problem(f"{p}.series", f"period must be {N} revs", exc.series.period_revs)]
        return exc.series, []
    if exc.model == "fourier":
        parts, defaults = dict(exc.fourier), {"contact_length": kin.nominal_contact_length,
                                              "offset": kin.nominal_offset, "ste": 0.0}
        out = {}
        for name in FUNCTION_NAMES:
            f = parts.get(name)
            mean = defaults[name] if f is None or f.mean is None else float(f.mean)
            out[name] = terms_series(() if f is None else f.terms, kin, mean)
        return MeshFunctions(**out), []
    if exc.model == "table":
        problems = table_problems(exc.table, kin, p)
        if problems:
            return None, problems
        return table_functions(exc.table, kin), []
    geo, problems = exc.geometric, []
    if geo.tip_relief_length is not None and not (
            0 < geo.tip_relief_length <= kin.contact_ratio / 2):
        problems.append(Problem(f"{p}.tip_relief_length",
                                f"must be in (0, contact_ratio/2 = {kin.contact_ratio / 2:g}] "
                                "base pitches", geo.tip_relief_length))
    if geo.tip_relief and geo.tip_relief_length is None and kin.contact_ratio <= 1.0:
        problems.append(Problem(f"{p}.tip_relief", "needs contact_ratio > 1 (no double-pair "
                                "zone) or an explicit tip_relief_length", geo.tip_relief))
    if problems:
        return None, problems
    return geometric_functions(geo, kin), []


def validate_excitation(exc: MeshExcitation, kin: MeshKinematics) -> list:
    """Problems that need the kinematics (table span, relief length, Gamma > 0, period).

    Returns
    -------
    list of Problem
        Empty when :func:`mesh_functions` will succeed.
    """
    functions, problems = _evaluate(exc, kin)
    if functions is not None:
        lowest = float(sampled(functions.contact_length).min())
        if lowest <= 0.0:
            problems.append(Problem(f"{exc.path}.contact_length",
                                    "must stay > 0 over the period [m]; minimum is", lowest))
    return problems


def mesh_functions(exc: MeshExcitation, kin: MeshKinematics) -> MeshFunctions:
    """Contact length, offset and STE of one mesh as Fourier series over the common period.

    Parameters
    ----------
    exc : MeshExcitation
    kin : MeshKinematics

    Returns
    -------
    MeshFunctions
        All three with ``period_revs = kin.period_revs``.

    Raises
    ------
    SpecError
        Listing every problem found by :func:`validate_excitation`.
    """
    problems = validate_excitation(exc, kin)
    if problems:
        raise SpecError(problems)
    return _evaluate(exc, kin)[0]
