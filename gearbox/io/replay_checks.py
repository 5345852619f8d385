"""Checks that make a replay safe on a log from anyone (:mod:`gearbox.io.replay`).

A log is untrusted input: its settings are validated like a description's (the same
:class:`~gearbox.core.errors.SpecError` rules, reported as :class:`~gearbox.core.errors.LogError` naming
the log, the field, the rule and the value) and the work they ask for is bounded before any
work starts:

- excitation tables come only from the log's own attachments: every ``file`` the attached
  description names must be a plain relative path (no ``..``, not absolute) carried by the
  log, so a replay never opens a path named in the log (``/etc/passwd``, ``/dev/zero``);
- logged inputs of a time integration: every time finite and increasing, speeds finite with
  ``|speed| <= MAX_SPEED_HZ``, torques and STE finite, ``ste_mode`` 0 or 1; for the ``fast``
  method the number of sub-steps of every interval is known before stepping and must equal
  the logged ``/solver/stats`` step counter, and at most ``MAX_SUBSTEPS_PER_POINT`` per point
  and ``MAX_REPLAY_STEPS`` in all; Runge-Kutta replays stop when they take more steps than the
  log records;
- steady states and speed maps: speeds finite, > 0 and <= ``MAX_SPEED_HZ``; harmonic sets
  non-empty lists of integer orders >= 0, at most ``MAX_HARMONICS`` orders each; the logged
  ``harmonic_set`` of every point an index into them; a map's ``tracked_orders`` at most
  ``MAX_TRACKED_ORDERS`` [label, order >= 1] pairs (:mod:`gearbox.io.run_read`);
- no message quotes file contents: values are shown shortened (``_short``).

Pure checks, no I/O.
"""
from __future__ import annotations

import math
import os
import posixpath
import tomllib

import numpy as np

from ..core.errors import LogError

__all__ = ["MAX_SPEED_HZ", "MAX_SUBSTEPS_PER_POINT", "MAX_REPLAY_STEPS", "MAX_HARMONICS",
           "check_solver", "check_description_files", "check_inputs", "check_harmonics",
           "check_speeds"]

#: largest reference-gear speed a replay accepts [rev/s] (6e6 rpm)
MAX_SPEED_HZ = 1e5
#: largest number of fast-method sub-steps of one communication interval
MAX_SUBSTEPS_PER_POINT = 1_000_000
#: largest number of stepper steps of a whole replay
MAX_REPLAY_STEPS = 2_000_000_000
#: largest number of base orders of one harmonic set: twice the largest set a speed map
#: chooses for a pair (n_m = n_s = 12 with shaft-order stiffness: 7813 orders for config1
#: case IV), so that every map the library writes replays
MAX_HARMONICS = 16384


def _short(value, n: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= n else text[:n] + "..."


def _bad(run, field: str, rule: str, value) -> LogError:
    return LogError(f"{run.path}: {field}: {rule}, got {_short(value)}")


def check_solver(run) -> dict:
    """The solver settings as a dict (a log may hold any JSON there)."""
    if not isinstance(run.solver, dict):
        raise _bad(run, "solver_settings", "must be a JSON object", type(run.solver).__name__)
    return run.solver


def check_description_files(run) -> dict:
    """``{name: bytes}`` of the excitation tables the attached description names, each taken
    from the log's attachments; LogError for a path that is absolute, leaves its folder or is
    not attached."""
    try:
        data = tomllib.loads(run.description)
    except tomllib.TOMLDecodeError:
        return {}                       # the model build reports the syntax error
    names = []

    def walk(node, where):
        if isinstance(node, dict):
            for key, value in node.items():
                if key == "file":
                    names.append((f"{where}.file" if where else "file", value))
                else:
                    walk(value, f"{where}.{key}" if where else key)
        elif isinstance(node, list):
            for i, value in enumerate(node):
                walk(value, f"{where}[{i}]")
    walk(data, "")
    files = {}
    for where, name in names:
        if not isinstance(name, str):
            continue                    # the model build reports the type
        norm = posixpath.normpath(name.replace("\\", "/"))
        if (not name or os.path.isabs(name) or name.startswith(("/", "\\")) or norm == ".."
                or norm.startswith("../") or ":" in name or "\0" in name):
            raise _bad(run, f"description {where}", "a replay reads excitation tables only "
                       "from the log's own attachments, so the path must be relative and stay "
                       "in its folder", name)
        if name not in run.attachments:
            raise _bad(run, f"description {where}", "names a table the log does not carry as "
                       "an attachment (a replay never reads files named in a log)", name)
        files[name] = run.attachments[name][1]
    return files


def check_inputs(run, values: np.ndarray, ng: int, nm: int) -> None:
    """Logged ``/gear/inputs`` rows: finite times, bounded finite speeds, finite torques and
    STE, ``ste_mode`` 0 or 1."""
    cols = {"t": values[:, 0], "speed_hz": values[:, 1]}
    for name, col in cols.items():
        bad = ~np.isfinite(col)
        if name == "speed_hz":
            with np.errstate(invalid="ignore"):
                bad |= ~(np.abs(col) <= MAX_SPEED_HZ)
        if bad.any():
            k = int(np.argmax(bad))
            rule = "must be finite" if name == "t" else \
                f"must be finite with |speed| <= {MAX_SPEED_HZ:g} rev/s"
            raise _bad(run, f"/gear/inputs.{name} of point {k}", rule, float(col[k]))
    end = values[:, 2]
    with np.errstate(invalid="ignore"):
        bad = ~np.isnan(end) & ~(np.abs(end) <= MAX_SPEED_HZ)
    if bad.any():
        k = int(np.argmax(bad))
        raise _bad(run, f"/gear/inputs.speed_hz_end of point {k}", "must be NaN (no ramp) or "
                   f"finite with |speed| <= {MAX_SPEED_HZ:g} rev/s", float(end[k]))
    block = values[:, 3:3 + ng + nm]
    bad = ~np.isfinite(block)
    if bad.any():
        k, j = map(int, np.argwhere(bad)[0])
        field = run.topic("/gear/inputs").field_names[3 + j]
        raise _bad(run, f"/gear/inputs.{field} of point {k}", "must be finite",
                   float(block[k, j]))
    mode = values[:, 3 + ng + nm]
    bad = ~np.isin(mode, (0.0, 1.0))
    if bad.any():
        k = int(np.argmax(bad))
        raise _bad(run, f"/gear/inputs.ste_mode of point {k}", "must be 0 (add) or 1 (replace)",
                   float(mode[k]))


def check_fast_work(run, stepper, values: np.ndarray, logged_steps) -> None:
    """The fast method's sub-steps of every interval, known before stepping: bounded, and equal
    to the logged step counter when the log has one per point."""
    t, speed, end = values[:, 0], values[:, 1], values[:, 2]
    total = 0
    for k in range(1, len(t)):
        e = None if math.isnan(end[k]) else float(end[k])
        n_sub = stepper.substeps(float(t[k] - t[k - 1]), float(speed[k]), e, float(t[k]))
        if n_sub > MAX_SUBSTEPS_PER_POINT:
            raise _bad(run, f"/gear/inputs of point {k}", f"the interval would take more than "
                       f"{MAX_SUBSTEPS_PER_POINT} sub-steps", n_sub)
        total += n_sub
        if logged_steps is not None and k < len(logged_steps) \
                and logged_steps[k] - logged_steps[k - 1] != n_sub:
            raise LogError(f"{run.path}: point {k}: the logged inputs give {n_sub} sub-step(s) "
                           f"of the fast method, /solver/stats records "
                           f"{_short(float(logged_steps[k] - logged_steps[k - 1]))}; the log is "
                           "not consistent")
        if total > MAX_REPLAY_STEPS:
            raise _bad(run, "/gear/inputs", f"the replay would take more than "
                       f"{MAX_REPLAY_STEPS} steps", total)


def check_harmonics(run, orders, field: str) -> list:
    """A logged harmonic set: a non-empty list of at most MAX_HARMONICS integers >= 0."""
    if not isinstance(orders, list) or not orders:
        raise _bad(run, field, "must be a non-empty list of integer orders", orders)
    if len(orders) > MAX_HARMONICS:
        raise _bad(run, field, f"must hold at most {MAX_HARMONICS} orders", len(orders))
    for k in orders:
        if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k) \
                or k != int(k) or not 0 <= k <= 10**9:
            raise _bad(run, field, "orders must be integers 0 .. 1e9", k)
    return [int(k) for k in orders]


def check_speeds(run, speeds, field: str) -> None:
    s = np.asarray(speeds, dtype=float).ravel()
    with np.errstate(invalid="ignore"):
        bad = ~(np.isfinite(s) & (s > 0) & (s <= MAX_SPEED_HZ))
    if bad.any():
        k = int(np.argmax(bad))
        raise _bad(run, f"{field}[{k}]" if s.size > 1 else field,
                   f"must be finite, > 0 and <= {MAX_SPEED_HZ:g} rev/s", float(s[k]))
