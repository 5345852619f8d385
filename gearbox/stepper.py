"""Time integration of the LTV equations of motion, one communication step at a time.

One stepper contract (like scipy's ``OdeSolver``) serves scripts, the verification runs and the
FMU adapter. A :class:`Stepper` owns the time t [s], the state q, q' [m, rad, m/s, rad/s] (small
motions relative to the nominal rotation), the reference-gear angle theta [rad], a status and
counters; methods are picked by name::

    stepper = Stepper.create(system, method="fast")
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

Methods
-------
``"fast"``  :class:`ExponentialStepper`, exponential Lobatto collocation (fixed internal step).
``"rk45"``, ``"dop853"``  :class:`ScipyRKStepper`, scipy's adaptive Runge-Kutta driven segment
by segment (the paper's verification method, eq. 39).

This module imports numpy only; scipy is imported when a scipy method is created.
"""
from __future__ import annotations

import json
import math
import struct
from collections import OrderedDict
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import Problem, SolverError, SpecError
from .integrators import (CoefficientTable, CollocationMatrices, ModalModel, SubstepMaps,
                          lobatto_nodes, ltv_rhs, mesh_rows)


# ---------------------------------------------------------------------------------------------
# data passed in and out
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StepInputs:
    """Host inputs, held over one :meth:`Stepper.advance` interval.

    Attributes
    ----------
    speed_hz : float
        Reference-gear speed at the start of the interval [rev/s].
    torque : ndarray (n_gears,), optional
        Torque pulsation on each gear about its shaft axis z, the generalized force on the gear's
        ``theta_z`` DOF [N m]; gear order of ``system.gear_names``. Default zeros.
    ste : ndarray (n_mesh,), optional
        Input STE along each mesh's line of action [m]; positive compresses. Default zeros.
    ste_mode : {"add", "replace"}
        ``"add"``: e = e_model(theta) + ste; ``"replace"``: e = ste.
    speed_hz_end : float, optional
        Speed at the end of the interval [rev/s]; the speed is then a linear ramp.
    """

    speed_hz: float
    torque: np.ndarray | None = None
    ste: np.ndarray | None = None
    ste_mode: str = "add"
    speed_hz_end: float | None = None

    @property
    def end_speed_hz(self) -> float:
        return self.speed_hz if self.speed_hz_end is None else self.speed_hz_end


@dataclass(frozen=True)
class StepOutputs:
    """Response at the stepper's current time.

    Attributes
    ----------
    t : float  [s];  theta : float  [rad];  speed_hz : float  [rev/s]
    displacement, velocity : ndarray (n_dof,)
        q and q' in ``dof_names`` order [m, rad, m/s, rad/s].
    transmission_error : ndarray (n_mesh,)
        Dynamic transmission error w0 q - e at the contact-line centre [m].
    mesh_force : ndarray (n_mesh,)
        Dynamic mesh force a0 (w0 q - e) + a1 w1 q + c_d (a0 w0 q' + a1 w1 q') [N].
    """

    t: float
    theta: float
    speed_hz: float
    displacement: np.ndarray
    velocity: np.ndarray
    transmission_error: np.ndarray
    mesh_force: np.ndarray


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class StepperState:
    """Deep, immutable copy of everything a stepper's future depends on (FMI state handling).

    ``internal`` holds method-specific scalars (e.g. the step size proposed for the next step).
    """

    method: str
    t: float
    theta: float
    q: np.ndarray
    qdot: np.ndarray
    status: str
    steps: int
    rhs_evaluations: int
    rejected_steps: int
    inputs: StepInputs
    internal: tuple = ()
    message: str = ""

    _MAGIC = b"GEARBOX-STEPPER\x00"
    _VERSION = 1

    def to_bytes(self) -> bytes:
        """Self-describing binary form: magic, JSON header, raw float64 arrays (exact)."""
        inp = self.inputs
        header = {"version": self._VERSION, "method": self.method, "t": self.t,
                  "theta": self.theta, "status": self.status, "steps": self.steps,
                  "rhs_evaluations": self.rhs_evaluations, "rejected_steps": self.rejected_steps,
                  "internal": [list(kv) for kv in self.internal], "message": self.message,
                  "speed_hz": inp.speed_hz, "speed_hz_end": inp.speed_hz_end,
                  "ste_mode": inp.ste_mode, "n_dof": int(self.q.size),
                  "n_torque": int(inp.torque.size), "n_ste": int(inp.ste.size)}
        text = json.dumps(header).encode("utf-8")
        arrays = np.concatenate([self.q, self.qdot, inp.torque, inp.ste]).astype("<f8")
        return self._MAGIC + struct.pack("<I", len(text)) + text + arrays.tobytes()

    @classmethod
    def from_bytes(cls, data: bytes) -> "StepperState":
        data = bytes(data)
        m = len(cls._MAGIC)
        if data[:m] != cls._MAGIC or len(data) < m + 4:
            raise SpecError([("state", "must be bytes made by Stepper.serialize()",
                             data[:m])])
        (length,) = struct.unpack("<I", data[m:m + 4])
        try:
            h = json.loads(data[m + 4:m + 4 + length].decode("utf-8"))
            arr = np.frombuffer(data[m + 4 + length:], dtype="<f8").astype(float)
            n, g, k = h["n_dof"], h["n_torque"], h["n_ste"]
            if h["version"] != cls._VERSION or arr.size != 2 * n + g + k:
                raise ValueError
        except (ValueError, KeyError, UnicodeDecodeError):
            raise SpecError([("state", "corrupt or incompatible serialized stepper state",
                             f"{len(data)} bytes")]) from None
        inputs = StepInputs(h["speed_hz"], _frozen(arr[2 * n:2 * n + g]),
                            _frozen(arr[2 * n + g:]), h["ste_mode"], h["speed_hz_end"])
        return cls(h["method"], h["t"], h["theta"], _frozen(arr[:n]), _frozen(arr[n:2 * n]),
                   h["status"], h["steps"], h["rhs_evaluations"], h["rejected_steps"], inputs,
                   tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in h["internal"]),
                   h["message"])


def mesh_outputs(w, vals, ste, add, cd):
    """Dynamic transmission error and mesh force from the mesh deflections (the one formula).

        dte = w0 q - e,     force = a0 dte + a1 w1 q + c_d (a0 w0 q' + a1 w1 q')

    Element-wise only, so a stack of points gives the same bits as one point at a time (the
    run log derives its blocks with it, :mod:`gearbox.logpoints`).

    Parameters
    ----------
    w : ndarray (..., 4 n_mesh)
        [W q; W q'] with W's rows w0, w1 interleaved per mesh [m, m/s].
    vals : ndarray (..., n_mesh, >= 4)
        Mesh functions a0, a1, a2, e at the point [N/m, N, N m, m].
    ste : ndarray (..., n_mesh)
        Input STE [m].
    add : bool or ndarray (..., 1) of bool
        True: e = input + model STE ("add"); False: the input alone ("replace").
    cd : ndarray (n_mesh,)
        c_d of each mesh [s].
    """
    r = 2 * vals.shape[-2]
    if add is True:
        e = ste + vals[..., 3]
    elif add is False:
        e = ste + 0.0
    else:
        e = np.where(add, ste + vals[..., 3], ste + 0.0)
    a0, a1 = vals[..., 0], vals[..., 1]
    dte = w[..., 0:r:2] - e
    force = a0 * dte + a1 * w[..., 1:r:2] + cd * (a0 * w[..., r::2] + a1 * w[..., r + 1::2])
    return dte, force


# ---------------------------------------------------------------------------------------------
# the contract
# ---------------------------------------------------------------------------------------------
class Stepper:
    """Base of every time integrator: state, inputs, checks, state handling.

    Use :meth:`create`; subclasses implement ``_integrate`` (one communication interval) and
    may keep method-internal scalars in ``self._internal``.

    Attributes
    ----------
    t : float [s];  theta : float [rad];  q, qdot : ndarray (n_dof,) (read-only copies)
    status : {"ready", "failed"}
    steps, rhs_evaluations, rejected_steps : int
        Internal steps taken, evaluations of the mesh functions (right-hand sides or collocation
        nodes), and rejected trial steps (adaptive methods), since creation or the last
        :meth:`reset`.
    """

    registry: dict = {}
    name = ""
    #: method options and their defaults; ``max_mesh_deflection`` [m] is the divergence guard
    default_options = {"max_mesh_deflection": 1e-2}

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        for alias in getattr(cls, "names", ()):
            Stepper.registry[alias] = cls

    @classmethod
    def create(cls, system, method: str = "fast", *, t0: float = 0.0, theta0: float = 0.0,
               q0=None, qdot0=None, **options) -> "Stepper":
        """Stepper of ``method`` for ``system`` (an :class:`~gearbox.system.LTVSystem`).

        Parameters
        ----------
        method : str
            A key of :attr:`registry`: ``"fast"``, ``"rk45"``, ``"dop853"``.
        t0 : float  [s];  theta0 : float  [rad]
        q0, qdot0 : array (n_dof,), optional
            Initial state (default at rest) [m, rad, m/s, rad/s].
        **options
            Method options, see each class's ``default_options``.
        """
        if method not in cls.registry:
            raise SpecError([("method", f"must be one of {sorted(cls.registry)}", method)])
        klass = cls.registry[method]
        unknown = sorted(set(options) - set(klass.default_options))
        if unknown:
            raise SpecError([(f"options.{k}", f"unknown option of method {method!r}; known: "
                              f"{sorted(klass.default_options)}", options[k]) for k in unknown])
        return klass(system, method, t0, theta0, q0, qdot0, {**klass.default_options, **options})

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
        self.n_gears, self.n_mesh = len(self.gear_names), len(self.mesh_names)
        self.table = CoefficientTable(system.meshes)
        self._W, self._cd = mesh_rows(system)
        # [W q; W q'] in one product for the outputs
        n, r = system.n_dof, self._W.shape[0]
        self._n_dof = n
        self._W2 = np.zeros((2 * r, 2 * n))
        self._W2[:r, :n] = self._W2[r:, n:] = self._W
        self._cd0 = self._cd[0::2].copy()
        self._end_array = (None, None)    # (end_values tuple, the same as an array)
        self._w_at = (None, None)         # (state x, W2 @ x)
        self._internal = {}
        self._checked = (None, None)      # (raw inputs, their checked copy), see _check
        zero_inputs = StepInputs(0.0, _frozen(np.zeros(self.n_gears)),
                                 _frozen(np.zeros(self.n_mesh)))
        self._initial = StepperState(method, float(t0), float(theta0), _frozen(x0[0]),
                                     _frozen(x0[1]), "ready", 0, 0, 0, zero_inputs)
        self.set_state(self._initial)

    # public state ---------------------------------------------------------------------------
    @property
    def t(self) -> float:
        return self._t

    @property
    def theta(self) -> float:
        return self._theta

    @property
    def q(self) -> np.ndarray:
        return _frozen(self._x[:self.system.n_dof])

    @property
    def qdot(self) -> np.ndarray:
        return _frozen(self._x[self.system.n_dof:])

    @property
    def status(self) -> str:
        return self._status

    @property
    def inputs(self) -> StepInputs:
        """Inputs held over the last interval (zeros before the first advance)."""
        return self._inputs

    def get_state(self) -> StepperState:
        n = self.system.n_dof
        return StepperState(self.method, self._t, self._theta, _frozen(self._x[:n]),
                            _frozen(self._x[n:]), self._status, self.steps,
                            self.rhs_evaluations, self.rejected_steps, self._inputs,
                            tuple(sorted(self._internal.items())), self._message)

    def set_state(self, state: StepperState) -> None:
        """Restore a state of this method and system; clears a failure."""
        n = self.system.n_dof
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
        inputs = self._normalized(state.inputs, problems, "state.inputs")
        if problems:
            raise SpecError(problems)
        self._t, self._theta = float(state.t), float(state.theta)
        self._x = np.concatenate([state.q, state.qdot]).astype(float)
        self._x.flags.writeable = False   # never changed in place: outputs share views of it
        self.steps, self.rhs_evaluations = state.steps, state.rhs_evaluations
        self.rejected_steps = state.rejected_steps
        self._inputs = inputs
        self._internal = dict(state.internal)
        self._status, self._message = "ready", ""

    def serialize(self) -> bytes:
        return self.get_state().to_bytes()

    def deserialize(self, data: bytes) -> StepperState:
        """Restore the state from :meth:`serialize` bytes; returns it."""
        state = StepperState.from_bytes(data)
        self.set_state(state)
        return state

    def reset(self) -> None:
        """Back to the initial state of :meth:`create` (counters zero, status ready)."""
        self.set_state(self._initial)

    # stepping -------------------------------------------------------------------------------
    def _check(self, t_target, inputs) -> StepInputs:
        problems = []
        try:
            t_target = float(t_target)
            ok = math.isfinite(t_target)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            problems.append(("t_target", "must be a finite number [s]", t_target))
        elif not t_target > self._t:
            problems.append(("t_target", f"must be greater than the current time t = "
                             f"{self._t!r} s (step {t_target - self._t!r} s)", t_target))
        if not problems and inputs is self._checked[0]:
            # the same frozen inputs as last time (an FMU holding its inputs): already checked;
            # only safe because the check cached them only when their arrays are read-only
            return self._checked[1]
        raw = inputs
        inputs = self._normalized(inputs, problems, "inputs")
        if problems:
            raise SpecError(problems)
        if all(a is None or (isinstance(a, np.ndarray) and not a.flags.writeable)
               for a in (raw.torque, raw.ste)):
            self._checked = (raw, inputs)
        return inputs

    def _normalized(self, inputs, problems: list, path: str) -> StepInputs | None:
        """Checked copy of ``inputs`` with read-only float arrays of the right lengths;
        appends (path, rule, value) findings to ``problems``."""
        if not isinstance(inputs, StepInputs):
            problems.append((path, "must be a StepInputs", type(inputs).__name__))
            return None
        for key in ("speed_hz", "speed_hz_end"):
            v = getattr(inputs, key)
            if v is None and key == "speed_hz_end":
                continue
            if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v)):
                problems.append((f"{path}.{key}", "must be a finite number [rev/s]", v))
        arrays = {}
        for key, n in (("torque", self.n_gears), ("ste", self.n_mesh)):
            v = getattr(inputs, key)
            a = np.zeros(n) if v is None else np.array(v, dtype=float).reshape(-1)
            if a.shape != (n,):
                names = self.gear_names if key == "torque" else self.mesh_names
                problems.append((f"{path}.{key}", f"must have length {n} "
                                 f"({'gears' if key == 'torque' else 'meshes'}: "
                                 f"{', '.join(names)})", v))
            elif not np.isfinite(a).all():
                problems.append((f"{path}.{key}", "must be finite", v))
            a.flags.writeable = False
            arrays[key] = a
        if inputs.ste_mode not in ("add", "replace"):
            problems.append((f"{path}.ste_mode", "must be 'add' or 'replace'", inputs.ste_mode))
        return StepInputs(float(inputs.speed_hz), arrays["torque"], arrays["ste"],
                          inputs.ste_mode,
                          None if inputs.speed_hz_end is None else float(inputs.speed_hz_end))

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
        inputs = self._check(t_target, inputs)
        t_target = float(t_target)
        dt = t_target - self._t
        try:
            x, steps, nrhs, nrej, internal = self._integrate(self._t, t_target, self._x,
                                                             self._theta, inputs)
        except SolverError as err:
            self._fail(str(err))
        if not math.isfinite(x.sum()):
            self._fail(f"state became non-finite between t = {self._t!r} s and {t_target!r} s")
        if self.n_mesh:
            # [W q; W q'] once: the divergence guard here, the outputs at this point later
            w = self._W2 @ x
            self._w_at = (x, w)
            defl = np.abs(w[0:2 * self.n_mesh:2])
            if defl.max() > self.options["max_mesh_deflection"]:
                k = int(np.argmax(defl))
                self._fail(f"solution diverged: mesh {self.mesh_names[k]!r} deflection "
                           f"|w0 q| = {defl[k]:.3e} m exceeds max_mesh_deflection = "
                           f"{self.options['max_mesh_deflection']:.3e} m at t = {t_target!r} s "
                           f"(parametric instability or an excitation beyond the linear model)")
        # theta: exact integral of the linear speed ramp (trapezoid rule is exact for it)
        self._theta = self._theta + math.pi * dt * (inputs.speed_hz + inputs.end_speed_hz)
        x.flags.writeable = False
        self._t, self._x, self._inputs = t_target, x, inputs
        internal["end_theta"] = self._theta if internal.get("end_values") is not None else None
        self.steps += steps
        self.rhs_evaluations += nrhs
        self.rejected_steps += nrej
        self._internal.update(internal)

    def _fail(self, message: str):
        self._status, self._message = "failed", message
        raise SolverError(f"{self.method}: {message}; the stepper refuses further steps until "
                          f"reset() or set_state()")

    def _integrate(self, t0, t1, x, theta0, inputs):
        """Return (x(t1), steps, rhs evaluations, rejected steps, internal dict); no side
        effects on the public state."""
        raise NotImplementedError

    # outputs --------------------------------------------------------------------------------
    def outputs(self) -> StepOutputs:
        """Displacements, velocities, dynamic transmission error and mesh force at t."""
        n, x = self._n_dof, self._x
        # mesh functions at t: those the method evaluated at the end of its last interval
        # (part of the state, so outputs after set_state are bit-identical), else evaluated
        internal = self._internal
        vals = internal.get("end_values")
        if vals is None or internal.get("end_theta") != self._theta:
            vals = self.table.values(self._theta)
        else:
            held = self._end_array           # the tuple's array form, converted once
            if held[0] is not vals:
                held = self._end_array = (vals, np.array(vals, dtype=float).reshape(self.n_mesh, -1))
            vals = held[1]
        w_at = self._w_at                     # [W q; W q'], formed by advance for this x
        w = w_at[1] if w_at[0] is x else self._W2 @ x
        dte, force = mesh_outputs(w, vals, self._inputs.ste, self._inputs.ste_mode == "add",
                                  self._cd0)
        dte.flags.writeable = force.flags.writeable = False
        # x is read-only and never changed in place, so its views are safe to hand out
        return StepOutputs(self._t, self._theta, self._inputs.end_speed_hz, x[:n], x[n:],
                           dte, force)


# ---------------------------------------------------------------------------------------------
# "fast": exponential Lobatto collocation on the low-rank variation
# ---------------------------------------------------------------------------------------------
class ExponentialStepper(Stepper):
    """Fixed-step exponential collocation: exact mean system, collocated low-rank variation.

    Why this method. Configuration 1 has modes up to 7.7 kHz and light mesh damping; explicit
    Runge-Kutta needs h < ~6e-6 s there, too many Python-level steps for real time. But the
    stiff part is time-invariant: split the equations of motion (eq. 29) as

        x' = A x + B u(t) + B_t tau,     u_m = -dS_m(theta) (W_m q + c_d W_m q') + S_m [e_m; 0]

    with A the mean system (eq. 30 plus mean mesh damping), dS_m = S_m - mean(S_m) the rank-2
    variation of mesh m, and tau the held torque. A, and so every mode, is integrated exactly
    by matrix exponentials; only u, whose size is 2 per mesh, is approximated: by its
    interpolation polynomial through s Gauss-Lobatto nodes of each sub-step (exponential
    collocation, Hochbruck & Ostermann, Acta Numerica 19, 2010, §2.3). The stage equations are
    implicit, which keeps the method stable for a large stiffness variation and heavy mesh
    damping of the rocking modes (c_d = 1e-4 s gives zeta ~ 1 there), and because the system
    is linear they are one small dense solve of size (s-1) * 2 n_mesh. Each sub-step is then an
    affine map x -> T_j x + b_j whose matrices depend only on theta at the nodes, known in
    advance from the speed input: all sub-steps of an interval are built with batched numpy
    and the sequential part is one (2n x 2n) matrix-vector product per sub-step. Classical
    orders 2 (nodes 0, 1), 4 (0, 1/2, 1), 6 (Lobatto 4-point); the order is verified by test.
    The held torque is integrated exactly (phi_1). Exact for LTI systems at any step.

    Internal step: the interval is split into ``ceil(dt / max_step)`` equal sub-steps, so a
    fixed communication step gives one cached set of matrices (keyed by h rounded, see
    :meth:`matrix_key`), and advancing over a grid of whole multiples of ``max_step`` gives the
    same sub-steps however the grid is cut into communication steps.

    Options
    -------
    order : {2, 4, 6}, default 6
    max_step : float, default 1e-4 s
        Largest sub-step.
    max_phase_step : float, default 2.5 rad
        Largest phase advance per sub-step of the highest harmonic of the mesh functions at the
        current speed. The error is governed by how fast u varies (mesh harmonics times the
        response), not by the natural frequencies, which are integrated exactly.
    max_mesh_deflection : float [m], divergence guard.
    """

    names = ("fast",)
    default_options = {"order": 6, "max_step": 1e-4, "max_phase_step": 2.5,
                       "max_mesh_deflection": 1e-2}
    _CACHE_SIZE = 16
    _CHUNK = 256
    _DIRECT = 2          # up to this many sub-steps per interval: SubstepMaps.step each

    def __init__(self, system, method, t0, theta0, q0, qdot0, options):
        problems = []
        if options["order"] not in (2, 4, 6):
            problems.append(("options.order", "must be 2, 4 or 6", options["order"]))
        for key in ("max_step", "max_phase_step"):
            h = options[key]
            if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
                problems.append((f"options.{key}", "must be a positive finite number", h))
        if problems:
            raise SpecError(problems)
        super().__init__(system, method, t0, theta0, q0, qdot0, options)
        self.nodes = lobatto_nodes(options["order"])
        self.model = ModalModel(system, self.torque_dofs)
        self._cache = OrderedDict()
        self._tau_cache = {}
        self._last_maps = (None, None, None)    # (h, ulp(t_end), SubstepMaps) of the last lookup
        self._phase_cache = {}      # (2 pi speed, n_sub, h) -> CoefficientTable.phase_factors
        # highest harmonic of the mesh functions [rad of phase per rad of theta]
        self._rate = self.table.max_rate()

    def substeps(self, dt: float, speed_hz: float, speed_hz_end: float | None = None,
                 t_end: float = 0.0) -> int:
        """Number of equal sub-steps for an interval dt [s] at the given speed(s) [rev/s]:
        h <= max_step and h * (highest mesh-function harmonic [rad/s]) <= max_phase_step.

        ``t_end`` [s], the time at the end of the interval: dt = t_end - t carries the rounding
        of both times (a few ulp(t_end)), so an interval meant to be a whole number of sub-steps
        can come out longer by that much; this slack adds no sub-step (without it, a host
        stepping 1e-4 s at t > ~0.5 s got two sub-steps on about half of its steps).
        """
        f = max(abs(speed_hz), abs(speed_hz if speed_hz_end is None else speed_hz_end))
        h = self.options["max_step"]
        if f * self._rate > 0:
            h = min(h, self.options["max_phase_step"] / (2.0 * math.pi * f * self._rate))
        slack = 1e-12 * dt + 4.0 * math.ulp(abs(t_end))
        return max(1, math.ceil((dt - slack) / h))

    @staticmethod
    def matrix_key(h: float, t_end: float = 0.0) -> float:
        """The sub-step size the matrices are built for: h rounded to 12 significant digits,
        fewer when the rounding of times near ``t_end`` [s] (8 ulp) is larger than that, so
        that a fixed communication step keeps one set of matrices over a long run."""
        rel = 8.0 * math.ulp(abs(t_end)) / h if h > 0 else 0.0
        digits = 12 if rel <= 1e-12 else max(6, min(12, int(-math.log10(rel))))
        return float(f"{h:.{digits}g}")

    def _matrices(self, h: float, t_end: float = 0.0) -> SubstepMaps:
        last = self._last_maps            # the same h as last step (a fixed communication step)
        if last[0] == h and last[1] == math.ulp(abs(t_end)):
            return last[2]
        key = self.matrix_key(h, t_end)
        maps = self._cache.get(key)
        if maps is None:
            mats = CollocationMatrices(self.model, key, self.nodes)
            maps = (SubstepMaps(mats, self.model.Cz, self.n_mesh, self.table.means)
                    if self.n_mesh else mats)
            self._cache[key] = maps
            if len(self._cache) > self._CACHE_SIZE:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(key)
        self._last_maps = (h, math.ulp(abs(t_end)), maps)
        return maps

    def _node_times(self, n_sub: int, hs: float) -> np.ndarray:
        """Times of the collocation nodes after the interval start, shape (n_sub, s) [s]."""
        key = (n_sub, hs)
        tau = self._tau_cache.get(key)
        if tau is None:
            if len(self._tau_cache) > 64:
                self._tau_cache.clear()
            tau = self._tau_cache[key] = (np.arange(n_sub)[:, None] + self.nodes[None, :]) * hs
        return tau

    def _integrate(self, t0, t1, x, theta0, inputs):
        dt = t1 - t0
        n_sub = self.substeps(dt, inputs.speed_hz, inputs.speed_hz_end, t1)
        hs = dt / n_sub
        maps = self._matrices(hs, t1)
        s = self.nodes.size
        if self.n_mesh == 0:
            bt = maps.Ht @ inputs.torque
            for _ in range(n_sub):
                x = maps.E @ x + bt
            return x, n_sub, 0, 0, {"last_step": hs, "end_values": None}
        theta_mod = theta0 % self.table.period_rad
        a = 2.0 * math.pi * inputs.speed_hz
        c = math.pi * (inputs.end_speed_hz - inputs.speed_hz) / dt
        if n_sub <= self._DIRECT:
            # the common case (one or two sub-steps per communication step): each sub-step
            # applied to the state directly, without forming its 2n x 2n matrix
            # nodes at the sub-step the matrices were built for (maps.h, hs rounded by
            # matrix_key): hs carries the rounding of the communication times, so keying on it
            # would recompute the node factors for each of its last-bit variants
            tau = self._node_times(n_sub, maps.h)
            if c == 0.0:
                # constant speed: the nodes' phase offsets a * tau recur every step, so their
                # factors exp(i nu a tau) are kept and the harmonics are evaluated at one angle
                key = (a, n_sub, maps.h)
                factors = self._phase_cache.get(key)
                if factors is None:
                    if len(self._phase_cache) >= 8:
                        self._phase_cache.clear()
                    factors = self._phase_cache[key] = self.table.phase_factors(a * tau)
                vals = self.table.values_shifted(theta_mod, factors)
            else:
                vals = self.table.values(theta_mod + tau * (a + c * tau))
            ste, torque, mode = inputs.ste, inputs.torque, inputs.ste_mode
            for k in range(n_sub):
                x = maps.step(x, vals[k], ste, torque, mode)
            return x, n_sub, n_sub * s, 0, {"last_step": hs,
                                            "end_values": tuple(vals[-1, -1].ravel().tolist())}
        for j0 in range(0, n_sub, self._CHUNK):
            p = min(n_sub, j0 + self._CHUNK) - j0
            tau = (np.arange(j0, j0 + p)[:, None] + self.nodes[None, :]) * hs
            th = theta_mod + a * tau if c == 0.0 else theta_mod + tau * (a + c * tau)
            vals = self.table.values(th)
            T, b = maps.maps(vals, inputs.ste, inputs.torque, inputs.ste_mode)
            for k in range(p):
                x = T[k] @ x + b[k]
        return x, n_sub, n_sub * s, 0, {"last_step": hs,
                                        "end_values": tuple(vals[-1, -1].ravel().tolist())}


# ---------------------------------------------------------------------------------------------
# "rk45", "dop853": scipy's adaptive Runge-Kutta, segment by segment
# ---------------------------------------------------------------------------------------------
class ScipyRKStepper(Stepper):
    """scipy.integrate RK45 / DOP853 (the paper's verification method, eq. 39), one solver run
    per communication interval with the interval's inputs, started with the step size the
    previous interval proposed.

    The right-hand side is written directly from the system's matrices (no modal basis, no
    exponentials), so it is an independent check of the fast method.

    Options
    -------
    rtol : float, default 1e-8
    atol : float or array (2 n_dof,), default rtol * 1e-6 for q [m, rad] and that times the
        highest natural frequency [rad/s] for q'.
    max_step : float [s], default inf
    max_mesh_deflection : float [m], divergence guard.
    """

    names = ("rk45", "dop853")
    default_options = {"rtol": 1e-8, "atol": None, "max_step": math.inf,
                       "max_mesh_deflection": 1e-2}

    def __init__(self, system, method, t0, theta0, q0, qdot0, options):
        super().__init__(system, method, t0, theta0, q0, qdot0, options)
        from scipy.integrate import DOP853, RK45        # here: the fast path needs numpy only
        self._solver_class = {"rk45": RK45, "dop853": DOP853}[method]
        n = system.n_dof
        M = np.asarray(system.M, dtype=float)
        self._Minv = np.linalg.inv(M)
        self._Ks = np.asarray(system.K_support, dtype=float)
        problems = []
        if not (isinstance(options["rtol"], float) and 0 < options["rtol"] < 1):
            problems.append(("options.rtol", "must be a float in (0, 1)", options["rtol"]))
        if not (isinstance(options["max_step"], (int, float)) and options["max_step"] > 0):
            problems.append(("options.max_step", "must be positive [s]", options["max_step"]))
        if problems:
            raise SpecError(problems)
        if options["atol"] is None:
            w2 = np.linalg.eigvals(self._Minv @ system.mean_stiffness()).real
            wmax = math.sqrt(max(float(w2.max()), 1.0))
            aq = options["rtol"] * 1e-6
            self._atol = np.concatenate([np.full(n, aq), np.full(n, aq * wmax)])
        else:
            self._atol = options["atol"]

    def _integrate(self, t0, t1, x, theta0, inputs):
        rhs = ltv_rhs(self._W, self._cd, self._Ks, self._Minv, self.table, self.torque_dofs,
                      t0, t1, theta0, inputs)
        h = self._internal.get("next_step")
        first = None if h is None else min(h, t1 - t0)
        solver = self._solver_class(rhs, t0, x, t1, rtol=self.options["rtol"], atol=self._atol,
                                    max_step=self.options["max_step"], first_step=first)
        nfev0, steps = solver.nfev, 0
        while solver.status == "running":
            message = solver.step()
            steps += 1
            if solver.status == "failed":
                raise SolverError(f"{self.method} failed at t = {solver.t!r} s: {message}")
        attempts = (solver.nfev - nfev0) // solver.n_stages
        return (solver.y.copy(), steps, solver.nfev, attempts - steps,
                {"next_step": float(solver.h_abs)})
