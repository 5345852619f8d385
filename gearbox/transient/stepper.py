"""Time integration of the LTV equations of motion, one communication step at a time.

One stepper contract (like scipy's ``OdeSolver``) serves scripts, the verification runs and the
FMU adapter. A :class:`Stepper` owns the time t [s], the state q, q' [m, rad, m/s, rad/s] (small
motions relative to the nominal rotation), the reference-gear angle theta [rad], a status and
counters; methods are picked by name from :data:`gearbox.transient.methods.METHODS`::

    stepper = create_stepper(system, method="fast")
    stepper.advance(1e-4, StepInputs(speed_hz=30.0))
    out = stepper.outputs()

:meth:`Stepper.advance` integrates the equations of motion (eq. 29)

    M q'' + C(theta) q' + K(theta) q = F_ste(theta) + Q(t),     theta' = 2 pi speed(t)

to a target time with the host inputs held over the interval (torque pulsation, STE input, a
speed constant or ramped linearly). theta is integrated exactly from the speed input, so
run-ups work; the coordinates stay relative to that nominal rotation, and the torque that
accelerates the nominal rotation is taken as supplied by the host (it is not an input). The
train's free rotation (null space of the mean stiffness) is integrated as it is: a torque
pulsation with a non-zero mean accelerates it.

The contract, as scipy's ``OdeSolver`` has it: this base class owns the state machine
(``"ready"``/``"failed"``), the input checks, the counters and the divergence guard; a method
implements one :meth:`Stepper._step_impl` that integrates one communication interval and
returns a :class:`StepReport`. The state at the current time is one immutable
:class:`StepPoint` (:attr:`Stepper.point`), which run logs read as it is, and
:meth:`Stepper.outputs_of` gives the outputs of many logged points at once.

The data passed in and out (:class:`~gearbox.transient.step_io.StepInputs` and their checks,
:class:`~gearbox.transient.step_io.StepOutputs` and their formula, the report, point and grid
types) is in :mod:`gearbox.transient.step_io`; the saved state
(:class:`~gearbox.transient.stepper_state.StepperState`, its exact bytes) in
:mod:`gearbox.transient.stepper_state`.

Methods (:mod:`gearbox.transient.methods`)
-------------------------------------------
``"fast"``  :class:`~gearbox.transient.exponential.ExponentialStepper`, exponential Lobatto
collocation (fixed internal step).
``"rk45"``, ``"dop853"``  :class:`~gearbox.transient.scipy_rk.ScipyRKStepper`, scipy's
adaptive Runge-Kutta driven segment by segment (the paper's verification method, eq. 39).

This module imports numpy only; scipy is imported when a scipy method is created.
"""
from __future__ import annotations

import itertools
import math
import struct

import numpy as np

from ..core.errors import SolverError, SpecError
from .integrators import CoefficientTable, mesh_rows
from .step_io import (GridPoints, StepInputs, StepOutputs, StepPoint, StepReport, checked_inputs,
                      frozen, input_fingerprint, mesh_outputs)
from .stepper_state import StepperState

# StepInputs and mesh_outputs (of gearbox.transient.step_io) stay importable from here: the
# FMU's source and scripts import them from this module
__all__ = ["Stepper", "StepInputs", "mesh_outputs"]

_new_tuple = tuple.__new__
_new_object = object.__new__
_frombuffer = np.frombuffer
_pack_double = struct.Struct("d").pack   # native float64, as numpy stores it
_INF = math.inf


class Stepper:
    """Base of every time integrator: state, inputs, checks, counters, state handling.

    Create one with :func:`gearbox.transient.methods.create_stepper`. A method subclasses this
    class, sets :attr:`default_options`, checks its own options in ``__init__`` and implements
    :meth:`_step_impl`; everything else is here.

    Attributes
    ----------
    t : float [s];  theta : float [rad];  q, qdot : ndarray (n_dof,) (read-only)
    point : StepPoint
        The whole state at t, immutable (t, theta, [q; q'], held inputs, mesh values).
    status : {"ready", "failed"}
    steps, rhs_evaluations, rejected_steps : int
        Internal steps taken, evaluations of the mesh functions (right-hand sides or collocation
        nodes), and rejected trial steps (adaptive methods), since creation or the last
        :meth:`reset`.
    last_step, next_step : float or None
        The method's last internal step size and the one it proposes next [s].
    """

    #: method options and their defaults; ``max_mesh_deflection`` [m] is the divergence guard
    default_options = {"max_mesh_deflection": 1e-2}

    def __init__(self, system, method, t0, theta0, q0, qdot0, options):
        self.system = system
        self.method = method
        self.options = options
        n = system.n_dof
        self.gear_names = tuple(system.gear_names)
        self.mesh_names = tuple(m.name for m in system.meshes)
        self.dof_names = tuple(system.dof_names)
        problems = []
        torque_dofs = []
        for i, g in enumerate(self.gear_names):
            name = f"{g}.theta_z"
            if name in self.dof_names:
                torque_dofs.append(self.dof_names.index(name))
            else:
                problems.append((f"system.gear_names[{i}]", "gear has no theta_z DOF for its "
                                 "torque input", g))
        for key in ("t0", "theta0"):
            v = {"t0": t0, "theta0": theta0}[key]
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                problems.append((key, "must be a finite number", v))
        x0 = []
        for key, v in (("q0", q0), ("qdot0", qdot0)):
            a = np.zeros(n) if v is None else np.asarray(v, dtype=float)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                problems.append((key, f"must be a finite array of shape ({n},)", v))
            x0.append(a)
        d = options.get("max_mesh_deflection")
        if not (isinstance(d, (int, float)) and d > 0):
            problems.append(("options.max_mesh_deflection", "must be a positive number [m]", d))
        if problems:
            raise SpecError(problems)
        self.torque_dofs = np.array(torque_dofs, dtype=np.int64)
        self._max_deflection = float(d)
        self.n_gears, self.n_mesh = len(self.gear_names), len(self.mesh_names)
        self.table = CoefficientTable(system.meshes)
        self._W, self._cd = mesh_rows(system)
        # [W q; W q'] in one product for the outputs
        n, r = system.n_dof, self._W.shape[0]
        self._n_dof = n
        self._W2 = np.zeros((2 * r, 2 * n))
        self._W2[:r, :n] = self._W2[r:, n:] = self._W
        self._W2.flags.writeable = False
        self._cd0 = self._cd[0::2].copy()
        self._cd0_float = float(self._cd0[0]) if self._cd0.size else 0.0
        self._end_array = (None, None)    # (mesh_values tuple, the same as an array)
        self._w_at = (None, None, None)   # (state x, W2 @ x, the same as a list)
        self._checked = (None, None, None)   # (raw inputs, checked copy, fingerprint): _check
        zero_inputs = StepInputs(0.0, frozen(np.zeros(self.n_gears)),
                                 frozen(np.zeros(self.n_mesh)))
        self._initial = StepperState(method, float(t0), float(theta0), frozen(x0[0]),
                                     frozen(x0[1]), "ready", 0, 0, 0, zero_inputs)
        self.set_state(self._initial)

    # public state ---------------------------------------------------------------------------
    @property
    def t(self) -> float:
        return self.point.t

    @property
    def theta(self) -> float:
        return self.point.theta

    @property
    def q(self) -> np.ndarray:
        return self.point.x[:self._n_dof]

    @property
    def qdot(self) -> np.ndarray:
        return self.point.x[self._n_dof:]

    @property
    def status(self) -> str:
        return self._status

    @property
    def inputs(self) -> StepInputs:
        """Inputs held over the last interval (zeros before the first advance)."""
        return self.point.inputs

    def get_state(self) -> StepperState:
        n, p = self._n_dof, self.point
        internal = {"last_step": self.last_step, "next_step": self.next_step}
        if p.mesh_values is not None:
            internal.update(end_values=p.mesh_values, end_theta=p.theta)
        internal = {k: v for k, v in internal.items() if v is not None}
        return StepperState(self.method, p.t, p.theta, frozen(p.x[:n]), frozen(p.x[n:]),
                            self._status, self.steps, self.rhs_evaluations,
                            self.rejected_steps, p.inputs, tuple(sorted(internal.items())),
                            self._message)

    def set_state(self, state: StepperState) -> None:
        """Restore a state of this method and system; clears a failure."""
        n = self._n_dof
        if not isinstance(state, StepperState):
            raise SpecError([("state", "must be a StepperState", type(state).__name__)])
        problems = []
        if state.method != self.method:
            problems.append(("state.method", f"must be {self.method!r}", state.method))
        if np.shape(state.q) != (n,) or np.shape(state.qdot) != (n,):
            problems.append(("state.q", f"q and qdot must have shape ({n},)",
                             (np.shape(state.q), np.shape(state.qdot))))
        for key in ("t", "theta"):
            v = getattr(state, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                problems.append((f"state.{key}", "must be a finite number", v))
        internal = dict(state.internal)
        values = internal.get("end_values")
        if values is not None and (not isinstance(values, tuple)
                                   or len(values) % max(self.n_mesh, 1)
                                   or not all(isinstance(v, float) and math.isfinite(v)
                                              for v in values)):
            problems.append(("state.internal.end_values", "must be a tuple of finite floats, "
                             "a whole number per mesh", values))
        for key in ("last_step", "next_step"):
            v = internal.get(key)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                problems.append((f"state.internal.{key}", "must be a positive finite number [s]",
                                 v))
        inputs = checked_inputs(state.inputs, self.gear_names, self.mesh_names, problems,
                                "state.inputs")
        if problems:
            raise SpecError(problems)
        x = np.concatenate([state.q, state.qdot]).astype(float)
        x.flags.writeable = False   # never changed in place: outputs share views of it
        theta = float(state.theta)
        if internal.get("end_theta") != theta:
            values = None           # evaluated at another angle: outputs() evaluates
        self.point = StepPoint(float(state.t), theta, x, inputs, values)
        self.steps, self.rhs_evaluations = state.steps, state.rhs_evaluations
        self.rejected_steps = state.rejected_steps
        self.last_step, self.next_step = internal.get("last_step"), internal.get("next_step")
        self._status, self._message = "ready", ""

    def adopt(self, point, inputs: StepInputs) -> None:
        """Take the point a :class:`~gearbox.transient.step_lane.StepLane` reached from this
        stepper's point (its steps are those :meth:`advance` would have made, bit for bit).

        Parameters
        ----------
        point : gearbox.transient.step_lane.LanePoint
            t [s], theta [rad], x (read-only), mesh values and [W q; W q'] at the point, and
            the counters there.
        inputs : StepInputs
            The inputs held over the lane's last step.
        """
        problems = []
        held = checked_inputs(inputs, self.gear_names, self.mesh_names, problems, "inputs")
        if problems:
            raise SpecError(problems)
        self._checked = (inputs, held, input_fingerprint(inputs))
        self.point = StepPoint(float(point.t), float(point.theta), point.x, held,
                               point.mesh_values)
        self._w_at = (point.x, point.mesh_w, point.mesh_w.tolist())
        self.steps, self.rhs_evaluations = point.steps, point.rhs_evaluations
        self.last_step = point.last_step

    def serialize(self) -> bytes:
        return self.get_state().to_bytes()

    def deserialize(self, data: bytes) -> StepperState:
        """Restore the state from :meth:`serialize` bytes; returns it."""
        state = StepperState.from_bytes(data)
        self.set_state(state)
        return state

    def reset(self) -> None:
        """Back to the initial state of :func:`~gearbox.transient.methods.create_stepper`
        (counters zero, status ready)."""
        self.set_state(self._initial)

    # stepping -------------------------------------------------------------------------------
    def _check(self, t_target, inputs) -> StepInputs:
        problems = []
        t = self.point.t
        try:
            t_target = float(t_target)
            ok = math.isfinite(t_target)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            problems.append(("t_target", "must be a finite number [s]", t_target))
        elif not t_target > t:
            problems.append(("t_target", f"must be greater than the current time t = "
                             f"{t!r} s (step {t_target - t!r} s)", t_target))
        if not problems and inputs is self._checked[0]:
            # the same inputs object as last time (an FMU holding its inputs): reuse the checked
            # copy only while the arrays still hold the checked values. A read-only array can be
            # a view of a mutable base that the host changes in place, so read-only is no
            # guarantee; comparing n_gears + n_mesh numbers is cheap (a few microseconds), and
            # equal values are finite and of the right length, as checked. Bytes, not
            # np.array_equal: ten times cheaper on the FMU's per-step path.
            _, checked, fingerprint = self._checked
            if input_fingerprint(inputs) == fingerprint:
                return checked
        raw = inputs
        inputs = checked_inputs(inputs, self.gear_names, self.mesh_names, problems, "inputs")
        if problems:
            raise SpecError(problems)
        self._checked = (raw, inputs, input_fingerprint(raw))
        return inputs

    def advance(self, t_target: float, inputs: StepInputs) -> None:
        """Integrate from t to ``t_target`` [s] with ``inputs`` held over the interval.

        Raises
        ------
        SpecError
            ``t_target <= t``, non-finite values, wrong input lengths; the state is unchanged.
        SolverError
            The solution diverged (parametric instability, excitation beyond the linear model)
            or the method failed; the state stays at t and the stepper refuses to step until
            :meth:`reset` or :meth:`set_state`.
        """
        if self._status != "ready":
            raise SolverError(f"stepper is in state {self._status!r} ({self._message}); call "
                              f"reset() or set_state() before advancing")
        p = self.point
        held = self._checked
        # the common case on an FMU's per-step path, checked without a call: a float target
        # after t (finite, as t is) and the same inputs object with the values checked last time
        # (see _check); anything else takes the full check
        if not (type(t_target) is float and p.t < t_target < _INF and inputs is held[0]
                and input_fingerprint(inputs) == held[2]):
            inputs = self._check(t_target, inputs)
            t_target = float(t_target)
        else:
            inputs = held[1]
        dt = t_target - p.t
        try:
            report = self._step_impl(p.t, t_target, p.x, p.theta, inputs)
        except SolverError as err:
            self._fail(str(err))
        x = report.x
        mesh_w = report.mesh_w
        # x . x is finite for a finite x below ~1e154 (one BLAS call, a third of x.sum()); an
        # overflow of a finite x takes the exact test, and the guard below catches such a state
        if not math.isfinite(x.dot(x)) and not np.isfinite(x).all():
            self._fail(f"state became non-finite between t = {p.t!r} s and {t_target!r} s")
        if self.n_mesh:
            # [W q; W q'] once: the divergence guard here, the outputs at this point later (as
            # a list too: outputs() of one mesh reads Python floats)
            # ndarray.dot: the same gemv as the @ operator (the same bits as outputs_of's
            # stacked product, tests/test_stepper_kernel.py), at half its dispatch cost
            w = self._W2.dot(x) if mesh_w is None else mesh_w
            wl = w.tolist()
            self._w_at = (x, w, wl)
            # the largest |w0 q| with Python floats: a numpy reduction of a few elements costs
            # more than the rest of the guard (x is finite here, so no NaN)
            if max(map(abs, wl[0:2 * self.n_mesh:2])) > self._max_deflection:
                defl = np.abs(w[0:2 * self.n_mesh:2])
                k = int(np.argmax(defl))
                self._fail(f"solution diverged: mesh {self.mesh_names[k]!r} deflection "
                           f"|w0 q| = {defl[k]:.3e} m exceeds max_mesh_deflection = "
                           f"{self.options['max_mesh_deflection']:.3e} m at t = {t_target!r} s "
                           f"(parametric instability or an excitation beyond the linear model)")
        if x.flags.writeable:                # the kernel's x is read-only already
            x.flags.writeable = False
        # theta: exact integral of the linear speed ramp (trapezoid rule is exact for it)
        end = inputs.speed_hz_end
        theta = p.theta + math.pi * dt * (inputs.speed_hz
                                          + (inputs.speed_hz if end is None else end))
        # tuple.__new__ directly: the named tuple's own __new__ is a Python call (FMU hot path)
        self.point = _new_tuple(StepPoint, (t_target, theta, x, inputs, report.mesh_values))
        self.steps += report.steps
        self.rhs_evaluations += report.rhs_evaluations
        self.rejected_steps += report.rejected_steps
        if report.last_step is not None:
            self.last_step = report.last_step
        if report.next_step is not None:
            self.next_step = report.next_step

    def advance_grid(self, t_targets, inputs: StepInputs) -> GridPoints:
        """:meth:`advance` to each of the increasing times ``t_targets`` [s] in turn, with the
        same ``inputs`` held over every interval; the points of the grid.

        The same states, bit for bit, as calling :meth:`advance` once per target (a method may
        take the whole grid in one pass: ``"fast"`` with its compiled kernel does). On a
        failure the stepper stays at the last good point and the SolverError carries the
        points reached before it as ``err.grid`` (a GridPoints, possibly empty).
        """
        targets = np.asarray(t_targets, dtype=float).reshape(-1)
        rows = []
        try:
            for tk in targets.tolist():
                self.advance(tk, inputs)
                p = self.point
                rows.append((p.t, p.theta, p.x, p.mesh_values, self.steps,
                             self.rhs_evaluations, self.rejected_steps))
        except SolverError as err:
            err.grid = self._grid(rows, self.point.inputs)
            raise
        return self._grid(rows, self.point.inputs)

    def _grid(self, rows, inputs) -> GridPoints:
        n2 = 2 * self._n_dof
        if not rows:
            e = np.zeros(0)
            return GridPoints(e, e, np.zeros((0, n2)), [], e.astype(np.int64),
                              e.astype(np.int64), e.astype(np.int64), inputs)
        t, theta, x, mesh, st, rhs, rej = zip(*rows)
        return GridPoints(np.array(t), np.array(theta), np.array(x).reshape(-1, n2),
                          None if any(m is None for m in mesh) else list(mesh),
                          np.array(st), np.array(rhs), np.array(rej), inputs)

    def _mesh_w(self, x: np.ndarray) -> np.ndarray:
        """[W q; W q'] of the states x (k, 2 n_dof), shape (k, 4 n_mesh), as :meth:`advance`
        forms it for one state: one gemv per point (a matrix-matrix product rounds otherwise).
        A method whose steps form it otherwise (a compiled kernel) overrides this."""
        return np.matmul(self._W2, x[:, :, None])[:, :, 0]

    def _fail(self, message: str):
        self._status, self._message = "failed", message
        raise SolverError(f"{self.method}: {message}; the stepper refuses further steps until "
                          f"reset() or set_state()")

    def _step_impl(self, t0: float, t1: float, x: np.ndarray, theta0: float,
                   inputs: StepInputs) -> StepReport:
        """Integrate one communication interval [t0, t1] [s] from the state x at the angle
        theta0 [rad] with the checked ``inputs`` held; no side effects on the public state
        (caches of the method's own are fine). Raise SolverError when the method fails."""
        raise NotImplementedError

    # outputs --------------------------------------------------------------------------------
    def outputs(self) -> StepOutputs:
        """Displacements, velocities, dynamic transmission error and mesh force at t."""
        n, p = self._n_dof, self.point
        x = p.x
        # mesh functions at t: those the method evaluated at the end of its last interval
        # (part of the state, so outputs after set_state are bit-identical), else evaluated
        vals = p.mesh_values
        w_at = self._w_at                     # [W q; W q'], formed by advance for this x
        if vals is not None and self.n_mesh == 1 and w_at[0] is x:
            # one mesh (the common pair): mesh_outputs' formula on Python floats, the same
            # operations in the same order, so the same bits, without a dozen numpy calls
            w0, w1, w0d, w1d = w_at[2]
            a0, a1 = vals[0], vals[1]
            e = p.inputs.ste.item() + (vals[3] if p.inputs.ste_mode == "add" else 0.0)
            d = w0 - e
            f = a0 * d + a1 * w1 + self._cd0_float * (a0 * w0d + a1 * w1d)
            # read-only arrays of one float from their bytes (a third of the cost of an array
            # made read-only afterwards; bytes cannot be written)
            dte, force = _frombuffer(_pack_double(d)), _frombuffer(_pack_double(f))
            # the frozen dataclass filled without its __init__ (seven object.__setattr__ calls):
            # the same fields, the same object
            out = _new_object(StepOutputs)
            out.__dict__.update(t=p.t, theta=p.theta, speed_hz=p.inputs.end_speed_hz,
                                displacement=x[:n], velocity=x[n:], transmission_error=dte,
                                mesh_force=force)
            return out
        if vals is None:
            vals = self.table.values(p.theta)
        else:
            held = self._end_array           # the tuple's array form, converted once
            if held[0] is not vals:
                held = self._end_array = (vals, np.array(vals, dtype=float).reshape(self.n_mesh, -1))
            vals = held[1]
        w = w_at[1] if w_at[0] is x else self._mesh_w(x[None, :])[0]
        dte, force = mesh_outputs(w, vals, p.inputs.ste, p.inputs.ste_mode == "add", self._cd0)
        dte.flags.writeable = force.flags.writeable = False
        # x is read-only and never changed in place, so its views are safe to hand out
        return StepOutputs(p.t, p.theta, p.inputs.end_speed_hz, x[:n], x[n:], dte, force)

    def outputs_of(self, x: np.ndarray, mesh_values, held) -> tuple[np.ndarray, np.ndarray]:
        """Dynamic transmission error and mesh force of many points, bit for bit as
        :meth:`outputs` computes them at each (the run log derives its blocks with it).

        Parameters
        ----------
        x : ndarray (k, 2 n_dof)
            [q, q'] of each point [m, rad, m/s, rad/s].
        mesh_values : sequence of k tuples
            :attr:`StepPoint.mesh_values` of each point (none may be None).
        held : sequence of k StepInputs
            :attr:`StepPoint.inputs` of each point (its STE input and mode).

        Returns
        -------
        dte, force : ndarray (k, n_mesh)
            [m], [N].
        """
        k = len(mesh_values)
        # the same floats; fromiter reads the tuples ~1.3 x faster than np.array
        vals = np.fromiter(itertools.chain.from_iterable(mesh_values), float).reshape(
            k, self.n_mesh, -1)
        w = self._mesh_w(x)
        first = held[0]
        if all(h is first for h in held):
            return mesh_outputs(w, vals, first.ste, first.ste_mode == "add", self._cd0)
        ste = np.array([h.ste for h in held])
        add = np.array([h.ste_mode == "add" for h in held])[:, None]
        return mesh_outputs(w, vals, ste, add, self._cd0)
