"""Read a mesh-excitation table (CSV) as a contact-mechanics program exports it.

Format: optional comment lines starting with ``#``, one header row, then numbers. The delimiter
is a comma, semicolon or tab (whichever the header uses), else whitespace. Column names are
matched case-insensitively after removing a trailing unit in brackets or parentheses::

    angle [deg], contact_length [mm], offset [mm], ste [um]

Canonical columns: ``angle`` (of gear i; deg or rad, default deg), ``contact_length``,
``offset``, ``ste`` (m, mm, um/µm/micron, default m). Values are returned in deg and m. A
``columns`` mapping (canonical name -> header) reads foreign headers and ignores other columns;
without one, an unknown column is a problem (a misspelt header must not be dropped silently).

Only reads and converts; the checks on the values (monotonic, finite, span) are in
:mod:`gearbox.excitation.tables`.
"""
from __future__ import annotations

import re

import numpy as np

from ..core.errors import Problem, SpecError

CANONICAL = ("angle", "contact_length", "offset", "ste")
_ANGLE_UNITS = {"deg": 1.0, "degree": 1.0, "degrees": 1.0, "°": 1.0, "rad": 180.0 / np.pi}
_LENGTH_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "μm": 1e-6, "micron": 1e-6,
                 "microns": 1e-6}
_WHITESPACE_HEADER = re.compile(r"[^\s\[(]+(?:\s*[\[(][^\])]*[\])])?")
_UNIT = re.compile(r"^(.*?)\s*[\[(]\s*([^\])]*)\s*[\])]\s*$")


def _split_header(name: str):
    m = _UNIT.match(name.strip())
    if m:
        return m.group(1).strip(), m.group(2).strip()
    return name.strip(), ""


def _delimiter(header: str):
    for d in (",", ";", "\t"):
        if d in header:
            return d
    return None


def read_excitation_csv(file, field_path: str = "excitation.file", columns: dict | None = None):
    """Read an excitation table.

    Parameters
    ----------
    file : str or path-like
    field_path : str
        Prefix of every problem's path.
    columns : dict, optional
        Canonical name -> header name (without the unit).

    Returns
    -------
    dict of str -> ndarray, shape (n,)
        ``angle`` [deg] and the value columns present [m].

    Raises
    ------
    SpecError
        Unreadable file, unknown/duplicate/missing columns, unknown units, non-numeric cells.
    """
    try:
        with open(file, encoding="utf-8-sig") as fh:
            lines = fh.read().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError([Problem(field_path, f"cannot read CSV ({exc.__class__.__name__}: "
                                 f"{exc})", str(file))]) from None
    rows = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise SpecError([Problem(field_path, "CSV has no header row", str(file))])
    sep = _delimiter(rows[0][1])

    def split(line):
        return [c.strip() for c in (line.split(sep) if sep else line.split())]

    if sep:
        header = split(rows[0][1])
    else:  # whitespace-separated: keep "name [unit]" together
        header = [h.strip() for h in _WHITESPACE_HEADER.findall(rows[0][1])]
    problems, wanted, seen_angle = [], {}, False
    inverse = None if columns is None else {v.strip().lower(): k for k, v in columns.items()}
    for col, raw in enumerate(header):
        name, unit = _split_header(raw)
        key = name.lower() if inverse is None else inverse.get(name.lower())
        if key is None:
            continue  # mapped reading ignores other columns
        if key not in CANONICAL:
            problems.append(Problem(f"{field_path}: column {raw!r}", "unknown column (known: "
                                    + ", ".join(CANONICAL) + ", or give columns = {...})", raw))
            continue
        seen_angle = seen_angle or key == "angle"
        if key in wanted:
            problems.append(Problem(f"{field_path}: column {raw!r}", "duplicate column", raw))
            continue
        units = _ANGLE_UNITS if key == "angle" else _LENGTH_UNITS
        u = unit.lower() if unit else ("deg" if key == "angle" else "m")
        if u not in units:
            problems.append(Problem(f"{field_path}: column {raw!r}", "unknown unit (known: "
                                    + ", ".join(units) + ")", unit))
            continue
        wanted[key] = (col, units[u])
    if not seen_angle:
        problems.append(Problem(f"{field_path}: header", "needs an angle column", header))
    if problems:
        raise SpecError(problems)
    data = {k: [] for k in wanted}
    for line_no, line in rows[1:]:
        cells = split(line)
        if len(cells) != len(header):
            problems.append(Problem(f"{field_path}: line {line_no}", f"must have {len(header)} "
                                    "cells like the header", len(cells)))
            continue
        for key, (col, _) in wanted.items():
            try:
                data[key].append(float(cells[col]))
            except ValueError:
                problems.append(Problem(f"{field_path}: line {line_no}, column {header[col]!r}",
                                        "must be a number", cells[col]))
                data[key].append(np.nan)
        if len(problems) > 20:
            break  # enough to show the pattern
    if problems:
        raise SpecError(problems)
    return {k: np.asarray(v, dtype=float) * wanted[k][1] for k, v in data.items()}
