"""Dotted paths into a parsed transmission description (the TOML dict).

A path names one number of the description the way a user reads the file:
``gears.pinion.helix_angle_deg``, ``meshes.mesh.excitation.ste.terms[0].amplitude``,
``shafts.input.bearings[1].stiffness[2]``. Each segment is a table key; an array of tables
(``gears``, ``shafts``, ``meshes``, ...) is indexed either by the ``name`` of its element or by
``[i]``; plain arrays only by ``[i]``. Paths are resolved against the parsed dict before any
sample is run, so a misspelt path is reported with the segment that does not exist.
"""
from __future__ import annotations

import copy
import re

from ..core.errors import Problem

_SEGMENT = re.compile(r"([A-Za-z_][A-Za-z0-9_\-]*)((?:\[\d+\])*)$")


def parse(path: str) -> list:
    """Split ``a.b[0].c`` into ``["a", "b", 0, "c"]``; raises ValueError with the bad segment."""
    if not isinstance(path, str) or not path:
        raise ValueError("must be a non-empty dotted path such as gears.pinion.helix_angle_deg")
    out: list = []
    for seg in path.split("."):
        m = _SEGMENT.match(seg)
        if not m:
            raise ValueError(f"segment {seg!r} is not a name with optional [index] suffixes")
        out.append(m.group(1))
        out.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return out


def _step(node, key, done: str):
    """The child of ``node`` at ``key`` (a name or an index) and its printable path."""
    if isinstance(key, int):
        if not isinstance(node, list):
            raise KeyError(f"{done or '<root>'} is not an array, so [{key}] does not apply")
        if key >= len(node):
            raise KeyError(f"{done}[{key}] is out of range ({len(node)} elements)")
        return key, f"{done}[{key}]"
    if isinstance(node, list):
        names = [e.get("name") for e in node if isinstance(e, dict)]
        if key in names:
            return names.index(key), f"{done}.{key}"
        raise KeyError(f"{done} has no element named {key!r} (names: "
                       + ", ".join(str(n) for n in names if n is not None) + ")")
    if not isinstance(node, dict):
        raise KeyError(f"{done} is a value, not a table, so .{key} does not apply")
    if key not in node:
        known = ", ".join(sorted(node)) or "none"
        raise KeyError(f"{done + '.' if done else ''}{key} is not in the description "
                       f"(keys here: {known})")
    return key, f"{done}.{key}" if done else key


def get(data: dict, keys: list):
    """The value at a parsed path (KeyError with a readable message if it does not exist)."""
    node, done = data, ""
    for key in keys:
        k, done = _step(node, key, done)
        node = node[k]
    return node


def with_values(data: dict, assignments: dict) -> dict:
    """A deep copy of ``data`` with each ``{parsed path tuple: value}`` set (paths must exist)."""
    out = copy.deepcopy(data)
    for keys, value in assignments.items():
        node, done = out, ""
        for key in keys[:-1]:
            k, done = _step(node, key, done)
            node = node[k]
        k, _ = _step(node, keys[-1], done)
        node[k] = value
    return out


def check(data: dict, path: str, where: str) -> tuple[list | None, list]:
    """(parsed keys or None, problems) of a study path against the base description: it must
    parse, exist and hold a number (the value that will vary)."""
    try:
        keys = parse(path)
    except ValueError as err:
        return None, [Problem(where, str(err), path)]
    try:
        value = get(data, keys)
    except KeyError as err:
        return None, [Problem(where, f"does not resolve: {err.args[0]}", path)]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None, [Problem(where, "must name a number of the description (found "
                              f"{type(value).__name__})", path)]
    return keys, []
