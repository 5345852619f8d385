"""The log layout of every kind of run, and the writers of steady states, speed maps and
constant-speed time integrations.

Scripts, the CLI, the FMU and replays write and read logs only through this module (reading,
:func:`load_run` and :class:`Run`, lives in :mod:`gearbox.io.run_read`; the adapter that logs a
time integration point by point, :class:`TransientLog`, in :mod:`gearbox.io.transient_log`; the
field names and shared metadata in :mod:`gearbox.io.log_layout`; all re-exported here), so
a log of each kind of run has one layout (Foxglove conventions; field names are the library's
DOF, gear and mesh names):

``run`` metadata (strings; JSON where structured)
    ``kind`` (``transient``, ``steady_state``, ``speed_map``, ``fmu``), ``gearbox_version``,
    ``description_sha256`` (by :class:`~gearbox.io.recorder.Recorder`), ``description_label``,
    ``model_settings`` (JSON of :meth:`ModelSettings.as_dict`), ``solver_settings`` (JSON:
    method, options, communication step, harmonic set, ...), ``dof_names``, ``gear_names``,
    ``mesh_names`` (JSON lists), ``log_time``: how log times were derived. Callers (the FMU)
    may add keys of their own, e.g. ``fmu.*`` parameters; the FMU's hash comes from
    ``fmu_path``.
attachments
    ``description.toml`` (the description verbatim; its SHA-256 is checked on reading),
    every excitation table the description references by a relative ``file`` path (under
    that path), and for time integration ``stepper_state.bin``: the stepper's exact state
    (:meth:`Stepper.serialize`) at the start of the log.
``/gear/inputs``  (time integration; one message per communication point)
    ``t`` [s] (end of the interval, the exact float64 the stepper reached), ``speed_hz``,
    ``speed_hz_end`` (NaN: no ramp), ``<gear>.torque`` [N m], ``<mesh>.ste`` [m], ``ste_mode``
    (0 add, 1 replace): the inputs held over the interval that ends at ``t``.
``/gear/outputs``
    ``t``, ``theta`` [rad], ``speed_hz``, displacements ``<dof>``, ``<mesh>.dte`` [m],
    ``<mesh>.force`` [N] (:class:`~gearbox.transient.step_io.StepOutputs` at ``t``).
``/gear/state``
    ``t``, q ``<dof>`` and q' ``<dof>_dot``.
``/solver/stats``
    ``t``, ``steps``, ``rhs_evaluations``, ``rejected_steps`` (cumulative counters of the
    stepper), ``interval_wall_time_s``, ``wall_time_s`` (since the log started).
``/sim/log``
    ``foxglove.Log`` events (start, end, failures).
``/steady_state/harmonics``  (steady state; one message per base order)
    ``order``, ``frequency_hz``, then ``<dof>.re``, ``<dof>.im`` for every DOF: the complex
    coefficient Q_k of q(t) = Q_0 + 2 Re sum_k Q_k exp(i k w0 t) [m, rad].
``/speed_map/points``  (speed map; one message per speed)
    ``point`` (0, 1, 2, ...), ``speed_hz``, ``<dof>.rms`` per mapped DOF, ``harmonic_set``
    (index into the solver settings' ``harmonic_sets``), ``stable`` (1, 0, NaN = not
    computed), ``max_multiplier`` (max |Floquet multiplier|, NaN = not computed).
``/speed_map/order_tracks``  (speed map with tracked orders; one message per speed)
    ``point``, ``speed_hz``, then ``<output>.<order label>`` (spaces as ``_``, e.g.
    ``mesh.force.1x_mesh``, ``pinion.y.2x_pinion``) for every output and every tracked order,
    output by output: the r.m.s. sqrt(2) |Y_k| of that order of the output at that speed
    [the output's unit: m, rad or N] (:mod:`gearbox.solve.order_tracks`). The solver
    settings name the orders: ``tracked_orders`` [[label, base order k], ...] (k events per
    ``period_revs`` reference revolutions), and give ``period_revs`` and the ``units`` of the
    outputs. Logs written before order tracks were logged have neither; they read, plot and
    replay without tracks.
    These three are not time series: their log time is the run's wall clock (UTC nanoseconds
    since 1970 when the result was logged) plus k ns for message k (the same times for a
    speed on both speed-map topics), so Foxglove shows them at the moment of the run in their
    order; the order or point index is a field. (Logs of format ``gearbox-mcap/1`` used the
    order or the point index itself as log time and had no ``point`` field; they read and
    replay the same.)
``run_end`` metadata
    ``status`` (``ok``, ``error``, ``solver_error``, ``recovered``) and results such as
    ``residual_norm``.

Log times are integer nanoseconds computed from the point counter: ``t0_ns + k * dt_ns``
for a fixed communication step, ``round(t * 1e9)`` of the recorded end time otherwise; they
are never a float sum. Point 0 of a time integration is the initial state (``t`` = t0).
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np

from ..core.errors import Problem, SolverError, SpecError
from ..model.settings import ModelSettings
from ..solve.speed_map import SpeedMapResult
from .log_layout import (STATE_ATTACHMENT, STATS_FIELDS, STE_MODES, input_fields, output_fields,
                         referenced_files, run_metadata, state_fields)
from .recorder import (TOPIC_SPEED_MAP_ORDER_TRACKS, TOPIC_SPEED_MAP_POINTS,
                       TOPIC_STEADY_STATE_HARMONICS, Recorder)
from .run_read import KINDS, order_track_fields
from .transient_log import TransientLog

__all__ = ["KINDS", "STE_MODES", "STATE_ATTACHMENT", "TransientLog", "log_steady_state",
           "log_speed_map", "simulate", "SimulationSummary", "input_fields", "output_fields",
           "state_fields", "order_track_fields", "STATS_FIELDS"]


@dataclass(frozen=True)
class SimulationSummary:
    """What :func:`simulate` did: points logged, final time [s], wall time [s], final outputs."""

    path: str
    points: int
    t_end: float
    wall_time_s: float
    final: object


def simulate(path, description_text: str, *, speed_hz: float, duration_s: float, step_s: float,
             method: str = "fast", model_settings: ModelSettings | None = None,
             options=None, description_label: str = "", base_dir=None, progress=None,
             **recorder_options) -> SimulationSummary:
    """A logged time integration at constant speed (``gearbox simulate``), from rest unless
    ``options`` give ``q0``, ``qdot0`` (:func:`gearbox.solve.initial_state.initial_state`).

    Communication point k is at t = k * step_s (a product, never a float sum), k = 1 ..
    round(duration_s / step_s); ``duration_s`` must be a whole number of steps.
    ``progress(k, n)`` is called after each point.
    """
    from ..model.settings import build
    from ..transient.methods import create_stepper
    from ..transient.step_io import StepInputs
    from .description_file import parse_text

    settings = model_settings or ModelSettings()
    problems = []
    for key, v in (("speed_hz", speed_hz), ("duration_s", duration_s), ("step_s", step_s)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            problems.append(Problem(key, "must be a finite number > 0", v))
    if not problems:
        n = int(round(duration_s / step_s))
        if n < 1 or abs(n * step_s - duration_s) > 1e-9 * duration_s:
            problems.append(Problem("duration_s", f"must be a whole number of steps of "
                                    f"{step_s!r} s", duration_s))
    if problems:
        raise SpecError(problems)
    system = build(parse_text(description_text, description_label or "<text>"), settings,
                   base_dir=base_dir)
    stepper = create_stepper(system, method, **dict(options or {}))
    inputs = StepInputs(float(speed_hz))
    wall = time.perf_counter()
    with TransientLog(path, stepper=stepper, description_text=description_text,
                      model_settings=settings, communication_step_s=step_s,
                      description_label=description_label, base_dir=base_dir,
                      **recorder_options) as log:
        if stepper.options.get("kernel") == "c":
            # the compiled kernel takes a block of points per call; the same states and log
            # as one advance() and record() per point (tests/test_stepper_kernel.py)
            for k0 in range(1, n + 1, TransientLog.BLOCK_ROWS):
                k1 = min(n, k0 + TransientLog.BLOCK_ROWS - 1)
                times = np.arange(k0, k1 + 1) * step_s
                try:
                    grid = stepper.advance_grid(times, inputs)
                except SolverError as err:
                    log.record_grid(err.grid, stepper)
                    raise
                log.record_grid(grid, stepper)
                if progress is not None:
                    progress(k1, n)
        else:
            for k in range(1, n + 1):
                stepper.advance(k * step_s, inputs)
                log.record(inputs, stepper)
                if progress is not None:
                    progress(k, n)
    return SimulationSummary(os.fspath(path), log.points, stepper.t, time.perf_counter() - wall,
                             stepper.outputs())


# ---------------------------------------------------------------------------------------------
# steady states and speed maps
# ---------------------------------------------------------------------------------------------
_WALL_LOG_TIME = "wall clock when logged (UTC ns since 1970) + k ns for message k"


def _wall_times(n: int) -> np.ndarray:
    """Log times of n results that are not a time series: the wall clock now, + k ns."""
    return time.time_ns() + np.arange(n, dtype=np.int64)


def log_steady_state(path, steady_state, *, description_text: str,
                     model_settings: ModelSettings, description_label: str = "",
                     function: str = "solve", base_dir=None, metadata=None,
                     **recorder_options) -> None:
    """Log a harmonic-balance steady state (:class:`~gearbox.solve.harmonic_balance.SteadyState`).

    ``function`` names how it was computed from the built system, so a replay can recompute
    it: ``"solve"``, ``"solve_full"`` or ``"lti_response"`` of
    :mod:`gearbox.solve.harmonic_balance` (no external force).
    """
    if function not in ("solve", "solve_full", "lti_response"):
        raise SpecError([Problem("function", "must be solve, solve_full or lti_response",
                                 function)])
    st = steady_state
    solver = {"method": "harmonic_balance", "function": function, "speed_hz": st.speed_hz,
              "harmonics": np.asarray(st.harmonics).tolist()}
    meta = run_metadata("steady_state", description_label, model_settings, solver,
                            {"dof_names": st.dof_names}, metadata)
    fields = ["order", "frequency_hz"] + [f"{d}.{p}" for d in st.dof_names for p in ("re", "im")]
    rows = np.empty((len(st.harmonics), len(fields)))
    rows[:, 0], rows[:, 1] = st.harmonics, st.frequencies_hz
    rows[:, 2::2], rows[:, 3::2] = st.Q.real.T, st.Q.imag.T
    meta["log_time"] = _WALL_LOG_TIME
    with Recorder(path, kind="steady_state", metadata=meta, description_toml=description_text,
                  attachments=referenced_files(description_text, base_dir),
                  **recorder_options) as rec:
        rec.add_channel(TOPIC_STEADY_STATE_HARMONICS, fields).write_many(
            _wall_times(len(rows)), rows)
        rec.finish("ok", {"residual_norm": float(st.residual_norm),
                          "error_estimate": float(st.error_estimate), "model": st.model,
                          "period_revs": int(st.period_revs), "speed_hz": float(st.speed_hz),
                          "points": len(rows)})


def log_speed_map(path, result: SpeedMapResult, *, description_text: str,
                  model_settings: ModelSettings, description_label: str = "", base_dir=None,
                  metadata=None, **recorder_options) -> None:
    """Log a speed map (:class:`SpeedMapResult`, e.g. from :func:`speed_map_of_system`): its
    points and, when it tracks orders, its order tracks (``/speed_map/order_tracks``)."""
    r = result
    n = len(r.speeds_hz)
    tracked = list(zip(r.order_labels, r.order_base)) if r.order_rms is not None else []
    shapes = {"rms": (np.shape(r.rms), (n, len(r.dofs))), "set_index": (np.shape(r.set_index),
              (n,)), "stable": (np.shape(r.stable), (n,)),
              "max_multiplier": (np.shape(r.max_multiplier), (n,))}
    if tracked:
        shapes["order_rms"] = (np.shape(r.order_rms), (n, len(r.dofs), len(tracked)))
    bad = [Problem(f"result.{k}", f"must have shape {want}", got)
           for k, (got, want) in shapes.items() if tuple(got) != want]
    if bad:
        raise SpecError(bad)
    solver = {"method": "harmonic_balance", "function": "speed_map", "model": r.model,
              "dofs": list(r.dofs), "harmonic_sets": [list(s) for s in r.harmonic_sets],
              "stability": r.stability, "linear_solver": r.solver,
              "tracked_orders": [[str(lab), int(k)] for lab, k in tracked],
              "period_revs": int(r.period_revs),
              "units": dict(zip(r.dofs, r.units)) if r.units else {}}
    if r.accuracy is not None and r.family:
        # the family the sets were chosen from: a replay chooses again, by the same solves
        # (with GMRES each set starts from the previous set's solution)
        solver["converged_sets"] = {"tolerance": float(r.accuracy["tolerance"]),
                                    "labels": [str(x) for x in r.accuracy.get("labels", [])],
                                    "sets": [list(h) for h in r.family]}
    meta = run_metadata("speed_map", description_label, model_settings, solver, {},
                            metadata)
    fields = (["point", "speed_hz"] + [f"{d}.rms" for d in r.dofs]
              + ["harmonic_set", "stable", "max_multiplier"])
    rows = np.column_stack([np.arange(n, dtype=float), r.speeds_hz, r.rms, r.set_index,
                            r.stable, r.max_multiplier])
    meta["log_time"] = _WALL_LOG_TIME
    with Recorder(path, kind="speed_map", metadata=meta, description_toml=description_text,
                  attachments=referenced_files(description_text, base_dir),
                  **recorder_options) as rec:
        times = _wall_times(n)
        rec.add_channel(TOPIC_SPEED_MAP_POINTS, fields).write_many(times, rows)
        if tracked:
            # output by output, each output's orders in the order of tracked_orders
            tracks = np.column_stack([np.arange(n, dtype=float), r.speeds_hz,
                                      np.reshape(r.order_rms, (n, -1))])
            rec.add_channel(TOPIC_SPEED_MAP_ORDER_TRACKS, order_track_fields(
                r.dofs, [lab for lab, _ in tracked])).write_many(times, tracks)
        rec.finish("ok", {"points": n})
