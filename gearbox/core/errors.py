"""Exception hierarchy of the package.

Every user mistake raises a subclass of :class:`GearboxError`, so that the CLI, the FMU adapter
and scripts can tell user errors (print and exit, return an FMI error) from bugs (traceback).
"""
from __future__ import annotations


class GearboxError(Exception):
    """Base class of every error the package raises on purpose."""


class Problem(tuple):
    """One validation finding: (path, rule, value)."""

    __slots__ = ()

    def __new__(cls, path: str, rule: str, value=None):
        return super().__new__(cls, (path, rule, value))

    @property
    def path(self) -> str:
        return self[0]

    @property
    def rule(self) -> str:
        return self[1]

    @property
    def value(self):
        return self[2]

    def __str__(self) -> str:
        return f"{self.path}: {self.rule}, got {self.value!r}"


class SpecError(GearboxError, ValueError):
    """A transmission description, excitation or setting breaks a rule.

    ``problems`` lists every finding, each naming the field path, the rule and the value.
    """

    def __init__(self, problems):
        if isinstance(problems, (str, Problem)):
            problems = [problems]
        self.problems = [p if isinstance(p, Problem) else Problem(str(p), "invalid", None)
                         if not isinstance(p, tuple) else Problem(*p) for p in problems]
        lines = [str(p) for p in self.problems]
        super().__init__(f"{len(lines)} problem(s):\n  " + "\n  ".join(lines))


class SolverError(GearboxError, RuntimeError):
    """A numerical method could not produce a trustworthy answer (singular, unstable, diverged)."""


class LogError(GearboxError, ValueError):
    """An MCAP log is unreadable, foreign, truncated beyond repair or inconsistent."""
