"""The dict (TOML) form of a mesh excitation: schema and validation.

``excitation_from_dict(d, path)`` turns the ``excitation`` table of one mesh into a
:class:`~gearbox.excitation.functions.MeshExcitation`, collecting every problem (path, rule, value)
instead of stopping at the first. Units are SI (m, rad) except table angles (deg of gear i).

Schema (every key optional unless marked required; unknown keys are problems)::

    model = "constant" | "fourier" | "table" | "geometric"     # default "constant"

    # model = "fourier": each function a table {mean, terms}
    contact_length = {mean = <m, default nominal>, terms = [<term>, ...]}
    offset         = {mean = <m, default nominal>, terms = [...]}
    ste            = {mean = <m, default 0>,       terms = [...]}
    <term> = {amplitude = <m, >= 0, required>, phase = <rad, 0>, mesh_order = <int >= 0, 0>,
              shaft_order_i = <int, 0>, shaft_order_j = <int, 0>}  # not all three orders 0

    # model = "table": a file or inline arrays (not both)
    file = "<csv path, relative to base_dir>"
    columns = {angle = "<header>", contact_length = "<header>", offset = ..., ste = ...}
    angle = [<deg>, ...], contact_length = [<m>, ...], offset = [...], ste = [...]
    max_mesh_order = <int >= 1, 10>

    # model = "geometric"
    max_mesh_order = <int >= 1, 10>        mesh_phase = <rad, 0>
    static_deflection = <m >= 0, 0>        tip_relief = <m >= 0, 0>
    tip_relief_length = <base pitches > 0, min(eps_alpha - 1, eps_alpha/2)>
    profile_error = <m >= 0, 0>            profile_error_phase = <rad, 0>
    gear_i = {runout = <m >= 0, 0>, runout_phase = <rad, 0>, modulation_depth = <[0, 1), 0>,
              indexing = [{shaft_order = <int >= 1, 1>, amplitude = <m >= 0, required>,
                           phase = <rad, 0>}, ...]}
    gear_j = {...}
"""
from __future__ import annotations

import math
import os

import numpy as np

from ..core.errors import Problem, SpecError
from .types import (DEFAULT_MAX_MESH_ORDER, FUNCTION_NAMES, ExcitationTable, FourierFunction,
                         FourierTerm, GearErrors, GeometricExcitation, MeshExcitation)

_TOP = {"constant": {"model"},
        "fourier": {"model", *FUNCTION_NAMES},
        "table": {"model", "file", "columns", "angle", "max_mesh_order", *FUNCTION_NAMES},
        "geometric": {"model", "max_mesh_order", "mesh_phase", "static_deflection", "tip_relief",
                      "tip_relief_length", "profile_error", "profile_error_phase", "gear_i",
                      "gear_j"}}
_TERM = {"amplitude", "phase", "mesh_order", "shaft_order_i", "shaft_order_j"}
_GEAR = {"runout", "runout_phase", "indexing", "modulation_depth"}
_INDEX = {"shaft_order", "amplitude", "phase"}


class _Reader:
    """Typed look-ups that record a Problem and return a fallback instead of raising."""

    def __init__(self):
        self.problems = []

    def table(self, d, path):
        if not isinstance(d, dict):
            self.problems.append(Problem(path, "must be a table", d))
            return None
        return d

    def keys(self, d, allowed, path):
        for k in d:
            if k not in allowed:
                self.problems.append(Problem(f"{path}.{k}", "unknown key (allowed: "
                                             + ", ".join(sorted(allowed)) + ")", d[k]))

    def number(self, d, key, path, default, rule="", ok=lambda v: True):
        if key not in d:
            return default
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or not ok(v):
            self.problems.append(Problem(f"{path}.{key}", "must be a finite number" + rule, v))
            return default
        return float(v)

    def integer(self, d, key, path, default, minimum=None):
        if key not in d:
            return default
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, int) or (minimum is not None and v < minimum):
            rule = "must be an integer" + ("" if minimum is None else f" >= {minimum}")
            self.problems.append(Problem(f"{path}.{key}", rule, v))
            return default
        return v

    def required(self, d, key, path):
        if key not in d:
            self.problems.append(Problem(f"{path}.{key}", "is required", None))
            return False
        return True

    def items(self, d, key, path):
        v = d.get(key, [])
        if not isinstance(v, list):
            self.problems.append(Problem(f"{path}.{key}", "must be a list of tables", v))
            return []
        return v


def _fourier_function(r: _Reader, d, path) -> FourierFunction | None:
    if r.table(d, path) is None:
        return None
    r.keys(d, {"mean", "terms"}, path)
    mean = r.number(d, "mean", path, None, " [m]")
    terms = []
    for i, t in enumerate(r.items(d, "terms", path)):
        tp = f"{path}.terms[{i}]"
        if r.table(t, tp) is None:
            continue
        r.keys(t, _TERM, tp)
        r.required(t, "amplitude", tp)
        amp = r.number(t, "amplitude", tp, 0.0, " >= 0 [m]", lambda v: v >= 0)
        phase = r.number(t, "phase", tp, 0.0, " [rad]")
        n = r.integer(t, "mesh_order", tp, 0, minimum=0)
        m = r.integer(t, "shaft_order_i", tp, 0)
        mj = r.integer(t, "shaft_order_j", tp, 0)
        orders = [t.get(k, 0) for k in ("mesh_order", "shaft_order_i", "shaft_order_j")]
        if all(o == 0 for o in orders):
            r.problems.append(Problem(tp, "needs a non-zero mesh_order, shaft_order_i or "
                                      "shaft_order_j (put constants in mean)", orders))
        terms.append(FourierTerm(amp, phase, n, m, mj))
    return FourierFunction(mean, tuple(terms))


def _gear_errors(r: _Reader, d, path) -> GearErrors:
    if r.table(d, path) is None:
        return GearErrors()
    r.keys(d, _GEAR, path)
    indexing = []
    for i, t in enumerate(r.items(d, "indexing", path)):
        tp = f"{path}.indexing[{i}]"
        if r.table(t, tp) is None:
            continue
        r.keys(t, _INDEX, tp)
        r.required(t, "amplitude", tp)
        indexing.append((r.integer(t, "shaft_order", tp, 1, minimum=1),
                         r.number(t, "amplitude", tp, 0.0, " >= 0 [m]", lambda v: v >= 0),
                         r.number(t, "phase", tp, 0.0, " [rad]")))
    depth = r.number(d, "modulation_depth", path, 0.0, " in [0, 1)", lambda v: 0 <= v < 1)
    if depth and not indexing:
        r.problems.append(Problem(f"{path}.modulation_depth", "needs an indexing error to "
                                  "follow", depth))
    return GearErrors(r.number(d, "runout", path, 0.0, " >= 0 [m]", lambda v: v >= 0),
                      r.number(d, "runout_phase", path, 0.0, " [rad]"), tuple(indexing), depth)


def _geometric(r: _Reader, d, path) -> GeometricExcitation:
    nonneg = (" >= 0 [m]", lambda v: v >= 0)
    return GeometricExcitation(
        max_mesh_order=r.integer(d, "max_mesh_order", path, DEFAULT_MAX_MESH_ORDER, minimum=1),
        mesh_phase=r.number(d, "mesh_phase", path, 0.0, " [rad]"),
        static_deflection=r.number(d, "static_deflection", path, 0.0, *nonneg),
        tip_relief=r.number(d, "tip_relief", path, 0.0, *nonneg),
        tip_relief_length=r.number(d, "tip_relief_length", path, None, " > 0 [base pitches]",
                                   lambda v: v > 0),
        profile_error=r.number(d, "profile_error", path, 0.0, *nonneg),
        profile_error_phase=r.number(d, "profile_error_phase", path, 0.0, " [rad]"),
        gear_i=_gear_errors(r, d.get("gear_i", {}), f"{path}.gear_i"),
        gear_j=_gear_errors(r, d.get("gear_j", {}), f"{path}.gear_j"))


def _table(r: _Reader, d, path, base_dir) -> ExcitationTable | None:
    from .tables import table_array_problems
    inline = [k for k in ("angle", *FUNCTION_NAMES) if k in d]
    max_order = r.integer(d, "max_mesh_order", path, DEFAULT_MAX_MESH_ORDER, minimum=1)
    if "file" in d and inline:
        r.problems.append(Problem(f"{path}.file", "give either file or inline arrays ("
                                  + ", ".join(inline) + "), not both", d["file"]))
        return None
    if "columns" in d and "file" not in d:
        r.problems.append(Problem(f"{path}.columns", "only applies to file", d["columns"]))
    if "file" in d:
        f = d["file"]
        if not isinstance(f, str) or not f:
            r.problems.append(Problem(f"{path}.file", "must be a file name", f))
            return None
        mapping = d.get("columns")
        if mapping is not None:
            if r.table(mapping, f"{path}.columns") is None:
                return None
            before = len(r.problems)
            r.keys(mapping, {"angle", *FUNCTION_NAMES}, f"{path}.columns")
            for k, v in mapping.items():
                if not isinstance(v, str):
                    r.problems.append(Problem(f"{path}.columns.{k}", "must be a header name", v))
            if len(r.problems) > before:
                return None
        from .csv_tables import read_excitation_csv
        full = f if base_dir is None or os.path.isabs(f) else os.path.join(base_dir, f)
        try:
            data = read_excitation_csv(full, field_path=f"{path}.file", columns=mapping)
        except SpecError as exc:
            r.problems.extend(exc.problems)
            return None
    else:
        if "angle" not in d:
            r.problems.append(Problem(f"{path}.angle", "is required (or give file)", None))
            return None
        data = {k: d[k] for k in inline}
    angle = data.pop("angle", None)
    if angle is None:
        r.problems.append(Problem(f"{path}.file", "has no angle column", d.get("file")))
        return None
    found = table_array_problems(angle, data, path)
    r.problems.extend(found)
    if found:
        return None
    return ExcitationTable(np.asarray(angle, dtype=float),
                           tuple((k, np.asarray(v, dtype=float)) for k, v in data.items()),
                           max_order)


def excitation_from_dict(d: dict, path: str = "excitation", base_dir: str | None = None):
    """Parse and validate the ``excitation`` table of one mesh.

    Parameters
    ----------
    d : dict or None
        The table (see the module docstring for the schema); None or {} is the constant model.
    path : str
        Field path of the table, e.g. ``"meshes[0].excitation"``, prefixed to every problem.
    base_dir : str, optional
        Directory that a relative ``file`` is resolved against (the description's folder).

    Returns
    -------
    excitation : MeshExcitation or None
        None when there are problems.
    problems : list of Problem
        Every finding; checks that need the mesh kinematics (table span, Gamma > 0) are made by
        :func:`~gearbox.excitation.functions.validate_excitation`.
    """
    r = _Reader()
    if d is None:
        return MeshExcitation.constant(path), []
    if r.table(d, path) is None:
        return None, r.problems
    model = d.get("model", "constant")
    if model not in _TOP:
        r.problems.append(Problem(f"{path}.model", "must be one of " + ", ".join(_TOP), model))
        return None, r.problems
    r.keys(d, _TOP[model], path)
    exc = None
    if model == "constant":
        exc = MeshExcitation.constant(path)
    elif model == "fourier":
        parts = {n: _fourier_function(r, d[n], f"{path}.{n}") for n in FUNCTION_NAMES if n in d}
        exc = MeshExcitation.from_fourier(path=path, **parts)
    elif model == "geometric":
        exc = MeshExcitation("geometric", geometric=_geometric(r, d, path), path=path)
    else:
        table = _table(r, d, path, base_dir)
        if table is not None:
            exc = MeshExcitation("table", table=table, path=path)
    if model == "fourier":
        cl = dict(exc.fourier).get("contact_length")
        if cl is not None and cl.mean is not None and cl.mean <= 0:
            r.problems.append(Problem(f"{path}.contact_length.mean", "must be > 0 [m]", cl.mean))
    return (None if r.problems else exc), r.problems
