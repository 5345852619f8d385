"""The log layout of every kind of run, and the one adapter between runs and the recorder.

Scripts, the CLI, the FMU and replays write and read logs only through this module (reading,
:func:`load_run` and :class:`Run`, lives in :mod:`gearbox.io.run_read`), so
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

import json
import math
import os
import threading
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import LogError, Problem, SolverError, SpecError
from ..model.settings import ModelSettings
from ..solve.speed_map import SpeedMapResult
from .log_points import PointOutputs
from .recorder import (TOPIC_INPUTS, TOPIC_OUTPUTS, TOPIC_SOLVER_STATS,
                       TOPIC_SPEED_MAP_ORDER_TRACKS, TOPIC_SPEED_MAP_POINTS, TOPIC_STATE,
                       TOPIC_STEADY_STATE_HARMONICS, Recorder)
from .run_read import KINDS, order_track_fields

__all__ = ["KINDS", "STE_MODES", "STATE_ATTACHMENT", "TransientLog", "log_steady_state",
           "log_speed_map", "simulate", "SimulationSummary", "input_fields", "output_fields",
           "state_fields", "order_track_fields", "STATS_FIELDS"]

STE_MODES = ("add", "replace")                # encoded as their index in /gear/inputs
STATE_ATTACHMENT = "stepper_state.bin"
_perf_counter = time.perf_counter  # bound once: record() is on the hot path
STATS_FIELDS = ("t", "steps", "rhs_evaluations", "rejected_steps", "interval_wall_time_s",
                "wall_time_s")


def input_fields(gear_names, mesh_names) -> list[str]:
    return (["t", "speed_hz", "speed_hz_end"] + [f"{g}.torque" for g in gear_names]
            + [f"{m}.ste" for m in mesh_names] + ["ste_mode"])


def output_fields(dof_names, mesh_names) -> list[str]:
    return (["t", "theta", "speed_hz"] + list(dof_names)
            + [f"{m}.{k}" for m in mesh_names for k in ("dte", "force")])


def state_fields(dof_names) -> list[str]:
    return ["t"] + list(dof_names) + [f"{d}_dot" for d in dof_names]


def _json(value) -> str:
    """JSON text of settings; numpy values become Python numbers, inf stays exact."""
    def plain(v):
        if isinstance(v, dict):
            return {str(k): plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple, np.ndarray)):
            return [plain(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
        if isinstance(v, np.generic):
            return v.item()
        return v
    return json.dumps(plain(value), sort_keys=True)


def _referenced_files(text: str, base_dir) -> dict:
    """Excitation tables a description reads by relative ``file`` path, as attachments."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return {}
    found = {}

    def walk(node):
        if isinstance(node, dict):
            f = node.get("file")
            if isinstance(f, str) and not os.path.isabs(f):
                found[f] = None
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)
    walk(data.get("meshes", []))
    out = {}
    for name in found:
        path = Path(base_dir or ".") / name
        try:
            out[name] = ("text/csv", path.read_bytes())
        except OSError:
            pass  # the model build reports the missing file with its field path
    return out


def _kept(a, zeros=None) -> np.ndarray:
    """``a`` itself when it is a read-only float array (the stepper's outputs and held inputs
    are), else a copy, so a point can be encoded later exactly as it was at its time."""
    if a is None:
        return zeros
    if type(a) is np.ndarray and not a.flags.writeable:
        return a
    return np.array(a, dtype=float)


def _common_metadata(kind, description_label, model_settings, solver_settings, names, extra):
    if kind not in KINDS:
        raise SpecError([Problem("kind", f"must be one of {list(KINDS)}", kind)])
    if not isinstance(model_settings, ModelSettings):
        raise SpecError([Problem("model_settings", "must be a ModelSettings",
                                 type(model_settings).__name__)])
    meta = {"description_label": str(description_label),
            "model_settings": _json(model_settings.as_dict()),
            "solver_settings": _json(solver_settings)}
    for key, value in names.items():
        meta[key] = _json(list(value))
    for key, value in (extra or {}).items():
        if key in meta:
            raise SpecError([Problem(f"metadata.{key}", "is set by the run log", value)])
        meta[key] = value
    return meta


# ---------------------------------------------------------------------------------------------
# time integration (library runs and the FMU)
# ---------------------------------------------------------------------------------------------
class TransientLog:
    """Log a time integration point by point; a context manager.

    Point 0 (the initial state and held inputs) is recorded on creation; call :meth:`record`
    after every :meth:`Stepper.advance`.

    Parameters
    ----------
    path : str or os.PathLike
    stepper : Stepper
        The stepper, before its first advance of the logged run; its exact state is attached
        so that replays restart from it.
    description_text : str
        The transmission description the system was built from, verbatim.
    model_settings : ModelSettings
        The settings the system was built with (:func:`gearbox.model.settings.build`).
    communication_step_s : float or None
        Fixed communication step [s], a whole number of nanoseconds: log time of point k is
        t0_ns + k dt_ns and every point is checked against it. None: the steps vary and the
        log time is round(t * 1e9).
    description_label : str
    base_dir : str, optional
        Folder the description's relative ``file`` paths refer to (those files are attached).
    kind : {"transient", "fmu"}
    metadata : mapping, optional
        Further ``run`` metadata (e.g. ``fmu.<parameter>``).
    fmu_path : optional
        FMU file whose SHA-256 is recorded.
    solver_extra : mapping, optional
        Further solver settings (e.g. ``{"mode": "transient"}`` of the FMU).
    **recorder_options
        ``flush_interval_s``, ``compression``, ... of :class:`~gearbox.io.recorder.Recorder`.

    Attributes
    ----------
    points : int
        Points recorded so far (point 0 included).
    derived_points : int
        Points written so far whose dte and force were derived per block from the logged
        state (:mod:`gearbox.io.log_points`) rather than by one ``Stepper.outputs()`` call each.
    """

    BLOCK_ROWS = 256

    def __init__(self, path, *, stepper, description_text: str, model_settings: ModelSettings,
                 communication_step_s: float | None = None, description_label: str = "",
                 base_dir=None, kind: str = "transient", metadata=None, fmu_path=None,
                 solver_extra=None, **recorder_options):
        if kind not in ("transient", "fmu"):
            raise SpecError([Problem("kind", "must be 'transient' or 'fmu'", kind)])
        if stepper.status != "ready":
            raise SpecError([Problem("stepper", "must be ready (not failed)", stepper.status)])
        self._dt_ns = None
        if communication_step_s is not None:
            dt = communication_step_s
            ok = isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0
            if not ok or abs(dt * 1e9 - round(dt * 1e9)) > 1e-6:
                raise SpecError([Problem("communication_step_s", "must be a positive whole "
                                         "number of nanoseconds [s] (or None)", dt)])
            self._dt_ns = int(round(dt * 1e9))
        t0 = stepper.t
        if not t0 >= 0:
            raise SpecError([Problem("stepper.t", "log times start at t >= 0 [s]", t0)])
        self._t0_ns = int(round(t0 * 1e9))
        self.stepper_options = dict(stepper.options)
        solver = {"method": stepper.method, "options": self.stepper_options,
                  "communication_step_s": communication_step_s, "t0": t0,
                  **dict(solver_extra or {})}
        names = {"dof_names": stepper.dof_names, "gear_names": stepper.gear_names,
                 "mesh_names": stepper.mesh_names}
        meta = _common_metadata(kind, description_label, model_settings, solver, names, metadata)
        meta["log_time"] = ("t0_ns + k * dt_ns (k = point counter)" if self._dt_ns else
                            "round(t * 1e9) of the recorded end time t")
        files = _referenced_files(description_text, base_dir)
        files[STATE_ATTACHMENT] = ("application/octet-stream", stepper.serialize())
        self.recorder = Recorder(path, kind=kind, metadata=meta, description_toml=description_text,
                                 attachments=files, fmu_path=fmu_path, **recorder_options)
        rec = self.recorder
        self._inputs = rec.add_channel(TOPIC_INPUTS, input_fields(stepper.gear_names,
                                                                   stepper.mesh_names))
        self._outputs = rec.add_channel(TOPIC_OUTPUTS, output_fields(stepper.dof_names,
                                                                     stepper.mesh_names))
        self._state = rec.add_channel(TOPIC_STATE, state_fields(stepper.dof_names))
        self._stats = rec.add_channel(TOPIC_SOLVER_STATS, STATS_FIELDS)
        ng, nm, n = len(stepper.gear_names), len(stepper.mesh_names), len(stepper.dof_names)
        # Points are kept here (the state as bytes, references to the stepper's read-only
        # arrays and tuples) and handed to the recorder as blocks, one write_many per topic,
        # with the derived outputs computed per block (gearbox.io.log_points): per-point numpy
        # work would cost about half a fast step. Blocks go out when full and at least every
        # flush interval, so the crash-loss bound stays one interval.
        self._pending: list = []
        self._zero_torque = np.zeros(ng)
        self._zero_ste = np.zeros(nm)
        self._zero_ste.flags.writeable = self._zero_torque.flags.writeable = False
        self._flush_interval = self.recorder.flush_interval_s
        self._next_flush = _perf_counter() + self._flush_interval
        self._points = PointOutputs.for_stepper(stepper)
        self._last_inputs = (None, None)
        self.derived_points = 0
        self._slices = (3, 3 + ng, 3 + ng + nm, n, nm)
        self.points = 0
        self.t = t0
        self._wall_start = self._wall_last = time.perf_counter()
        # Points kept here are handed to the recorder by record() or, when the caller stalls,
        # by the recorder's flush thread (the deadline that does not wait for the next point).
        # record() takes the lock only when the flush thread asks for it (_drain_wanted): it
        # marks its entry and exit in _in_record (odd = inside), the flush thread sets the
        # flag under the lock and drains only when the writer is outside record(); with the
        # GIL these steps are sequentially consistent, so one of the two always sees the other.
        self._lock = threading.RLock()
        self._in_record = 0
        self._drain_wanted = False
        rec.add_flush_hook(self._timed_drain)
        rec.log(self._t0_ns, f"{kind} run: {description_label or 'description'}, method "
                f"{stepper.method}, model {model_settings.model}")
        self.record(stepper.inputs, stepper)

    def _time_ns(self, t: float) -> int:
        if self._dt_ns is None:
            return int(round(t * 1e9))
        t_ns = self._t0_ns + self.points * self._dt_ns
        if abs(t * 1e9 - t_ns) > 0.5 + 1e-12 * t_ns:
            raise LogError(f"communication point {self.points} at t = {t!r} s is not t0 + k dt "
                           f"= {t_ns * 1e-9!r} s of the fixed step {self._dt_ns} ns; log with "
                           "communication_step_s=None for variable steps")
        return t_ns

    def record(self, inputs, stepper, outputs=None, wall_time_s: float | None = None) -> None:
        """Log one communication point: the inputs held over the interval just advanced, and
        the stepper's outputs, state and counters at its end.

        Parameters
        ----------
        inputs : StepInputs or None
            The inputs of the :meth:`Stepper.advance` that ended at ``stepper.t``
            (None: ``stepper.inputs``).
        stepper : Stepper
        outputs : StepOutputs, optional
            ``stepper.outputs()`` if the caller already has them; logged as given. Read-only
            arrays (the stepper's) are kept by reference until the block is written; writable
            ones are copied. Without them the outputs are those of ``stepper.outputs()``,
            bit for bit (see :mod:`gearbox.io.log_points`).
        wall_time_s : float, optional
            Wall time of the interval [s]; default the time since the previous point.
        """
        self._in_record += 1
        try:
            if self._drain_wanted:
                with self._lock:
                    self._record(inputs, stepper, outputs, wall_time_s)
            else:
                self._record(inputs, stepper, outputs, wall_time_s)
        finally:
            self._in_record += 1

    def _timed_drain(self) -> None:
        """Called by the recorder's flush thread: hand over the kept points unless the writer
        is inside record() right now (then it flushes them itself when due)."""
        with self._lock:
            self._drain_wanted = True
            try:
                if not self._in_record & 1 and not self.recorder.finished:
                    self._drain()
            finally:
                self._drain_wanted = False

    def _record(self, inputs, stepper, outputs=None, wall_time_s: float | None = None) -> None:
        """:meth:`record` with the lock held."""
        now = _perf_counter()
        points = self._points
        mesh = exact = None
        if outputs is None and points is not None and points.ready:
            # the usual case, inlined from PointOutputs.point (verified already)
            t, theta, x, held, mesh = stepper.point
            if mesh is not None:
                state = x.tobytes()
                speed_out = held.speed_hz if held.speed_hz_end is None else held.speed_hz_end
        else:
            held = stepper.inputs            # the stepper's validated, read-only copy
            t, theta = stepper.t, stepper.theta
        if outputs is not None:
            out = outputs
            t, theta, speed_out = out.t, out.theta, out.speed_hz
            state = out.displacement.tobytes() + out.velocity.tobytes()
            exact = (_kept(out.transmission_error), _kept(out.mesh_force))
        elif mesh is None and points is not None and not points.ready:
            point = points.point(stepper)
            if point is not None:
                state, mesh = point
                speed_out = held.speed_hz if held.speed_hz_end is None else held.speed_hz_end
        if mesh is None and exact is None:   # the stepper evaluates (or is not a known kind)
            out = stepper.outputs()
            state = out.displacement.tobytes() + out.velocity.tobytes()
            exact = (out.transmission_error, out.mesh_force)
            speed_out = out.speed_hz
        if self.points and not t > self.t:
            self.recorder.log(max(0, int(round(t * 1e9))), f"time went back from t = {self.t!r}"
                              f" s to {t!r} s (a state was restored); replay stops here",
                              level="warning")
        if self._dt_ns is not None:          # the log time itself is computed per block
            t_ns = self._t0_ns + self.points * self._dt_ns
            if abs(t * 1e9 - t_ns) > 0.5 + 1e-12 * t_ns:
                self._time_ns(t)             # raises
        if inputs is None:
            inputs = held
        last = self._last_inputs
        held_row = last[1] if inputs is last[0] else self._input_row(inputs, held)
        self._pending.append((t, theta, held_row, speed_out, state, mesh, exact, held,
                              stepper.steps, stepper.rhs_evaluations, stepper.rejected_steps,
                              now, wall_time_s))
        self.points += 1
        self.t = t
        if len(self._pending) == self.BLOCK_ROWS or now >= self._next_flush:
            self._drain(stepper)
            if now >= self._next_flush:
                self.flush()

    def record_grid(self, grid, stepper, wall_time_s: float | None = None) -> None:
        """Log the points of one :meth:`Stepper.advance_grid <gearbox.transient.stepper.Stepper.
        advance_grid>` (``grid``, the stepper at its last point) as :meth:`record` logs each:
        the same messages, written as one block per topic without per-point work; the outputs
        come from :meth:`Stepper.outputs_of` (bit for bit those of ``outputs()``).
        ``wall_time_s``: of the whole grid (default: since the previous point), shared evenly
        between its points."""
        k = len(grid.t)
        if not k:
            return
        held = grid.inputs
        if grid.mesh_values is None:
            raise SpecError([Problem("grid.mesh_values", "points of a method that leaves the "
                                     "mesh functions to outputs() are logged with record()",
                                     None)])
        dte, force = stepper.outputs_of(grid.x, grid.mesh_values, [held] * k)
        now = _perf_counter()
        a, b, c, n, nm = self._slices
        with self._lock:
            self._drain()
            if self._dt_ns is None:
                times = np.rint(grid.t * 1e9).astype(np.int64)
            else:
                times = self._t0_ns + (self.points + np.arange(k, dtype=np.int64)) * self._dt_ns
                off = np.abs(grid.t * 1e9 - times) > 0.5 + 1e-12 * times
                if off.any():
                    i = int(np.argmax(off))
                    self.points += i
                    self._time_ns(float(grid.t[i]))    # raises
            t = grid.t
            end = held.speed_hz_end
            block = np.empty((k, c + 1))
            block[:, 0] = t
            block[:, 1] = held.speed_hz
            block[:, 2] = math.nan if end is None else end
            block[:, a:b] = held.torque
            block[:, b:c] = held.ste
            block[:, c] = held.ste_mode != "add"
            self._inputs.write_many(times, block)
            block = np.empty((k, 3 + n + 2 * nm))
            block[:, 0], block[:, 1] = t, grid.theta
            block[:, 2] = held.speed_hz if end is None else end
            block[:, 3:3 + n] = grid.x[:, :n]
            block[:, 3 + n::2], block[:, 4 + n::2] = dte, force
            self._outputs.write_many(times, block)
            block = np.empty((k, 1 + 2 * n))
            block[:, 0], block[:, 1:] = t, grid.x
            self._state.write_many(times, block)
            block = np.empty((k, len(STATS_FIELDS)))
            block[:, 0] = t
            block[:, 1], block[:, 2], block[:, 3] = (grid.steps, grid.rhs_evaluations,
                                                     grid.rejected_steps)
            wall = now - self._wall_last if wall_time_s is None else wall_time_s
            block[:, 4] = wall / k
            block[:, 5] = (now - self._wall_start) - wall * (k - 1 - np.arange(k)) / k
            self._stats.write_many(times, block)
            self._wall_last = now
            self.points += k
            self.t = float(t[-1])
            if now >= self._next_flush:
                self.flush()

    def _input_row(self, inputs, held) -> tuple:
        """The ``/gear/inputs`` values of ``inputs`` but the time: (speed, end speed, torque,
        STE, mode); kept for the next point when it is the same immutable inputs object."""
        if inputs is held:
            torque, ste = inputs.torque, inputs.ste
        else:
            torque = _kept(inputs.torque, self._zero_torque)
            ste = _kept(inputs.ste, self._zero_ste)
        end = inputs.speed_hz_end
        row = (inputs.speed_hz, math.nan if end is None else end, torque, ste,
               inputs.ste_mode != "add")
        if not (torque.flags.writeable or ste.flags.writeable):
            # kept by reference (None or read-only arrays): the same for the same inputs
            self._last_inputs = (inputs, row)
        return row

    def _drain(self, stepper=None) -> None:
        """Hand the kept points to the recorder, one block per topic.

        ``stepper``: the stepper, still at the last kept point (called from :meth:`record`),
        so the block's derived outputs can be checked against ``stepper.outputs()``.
        """
        if not self._pending:
            return
        a, b, c, n, nm = self._slices
        cols = list(zip(*self._pending))
        self._pending = []
        k = len(cols[0])
        t = np.array(cols[0])
        if self._dt_ns is None:
            times = np.rint(t * 1e9).astype(np.int64)   # round(t * 1e9), half to even
        else:                                # t0_ns + k dt_ns of the point counter k
            times = self._t0_ns + np.arange(self.points - k, self.points,
                                            dtype=np.int64) * self._dt_ns
        block = np.empty((k, c + 1))
        block[:, 0] = t
        rows = cols[2]
        if len(set(map(id, rows))) == 1:     # the same inputs over the whole block
            first = rows[0]
            block[:, 1], block[:, 2], block[:, a:b], block[:, b:c], block[:, c] = first
        else:
            block[:, 1], block[:, 2], block[:, c] = np.array(
                [(r[0], r[1], r[4]) for r in rows], dtype=float).T
            if b > a:
                block[:, a:b] = np.concatenate([r[2] for r in rows]).reshape(k, -1)
            if c > b:
                block[:, b:c] = np.concatenate([r[3] for r in rows]).reshape(k, -1)
        self._inputs.write_many(times, block)
        x = np.frombuffer(b"".join(cols[4]), np.float64).reshape(k, 2 * n)
        block = np.empty((k, 3 + n + 2 * nm))
        block[:, 0], block[:, 1], block[:, 2] = t, cols[1], cols[3]
        block[:, 3:3 + n] = x[:, :n]
        if nm:
            dte, force = block[:, 3 + n::2], block[:, 4 + n::2]
            derived = [i for i, m in enumerate(cols[5]) if m is not None]
            if derived:
                rows = derived if len(derived) < k else slice(None)
                dte[rows], force[rows] = self._points.mesh_outputs(
                    x[rows], [cols[5][i] for i in derived], [cols[7][i] for i in derived])
                self.derived_points += len(derived)
                if stepper is not None and cols[5][-1] is not None:
                    self._check_last(stepper, dte[-1], force[-1])
            if len(derived) < k:
                for i, pair in enumerate(cols[6]):
                    if pair is not None:
                        dte[i], force[i] = pair
        self._outputs.write_many(times, block)
        block = np.empty((k, 1 + 2 * n))
        block[:, 0], block[:, 1:] = t, x
        self._state.write_many(times, block)
        block = np.empty((k, len(STATS_FIELDS)))
        block[:, 0] = t
        block[:, 1:4] = np.array(cols[8:11]).T
        # wall times from the perf_counter readings: the same float subtractions per point
        now = np.array(cols[11])
        interval = block[:, 4]
        interval[0] = now[0] - self._wall_last
        np.subtract(now[1:], now[:-1], out=interval[1:])
        for i, given in enumerate(cols[12]):
            if given is not None:
                interval[i] = given
        np.subtract(now, self._wall_start, out=block[:, 5])
        self._wall_last = cols[11][-1]
        self._stats.write_many(times, block)

    def _check_last(self, stepper, dte, force) -> None:
        """Spot check of a derived block against ``stepper.outputs()`` at its last point; on a
        difference (the stepper's formulas changed) derive no more and say so in the log."""
        out = stepper.outputs()
        if (dte.tobytes() != np.asarray(out.transmission_error).tobytes()
                or force.tobytes() != np.asarray(out.mesh_force).tobytes()):
            self._points = None
            self.recorder.log(max(0, int(round(self.t * 1e9))), "outputs derived per block "
                              "differ from Stepper.outputs() in the last bits; every later point "
                              "calls Stepper.outputs()", level="warning")

    def flush(self) -> None:
        """Write every collected point to the file now (done at least every flush interval)."""
        with self._lock:
            self._drain()
            self.recorder.flush()
            self._next_flush = _perf_counter() + self._flush_interval

    def event(self, message: str, level: str = "info") -> None:
        """A ``/sim/log`` event at the time of the last point."""
        with self._lock:
            self._drain()
            self.recorder.log(max(0, int(round(self.t * 1e9))), message, level=level)

    def finish(self, status: str = "ok", extra=None) -> None:
        """Write the run-end record (status, points, end time) and close the log."""
        if not self.recorder.finished:
            with self._lock:
                self._drain()
                points, t = self.points, self.t
            # outside the lock: finish() joins the flush thread, which may wait for it
            self.recorder.finish(status, {"points": points, "end_time_s": t,
                                          **dict(extra or {})})

    def __enter__(self) -> "TransientLog":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.recorder.finished:
            return
        if exc_type is None:
            self.finish("ok")
            return
        status = "solver_error" if issubclass(exc_type, SolverError) else "error"
        message = f"{exc_type.__name__}: {exc}"[:2000]
        self.event(message, level="error")
        self.finish(status, {"error": message})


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
    meta = _common_metadata("steady_state", description_label, model_settings, solver,
                            {"dof_names": st.dof_names}, metadata)
    fields = ["order", "frequency_hz"] + [f"{d}.{p}" for d in st.dof_names for p in ("re", "im")]
    rows = np.empty((len(st.harmonics), len(fields)))
    rows[:, 0], rows[:, 1] = st.harmonics, st.frequencies_hz
    rows[:, 2::2], rows[:, 3::2] = st.Q.real.T, st.Q.imag.T
    meta["log_time"] = _WALL_LOG_TIME
    with Recorder(path, kind="steady_state", metadata=meta, description_toml=description_text,
                  attachments=_referenced_files(description_text, base_dir),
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
    meta = _common_metadata("speed_map", description_label, model_settings, solver, {},
                            metadata)
    fields = (["point", "speed_hz"] + [f"{d}.rms" for d in r.dofs]
              + ["harmonic_set", "stable", "max_multiplier"])
    rows = np.column_stack([np.arange(n, dtype=float), r.speeds_hz, r.rms, r.set_index,
                            r.stable, r.max_multiplier])
    meta["log_time"] = _WALL_LOG_TIME
    with Recorder(path, kind="speed_map", metadata=meta, description_toml=description_text,
                  attachments=_referenced_files(description_text, base_dir),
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
