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

import os

import numpy as np

from ..core.errors import Problem, SpecError
from ..core.fields import FieldReader

MAX_AMPLITUDE = 1.0      # m: largest error, relief or STE amplitude (docs/excitation.md, "Limits")
MAX_LENGTH = 1000.0      # m: largest mean contact length or offset
from .types import (DEFAULT_MAX_MESH_ORDER, FUNCTION_NAMES, MAX_MESH_ORDER, MAX_SHAFT_ORDER,
                    MAX_TABLE_POINTS, ExcitationTable, FourierFunction, FourierTerm, GearErrors,
                    GeometricExcitation, MeshExcitation)

_TOP = {"constant": {"model"},
        "fourier": {"model", *FUNCTION_NAMES},
        "table": {"model", "file", "columns", "angle", "max_mesh_order", *FUNCTION_NAMES},
        "geometric": {"model", "max_mesh_order", "mesh_phase", "static_deflection", "tip_relief",
                      "tip_relief_length", "profile_error", "profile_error_phase", "gear_i",
                      "gear_j"}}
_TERM = {"amplitude", "phase", "mesh_order", "shaft_order_i", "shaft_order_j"}
_GEAR = {"runout", "runout_phase", "indexing", "modulation_depth"}
_INDEX = {"shaft_order", "amplitude", "phase"}


def _fourier_function(r: FieldReader, d, path) -> FourierFunction | None:
    if r.table(d, path, {"mean", "terms"}) is None:
        return None
    mean = r.number(d, "mean", path, default=None, lo=-MAX_LENGTH, hi=MAX_LENGTH, unit="m")
    terms = []
    for i, t in enumerate(r.array(d, "terms", path)):
        tp = f"{path}.terms[{i}]"
        if r.table(t, tp, _TERM) is None:
            continue
        amp = r.number(t, "amplitude", tp, non_negative=True, hi=MAX_AMPLITUDE, unit="m")
        phase = r.number(t, "phase", tp, default=0.0, unit="rad")
        n = r.integer(t, "mesh_order", tp, default=0, minimum=0, maximum=MAX_MESH_ORDER)
        m = r.integer(t, "shaft_order_i", tp, default=0, minimum=-MAX_SHAFT_ORDER,
                      maximum=MAX_SHAFT_ORDER)
        mj = r.integer(t, "shaft_order_j", tp, default=0, minimum=-MAX_SHAFT_ORDER,
                       maximum=MAX_SHAFT_ORDER)
        if None in (amp, phase, n, m, mj):
            continue
        if n == 0 and m == 0 and mj == 0:
            r.bad(tp, "needs a non-zero mesh_order, shaft_order_i or shaft_order_j (put "
                  "constants in mean)", [n, m, mj])
            continue
        terms.append(FourierTerm(amp, phase, n, m, mj))
    return FourierFunction(mean, tuple(terms))


def _gear_errors(r: FieldReader, d, path) -> GearErrors:
    if r.table(d, path, _GEAR) is None:
        return GearErrors()
    indexing = []
    for i, t in enumerate(r.array(d, "indexing", path)):
        tp = f"{path}.indexing[{i}]"
        if r.table(t, tp, _INDEX) is None:
            continue
        item = (r.integer(t, "shaft_order", tp, default=1, minimum=1, maximum=MAX_SHAFT_ORDER),
                r.number(t, "amplitude", tp, non_negative=True, hi=MAX_AMPLITUDE, unit="m"),
                r.number(t, "phase", tp, default=0.0, unit="rad"))
        # a bad item is reported and kept with its fallbacks (so that modulation_depth, which
        # needs an indexing error, is not reported on its account as well)
        indexing.append(tuple(v if v is not None else f for v, f in zip(item, (1, 0.0, 0.0))))
    depth = r.number(d, "modulation_depth", path, default=0.0, non_negative=True, below=1.0)
    if depth and not indexing:
        r.bad(f"{path}.modulation_depth", "needs an indexing error to follow", depth)
    runout = r.number(d, "runout", path, default=0.0, non_negative=True, hi=MAX_AMPLITUDE,
                      unit="m")
    phase = r.number(d, "runout_phase", path, default=0.0, unit="rad")
    return GearErrors(runout or 0.0, phase or 0.0, tuple(indexing), depth or 0.0)


def _geometric(r: FieldReader, d, path) -> GeometricExcitation:
    def length(key):
        v = r.number(d, key, path, default=0.0, non_negative=True, hi=MAX_AMPLITUDE, unit="m")
        return 0.0 if v is None else v

    def angle(key):
        v = r.number(d, key, path, default=0.0, unit="rad")
        return 0.0 if v is None else v

    return GeometricExcitation(
        max_mesh_order=_max_order(r, d, path),
        mesh_phase=angle("mesh_phase"),
        static_deflection=length("static_deflection"),
        tip_relief=length("tip_relief"),
        tip_relief_length=r.number(d, "tip_relief_length", path, default=None, positive=True,
                                   hi=100.0, unit="base pitches"),
        profile_error=length("profile_error"),
        profile_error_phase=angle("profile_error_phase"),
        gear_i=_gear_errors(r, d.get("gear_i", {}), f"{path}.gear_i"),
        gear_j=_gear_errors(r, d.get("gear_j", {}), f"{path}.gear_j"))


def _max_order(r: FieldReader, d, path) -> int:
    v = r.integer(d, "max_mesh_order", path, default=DEFAULT_MAX_MESH_ORDER, minimum=1,
                  maximum=MAX_MESH_ORDER)
    return DEFAULT_MAX_MESH_ORDER if v is None else v


def _table(r: FieldReader, d, path, base_dir) -> ExcitationTable | None:
    from .tables import table_array_problems
    inline = [k for k in ("angle", *FUNCTION_NAMES) if k in d]
    max_order = _max_order(r, d, path)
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
        if "\x00" in f:
            r.problems.append(Problem(f"{path}.file", "must be a file name (no NUL character)", f))
            return None
        mapping = d.get("columns")
        if mapping is not None:
            before = len(r.problems)
            if r.table(mapping, f"{path}.columns", {"angle", *FUNCTION_NAMES}) is None:
                return None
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
        for k, v in data.items():
            if isinstance(v, list) and len(v) > MAX_TABLE_POINTS:
                r.problems.append(Problem(f"{path}.{k}", f"must have at most {MAX_TABLE_POINTS} "
                                          "points", len(v)))
                return None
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


def excitation_from_dict(d: dict, path: str = "excitation", base_dir: str | None = None,
                         reader: FieldReader | None = None):
    """Parse and validate the ``excitation`` table of one mesh.

    Parameters
    ----------
    d : dict or None
        The table (see the module docstring for the schema); None or {} is the constant model.
    path : str
        Field path of the table, e.g. ``"meshes[0].excitation"``, prefixed to every problem.
    base_dir : str, optional
        Directory that a relative ``file`` is resolved against (the description's folder).
    reader : FieldReader, optional
        The reader of the enclosing description, whose problems these join.

    Returns
    -------
    excitation : MeshExcitation or None
        None when there are problems.
    problems : list of Problem
        Every finding; checks that need the mesh kinematics (table span, Gamma > 0) are made by
        :func:`~gearbox.excitation.functions.validate_excitation`.
    """
    r = FieldReader()
    if d is None:
        return MeshExcitation.constant(path), []
    if r.table(d, path) is None:
        return _done(None, r, reader)
    model = d.get("model", "constant")
    if not isinstance(model, str) or model not in _TOP:
        r.bad(f"{path}.model", "must be one of " + ", ".join(_TOP), model)
        return _done(None, r, reader)
    r.table(d, path, _TOP[model])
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
    return _done(None if r.problems else exc, r, reader)


def _done(exc, r: FieldReader, reader: FieldReader | None):
    if reader is not None:
        reader.problems.extend(r.problems)
    return exc, r.problems
