"""What a stepper takes and gives: host inputs and their checks, outputs and their formula.

The data of the stepper contract (:mod:`gearbox.transient.stepper`): :class:`StepInputs` (held
over one communication interval) with :func:`checked_inputs`, the check every stepper applies
to them; :class:`StepOutputs` at the stepper's time with :func:`mesh_outputs`, the one formula
of the dynamic transmission error and mesh force; what a method reports for one interval
(:class:`StepReport`), the immutable state at the current time (:class:`StepPoint`) and the
points of a grid (:class:`GridPoints`). Pure numpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = ["StepInputs", "StepOutputs", "StepReport", "GridPoints", "StepPoint",
           "checked_inputs", "input_fingerprint", "frozen", "mesh_outputs"]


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


class StepReport(NamedTuple):
    """What a method's :meth:`Stepper._step_impl` returns for one communication interval
    (a named tuple: made once per step on the FMU's hot path).

    Attributes
    ----------
    x : ndarray (2 n_dof,)
        [q; q'] at the end of the interval [m, rad, m/s, rad/s].
    steps, rhs_evaluations, rejected_steps : int
        Internal steps, evaluations of the mesh functions, rejected trial steps.
    mesh_values : tuple of float, optional
        The mesh functions a0, a1, a2, e (and the method's extra columns) of every mesh at the
        end of the interval, as the method evaluated them, flattened mesh by mesh; None when
        the method did not evaluate them there. :meth:`Stepper.outputs` then uses these values,
        so that outputs after a state restore are bit-identical.
    last_step : float, optional
        The internal step size used [s].
    next_step : float, optional
        The step size the method proposes for the next interval [s] (adaptive methods).
    mesh_w : ndarray (4 n_mesh,), optional
        [W q; W q'] of x as the method formed it (the compiled kernel, in its own order of
        summation); None: :class:`Stepper` forms it.
    """

    x: np.ndarray
    steps: int
    rhs_evaluations: int
    rejected_steps: int = 0
    mesh_values: tuple | None = None
    last_step: float | None = None
    next_step: float | None = None
    mesh_w: np.ndarray | None = None


class GridPoints(NamedTuple):
    """The communication points of :meth:`Stepper.advance_grid`, one row per target time.

    Attributes
    ----------
    t, theta : ndarray (k,)  [s], [rad]
    x : ndarray (k, 2 n_dof)
        [q, q'] at each point [m, rad, m/s, rad/s].
    mesh_values : list of k tuples or None
        :attr:`StepPoint.mesh_values` of each point (None when the method leaves them to
        :meth:`Stepper.outputs`).
    steps, rhs_evaluations, rejected_steps : ndarray (k,) of int
        The stepper's counters at each point.
    inputs : StepInputs
        The checked inputs held over every interval.
    """

    t: np.ndarray
    theta: np.ndarray
    x: np.ndarray
    mesh_values: list | None
    steps: np.ndarray
    rhs_evaluations: np.ndarray
    rejected_steps: np.ndarray
    inputs: "StepInputs"


class StepPoint(NamedTuple):
    """The stepper at its current time: immutable, replaced (never changed) by each step.

    Attributes
    ----------
    t : float  [s];  theta : float  [rad]
    x : ndarray (2 n_dof,)
        [q; q'], read-only [m, rad, m/s, rad/s].
    inputs : StepInputs
        Inputs held over the interval that ended at t (checked, read-only arrays).
    mesh_values : tuple of float or None
        The mesh functions at theta as the method evaluated them (see :class:`StepReport`);
        None when :meth:`Stepper.outputs` evaluates them itself.
    """

    t: float
    theta: float
    x: np.ndarray
    inputs: "StepInputs"
    mesh_values: tuple | None


def input_fingerprint(inputs) -> tuple:
    """The bytes of the host's input arrays (None stays None; anything else than an array is
    never equal, so it is checked again). The inputs object is frozen, so its arrays keep their
    dtype and shape: their bytes alone tell whether the values changed."""
    t, e = inputs.torque, inputs.ste
    return (None if t is None else t.tobytes() if isinstance(t, np.ndarray) else object(),
            None if e is None else e.tobytes() if isinstance(e, np.ndarray) else object())


def frozen(a) -> np.ndarray:
    """A read-only float64 copy of ``a``."""
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


def checked_inputs(inputs, gear_names, mesh_names, problems: list,
                   path: str) -> StepInputs | None:
    """Checked copy of ``inputs`` with read-only float arrays of the right lengths (one torque
    per gear of ``gear_names``, one STE per mesh of ``mesh_names``); appends (path, rule, value)
    findings to ``problems``."""
    n_gears, n_mesh = len(gear_names), len(mesh_names)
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
    for key, n in (("torque", n_gears), ("ste", n_mesh)):
        v = getattr(inputs, key)
        a = np.zeros(n) if v is None else np.array(v, dtype=float).reshape(-1)
        if a.shape != (n,):
            names = gear_names if key == "torque" else mesh_names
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


def mesh_outputs(w, vals, ste, add, cd):
    """Dynamic transmission error and mesh force from the mesh deflections (the one formula).

        dte = w0 q - e,     force = a0 dte + a1 w1 q + c_d (a0 w0 q' + a1 w1 q')

    Element-wise only, so a stack of points gives the same bits as one point at a time (the
    run log derives its blocks with it, :mod:`gearbox.io.log_points`).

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
