"""The adapter between a time integration and the recorder: :class:`TransientLog`.

Logs a :class:`~gearbox.transient.stepper.Stepper` point by point (:meth:`TransientLog.record`)
or a grid of points at once (:meth:`TransientLog.record_grid`) in the time-integration layout
described in :mod:`gearbox.io.runlog` (``/gear/inputs``, ``/gear/outputs``, ``/gear/state``,
``/solver/stats``, the stepper's state attached), handing the points to the
:class:`~gearbox.io.recorder.Recorder` in blocks. Used by :func:`gearbox.io.runlog.simulate`,
scripts and the FMU; importable from :mod:`gearbox.io.runlog` as well.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np

from ..core.errors import LogError, Problem, SolverError, SpecError
from ..model.settings import ModelSettings
from .log_layout import (STATE_ATTACHMENT, STATS_FIELDS, input_fields, output_fields,
                         referenced_files, run_metadata, state_fields)
from .log_points import PointOutputs
from .recorder import TOPIC_INPUTS, TOPIC_OUTPUTS, TOPIC_SOLVER_STATS, TOPIC_STATE, Recorder

__all__ = ["TransientLog"]

_perf_counter = time.perf_counter  # bound once: record() is on the hot path


def _kept(a, zeros=None) -> np.ndarray:
    """``a`` itself when it is a read-only float array (the stepper's outputs and held inputs
    are), else a copy, so a point can be encoded later exactly as it was at its time."""
    if a is None:
        return zeros
    if type(a) is np.ndarray and not a.flags.writeable:
        return a
    return np.array(a, dtype=float)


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
        meta = run_metadata(kind, description_label, model_settings, solver, names, metadata)
        meta["log_time"] = ("t0_ns + k * dt_ns (k = point counter)" if self._dt_ns else
                            "round(t * 1e9) of the recorded end time t")
        files = referenced_files(description_text, base_dir)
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
        self._source = None              # set_source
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
            # The usual point (outputs derived per block, the same held inputs as the previous
            # point, time moving on, on the fixed grid) inlined here: what _record does for it,
            # with no further call and no branch of the other cases.
            points = self._points
            if (outputs is None and not self._drain_wanted and points is not None
                    and points.ready):
                now = _perf_counter()
                t, theta, x, held, mesh = stepper.point
                last = self._last_inputs
                k = self.points
                dt_ns = self._dt_ns
                if (mesh is not None and (inputs if inputs is not None else held) is last[0]
                        and k and t > self.t):
                    t_ns = 0 if dt_ns is None else self._t0_ns + k * dt_ns
                    if dt_ns is None or abs(t * 1e9 - t_ns) <= 0.5 + 1e-12 * t_ns:
                        end = held.speed_hz_end
                        pending = self._pending
                        pending.append((t, theta, last[1], held.speed_hz if end is None else end,
                                        x.tobytes(), mesh, None, held, stepper.steps,
                                        stepper.rhs_evaluations, stepper.rejected_steps, now,
                                        wall_time_s))
                        self.points = k + 1
                        self.t = t
                        if len(pending) == self.BLOCK_ROWS or now >= self._next_flush:
                            self._drain(stepper)
                            if now >= self._next_flush:
                                self.flush()
                        return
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
                    if self._source is not None:
                        self._take_source()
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
        with self._lock:
            self._drain()
            end = held.speed_hz_end
            wall = now - self._wall_last if wall_time_s is None else wall_time_s
            self._write_block(grid.t, grid.theta, held.speed_hz, math.nan if end is None else end,
                              np.concatenate([held.torque, held.ste]), held.ste_mode != "add",
                              held.speed_hz if end is None else end, grid.x, dte, force,
                              (grid.steps, grid.rhs_evaluations, grid.rejected_steps),
                              wall / k,
                              (now - self._wall_start) - wall * (k - 1 - np.arange(k)) / k)
            self._wall_last = now
            if now >= self._next_flush:
                self.flush()

    def _write_rows(self, rows, rejected_steps: int, ste_mode: str) -> None:
        """Log the points of an FMU's native step (``rows``, a
        :class:`~gearbox.transient.step_lane.LogRows`; the lock held, the kept points drained)
        as :meth:`record` logs each: the inputs held over each step, the outputs the host
        received (those of ``Stepper.outputs()``, bit for bit), the stepper's counters and each
        step's wall time. ``rejected_steps``: the stepper's (the lane rejects none)."""
        if len(rows.t):
            speed = rows.held[:, 0]
            self._write_block(rows.t, rows.theta, speed, math.nan, rows.held[:, 1:],
                              ste_mode != "add", speed, rows.x, rows.dte, rows.force,
                              (rows.steps, rows.rhs_evaluations, rejected_steps), rows.wall,
                              rows.clock - self._wall_start)
            self._wall_last = float(rows.clock[-1])

    def _write_block(self, t, theta, speed, speed_end, held, mode, speed_out, x, dte, force,
                     counters, wall, elapsed) -> None:
        """Write k points, one block per topic (the lock held, the kept points drained).

        t, theta : (k,) [s], [rad];  x : (k, 2 n_dof);  dte, force : (k, n_mesh)
        speed, speed_end, speed_out, mode : the inputs' speeds [Hz], the outputs' speed and
            the STE mode (1 replace), each (k,) or one value for every point
        held : (k, n_gears + n_mesh) or (n_gears + n_mesh,): torques [N m], then STEs [m]
        counters : (steps, rhs evaluations, rejected steps), each (k,) or one value
        wall, elapsed : [s] each point's wall time and the time since the log started
        """
        k = len(t)
        a, _, c, n, nm = self._slices
        if self._dt_ns is None:
            times = np.rint(t * 1e9).astype(np.int64)
        else:
            times = self._t0_ns + (self.points + np.arange(k, dtype=np.int64)) * self._dt_ns
            off = np.abs(t * 1e9 - times) > 0.5 + 1e-12 * times
            if off.any():
                i = int(np.argmax(off))
                self.points += i
                self._time_ns(float(t[i]))    # raises
        block = np.empty((k, c + 1))
        block[:, 0], block[:, 1], block[:, 2] = t, speed, speed_end
        block[:, a:c] = held
        block[:, c] = mode
        self._inputs.write_many(times, block)
        block = np.empty((k, 3 + n + 2 * nm))
        block[:, 0], block[:, 1], block[:, 2] = t, theta, speed_out
        block[:, 3:3 + n] = x[:, :n]
        block[:, 3 + n::2], block[:, 4 + n::2] = dte, force
        self._outputs.write_many(times, block)
        block = np.empty((k, 1 + 2 * n))
        block[:, 0], block[:, 1:] = t, x
        self._state.write_many(times, block)
        block = np.empty((k, len(STATS_FIELDS)))
        block[:, 0] = t
        block[:, 1], block[:, 2], block[:, 3] = counters
        block[:, 4], block[:, 5] = wall, elapsed
        self._stats.write_many(times, block)
        self.points += k
        self.t = float(t[-1])

    def set_source(self, source) -> None:
        """Points kept elsewhere (an FMU's native step): ``source()`` returns the next
        (rows, rejected_steps, ste_mode) of :meth:`_write_rows`, or None. Called with the lock
        held by the flush thread's deadline write and by :meth:`finish`, so that those points
        reach the file within the same flush interval as the points of :meth:`record`.
        None: no source."""
        self._source = source

    def drain_source(self) -> None:
        """Write what the source holds now (the points kept here first)."""
        with self._lock:
            self._drain()
            if self._source is not None:
                self._take_source()
            if _perf_counter() >= self._next_flush:
                self.flush()

    def _take_source(self) -> None:
        """Write what the source holds (the lock held, the kept points drained)."""
        got = self._source()
        if got is not None:
            self._write_rows(*got)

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
        # the per-point numbers in one conversion: t, theta, speed, the three counters (exact
        # in float64, as the stats block stores them) and the perf_counter readings
        scalars = np.array((cols[0], cols[1], cols[3], cols[8], cols[9], cols[10], cols[11]),
                           dtype=float)
        t = scalars[0]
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
        block[:, 0:3] = scalars[0:3].T
        block[:, 3:3 + n] = x[:, :n]
        if nm:
            dte, force = block[:, 3 + n::2], block[:, 4 + n::2]
            mesh = cols[5]
            if None not in mesh:             # every point derived (the usual block)
                derived = range(k)
                dte[:], force[:] = self._points.mesh_outputs(x, mesh, cols[7])
            else:
                derived = [i for i, m in enumerate(mesh) if m is not None]
                if derived:
                    dte[derived], force[derived] = self._points.mesh_outputs(
                        x[derived], [mesh[i] for i in derived], [cols[7][i] for i in derived])
            if derived:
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
        block[:, 0:4] = scalars[(0, 3, 4, 5), :].T
        # wall times from the perf_counter readings: the same float subtractions per point
        now = scalars[6]
        interval = block[:, 4]
        interval[0] = now[0] - self._wall_last
        np.subtract(now[1:], now[:-1], out=interval[1:])
        given = cols[12]
        if None not in given:                # every wall time given (the FMU's points)
            interval[:] = given
        else:
            for i, g in enumerate(given):
                if g is not None:
                    interval[i] = g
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
                if self._source is not None:
                    self._take_source()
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
