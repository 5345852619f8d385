"""Mesh functions tabulated against the angle of gear i: validation and periodic resampling.

A contact-mechanics program exports contact length, offset and STE against the roll angle of
one gear over one mesh cycle (360/Z_i deg) or over whole revolutions of that gear (when pitch
errors make every tooth different). Such a table is periodic; it is made a Fourier series by
linear interpolation onto a uniform grid over one period and an FFT (no interpolation at all when
the table is already uniform, so a table of sampled cosines gives their coefficients exactly).

Closed and open tables are both accepted: a closed table repeats the first angle one period
later (its last row is dropped), an open one stops one step short. Pure numerics: the CSV reader
is :mod:`gearbox.excitation.csv_tables`.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.errors import Problem, SpecError
from ..core.fourier import FourierSeries
from .types import (DEFAULT_MAX_MESH_ORDER, FUNCTION_NAMES, MIN_TABLE_POINTS, ExcitationTable,
                    MeshExcitation, MeshFunctions)


def table_array_problems(angle_deg, columns: dict, path: str) -> list:
    """Everything checkable without the kinematics: shape, count, finiteness, monotonicity."""
    problems = []
    a = np.asarray(angle_deg, dtype=float) if _numeric(angle_deg) else None
    if a is None or a.ndim != 1:
        return [Problem(f"{path}.angle", "must be a 1-D list of numbers [deg]",
                        _short(angle_deg))]
    if a.size < MIN_TABLE_POINTS:
        problems.append(Problem(f"{path}.angle", f"needs at least {MIN_TABLE_POINTS} points",
                                int(a.size)))
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        problems.append(Problem(f"{path}.angle[{bad[0]}]", "must be finite (no NaN/inf) [deg]",
                                float(a[bad[0]])))
    else:
        step = np.diff(a)
        down = np.flatnonzero(step <= 0)
        if down.size:
            i = int(down[0]) + 1
            problems.append(Problem(f"{path}.angle[{i}]", "must increase strictly (previous is "
                                    f"{a[i - 1]!r})", float(a[i])))
    if not columns:
        problems.append(Problem(path, "needs at least one of " + ", ".join(FUNCTION_NAMES), None))
    for name, values in columns.items():
        v = np.asarray(values, dtype=float) if _numeric(values) else None
        if v is None or v.ndim != 1:
            problems.append(Problem(f"{path}.{name}", "must be a 1-D list of numbers [m]",
                                    _short(values)))
            continue
        if v.size != a.size:
            problems.append(Problem(f"{path}.{name}", f"must have as many points as angle "
                                    f"({a.size})", int(v.size)))
            continue
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            problems.append(Problem(f"{path}.{name}[{bad[0]}]", "must be finite (no NaN/inf) [m]",
                                    float(v[bad[0]])))
        elif name == "contact_length" and np.any(v < 0):
            i = int(np.flatnonzero(v < 0)[0])
            problems.append(Problem(f"{path}.{name}[{i}]", "must be >= 0 [m]", float(v[i])))
    return problems


def _numeric(x) -> bool:
    try:
        arr = np.asarray(x)
    except (ValueError, TypeError):
        return False
    return arr.dtype.kind in "iuf" and arr.dtype != bool


def _short(x):
    r = repr(x)
    return r if len(r) <= 60 else r[:57] + "..."


def table_excitation(angle_deg, contact_length=None, offset=None, ste=None,
                     max_mesh_order: int = DEFAULT_MAX_MESH_ORDER,
                     path: str = "excitation") -> MeshExcitation:
    """A table excitation from arrays (same validation as the dict/CSV form).

    Parameters
    ----------
    angle_deg : array_like, shape (n,)
        Angle of gear i [deg], strictly increasing, spanning one mesh cycle or whole revolutions.
    contact_length, offset, ste : array_like, shape (n,), optional
        [m]; missing ones take the defaults (nominal Gamma, h; e = 0).
    max_mesh_order : int
        Harmonics kept up to this mesh order.

    Raises
    ------
    SpecError
        Listing every problem with path, rule and value.
    """
    columns = {k: v for k, v in zip(FUNCTION_NAMES, (contact_length, offset, ste))
               if v is not None}
    problems = table_array_problems(angle_deg, columns, path)
    if isinstance(max_mesh_order, bool) or not isinstance(max_mesh_order, (int, np.integer)) \
            or max_mesh_order < 1:
        problems.append(Problem(f"{path}.max_mesh_order", "must be an integer >= 1",
                                max_mesh_order))
    if problems:
        raise SpecError(problems)
    table = ExcitationTable(np.asarray(angle_deg, dtype=float).copy(),
                            tuple((k, np.asarray(v, dtype=float).copy())
                                  for k, v in columns.items()), int(max_mesh_order))
    return MeshExcitation("table", table=table, path=path)


def _period(table: ExcitationTable, kin):
    """(period [deg], base-order step of table harmonic 1, harmonics kept, closed) or Problem."""
    a = table.angle_deg
    span = float(a[-1] - a[0])
    d = span / (a.size - 1)
    mesh_cycle = 360.0 / kin.teeth_i
    candidates = [(mesh_cycle, 0)]
    for revs in {round(span / 360.0), round((span + d) / 360.0)}:
        if revs >= 1:
            candidates.append((360.0 * revs, int(revs)))
    for period, revs in candidates:
        # rounding in exported angles is allowed, but less than half a step so that closed and
        # open tables stay distinguishable
        tol = min(max(0.1 * d, 1e-4 * period), 0.4 * d)
        for closed, extent in ((True, span), (False, span + d)):
            if abs(extent - period) <= tol:
                if revs == 0:
                    return period, kin.mesh_order, table.max_mesh_order, closed
                if kin.shaft_order_i % revs:
                    return Problem("angle", f"a table of {revs} revolutions of gear i must divide "
                                   f"the common period of {kin.shaft_order_i} revolutions of "
                                   "gear i", span)
                return (period, kin.shaft_order_i // revs,
                        table.max_mesh_order * kin.teeth_i * revs, closed)
    return Problem("angle", f"span must be one mesh cycle ({mesh_cycle:.6g} deg for "
                   f"{kin.teeth_i} teeth) or a whole number of revolutions of gear i (n x 360 deg), "
                   "either closed (last = first + period) or open (one step short)", span)


def table_problems(table: ExcitationTable, kin, path: str) -> list:
    """Problems of a table against the kinematics (span against mesh cycle / revolutions).

    The array checks are repeated so that a table built directly is as safe as one from
    :func:`table_excitation` or a file.
    """
    problems = table_array_problems(table.angle_deg, dict(table.columns), path)
    if problems:
        return problems
    got = _period(table, kin)
    if isinstance(got, Problem):
        return [Problem(f"{path}.{got.path}", got.rule, got.value)]
    return []


def _resampled_series(a, v, period, step, keep, closed, period_revs) -> FourierSeries:
    if closed:
        a, v = a[:-1], v[:-1]
    n = a.size
    d = period / n
    if np.max(np.abs(np.diff(a) - d)) <= 1e-9 * period:
        grid_values = v  # already uniform: exact
    else:
        n = max(4 * n, 2 * keep + 2)
        grid = a[0] + period * np.arange(n) / n
        grid_values = np.interp(grid, a, v, period=period)
    c = np.fft.rfft(grid_values) / n
    top = min(keep, (n - 1) // 2)  # no Nyquist bin: it has no defined phase
    k = np.arange(top + 1)
    # the grid starts at a[0], not at angle 0 of gear i: shift the phase back
    c = c[: top + 1] * np.exp(-2j * math.pi * k * a[0] / period)
    return FourierSeries(k * step, c, period_revs)


def table_functions(table: ExcitationTable, kin) -> MeshFunctions:
    """Mesh functions of a validated table (call :func:`table_problems` first)."""
    period, step, keep, closed = _period(table, kin)
    N = kin.period_revs
    out = {"contact_length": FourierSeries.constant(kin.nominal_contact_length, N),
           "offset": FourierSeries.constant(kin.nominal_offset, N),
           "ste": FourierSeries.zero(N)}
    for name, values in table.columns:
        out[name] = _resampled_series(table.angle_deg, values, period, step, keep, closed, N)
    return MeshFunctions(**out)
