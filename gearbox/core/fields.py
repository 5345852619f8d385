"""Typed fields out of plain dicts (parsed TOML), recording a Problem for every bad one.

One reader serves the whole description (gears, shafts, meshes and each mesh's excitation
table), so every field reports the same rules in the same words, with its full path
(``meshes[0].excitation.ste.terms[2].mesh_order``), the rule and the value, and every problem
of a description is collected before one :class:`~gearbox.core.errors.SpecError` is raised.
"""
from __future__ import annotations

import math
import numbers

from .errors import Problem

REQUIRED = ...          # default meaning "the field must be given"


def is_finite_number(x) -> bool:
    """True for a finite real number (int, float or a numpy scalar), False for bool, NaN, inf,
    strings and everything else: the one finiteness rule of the package."""
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        return False
    try:
        return math.isfinite(float(x))
    except (OverflowError, ValueError, TypeError):   # an int beyond float range
        return False


def _unit(unit: str) -> str:
    return f" [{unit}]" if unit else ""


class FieldReader:
    """Reads fields of nested dicts; each bad field becomes a Problem in ``problems``.

    The getters return the value (converted), the default, or None after a problem, so that
    parsing goes on and finds every problem of a description.
    """

    def __init__(self, problems: list | None = None):
        self.problems = [] if problems is None else problems

    def bad(self, path: str, rule: str, value=None) -> None:
        self.problems.append(Problem(path, rule, value))

    # structure -------------------------------------------------------------------------------
    def table(self, d, path: str, allowed=None):
        """``d`` if it is a table (dict), else None; unknown keys are problems."""
        if not isinstance(d, dict):
            self.bad(path, "must be a table", d)
            return None
        if allowed is not None:
            for key in d:
                if key not in allowed:
                    self.bad(f"{path}.{key}", "unknown field (allowed: "
                             + ", ".join(sorted(allowed)) + ")", d[key])
        return d

    def array(self, d, key: str, path: str) -> list:
        """A list (of tables) or [] after a problem; missing is []."""
        v = d.get(key, [])
        if not isinstance(v, list):
            self.bad(f"{path}.{key}" if path else key, "must be an array of tables", v)
            return []
        return v

    def required(self, d, key: str, path: str) -> bool:
        if key not in d:
            self.bad(f"{path}.{key}" if path else key, "is required", None)
            return False
        return True

    def _absent(self, d, key, path, default):
        """(True, value) when ``key`` is absent: its default, or None after 'is required'."""
        if key in d:
            return False, None
        if default is REQUIRED:
            self.required(d, key, path)
            return True, None
        return True, default

    # scalars ---------------------------------------------------------------------------------
    def number(self, d, key: str, path: str, *, default=REQUIRED, positive=False,
               non_negative=False, lo=None, hi=None, below=None, unit: str = ""):
        """A finite float obeying the bounds; ``below`` is an exclusive upper bound."""
        absent, v = self._absent(d, key, path, default)
        if absent:
            return v
        p, v = f"{path}.{key}" if path else key, d[key]
        u = _unit(unit)
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            self.bad(p, "must be a number" + u, v)
            return None
        if not is_finite_number(v):
            self.bad(p, "must be finite" + u, v)
            return None
        v = float(v)
        if positive and v <= 0:
            self.bad(p, "must be > 0" + u, v)
            return None
        if non_negative and v < 0:
            self.bad(p, "must be >= 0" + u, v)
            return None
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            self.bad(p, f"must lie in [{lo}, {hi}]" + u, v)
            return None
        if below is not None and v >= below:
            self.bad(p, f"must be < {below}" + u, v)
            return None
        return v

    def integer(self, d, key: str, path: str, *, default=REQUIRED, minimum=None, maximum=None):
        """An int (not bool, not float) within [minimum, maximum]."""
        absent, v = self._absent(d, key, path, default)
        if absent:
            return v
        p, v = f"{path}.{key}" if path else key, d[key]
        if isinstance(v, bool) or not isinstance(v, numbers.Integral):
            self.bad(p, "must be an integer", v)
            return None
        v = int(v)
        if minimum is not None and v < minimum:
            self.bad(p, f"must be an integer >= {minimum}", v)
            return None
        if maximum is not None and v > maximum:
            self.bad(p, f"must be an integer <= {maximum}", v)
            return None
        return v

    def string(self, d, key: str, path: str, *, default=REQUIRED, choices=None,
               max_length: int | None = None):
        """A non-empty string, one of ``choices`` when given, without control characters."""
        absent, v = self._absent(d, key, path, default)
        if absent:
            return v
        p, v = f"{path}.{key}" if path else key, d[key]
        if not isinstance(v, str) or not v:
            self.bad(p, "must be a non-empty string", v)
            return None
        if choices and v not in choices:
            self.bad(p, "must be one of " + ", ".join(choices), v)
            return None
        if max_length is not None and len(v) > max_length:
            self.bad(p, f"must be at most {max_length} characters", v[:40] + "...")
            return None
        if any(ord(c) < 32 or ord(c) == 127 for c in v):
            self.bad(p, "must not contain control characters", v)
            return None
        return v

    def boolean(self, d, key: str, path: str, *, default=REQUIRED):
        absent, v = self._absent(d, key, path, default)
        if absent:
            return v
        v = d[key]
        if not isinstance(v, bool):
            self.bad(f"{path}.{key}" if path else key, "must be true or false", v)
            return None
        return v
