"""Derived outputs of logged communication points, computed per block, bit for bit as the stepper.

:class:`~gearbox.io.transient_log.TransientLog` logs, at every communication point, the outputs of
:meth:`Stepper.outputs`: q, q', the dynamic transmission error and the mesh force

    dte = w0 q - e,     force = a0 dte + a1 w1 q + c_d (a0 w0 q' + a1 w1 q')

(:class:`~gearbox.transient.step_io.StepOutputs`; e = STE input + model STE in ``"add"`` mode, the STE
input alone in ``"replace"`` mode; a0, a1, e the mesh functions at theta). Calling
``outputs()`` once per point costs about a quarter of a fast step, almost all of it numpy
overhead on arrays of a few elements. A log does not need the values at once, so it keeps the
point's raw ingredients instead: the state q, q' (copied as bytes), the mesh-function values
the exponential method evaluated at the end of its interval and the held inputs — together
the stepper's immutable :class:`~gearbox.transient.step_io.StepPoint` — and derives dte and
force for a whole block with :meth:`Stepper.outputs_of
<gearbox.transient.stepper.Stepper.outputs_of>`, the same numpy operations in the same order
as ``outputs()``.

The result is bit-identical to ``outputs()``; :class:`PointOutputs` checks this on the first
point it derives, and the log checks the last point of every block; on a difference (the
stepper's formulas changed) derivation stops and ``outputs()`` is called per point again.
Points whose mesh functions the stepper would evaluate itself (before the first step, the
Runge-Kutta methods, a theta that changed since) are not derived: their outputs come from
``outputs()``.

The formula itself is shared (``tests/test_runlog.py`` compares the two paths bit for bit on
long runs). It is used only for steppers whose class does not override :meth:`Stepper.outputs`.
"""
from __future__ import annotations

import numpy as np

from ..transient.stepper import Stepper

__all__ = ["PointOutputs"]


class PointOutputs:
    """Deriver of dte and force for blocks of logged points of one stepper.

    Use :meth:`for_stepper`; None means this stepper's outputs cannot be derived.
    """

    def __init__(self, stepper: Stepper):
        self.n_dof, self.n_mesh = stepper.system.n_dof, stepper.n_mesh
        self._stepper = stepper
        self._verified = False
        self.enabled = True
        self.ready = False      # verified and enabled: TransientLog.record inlines point()

    @classmethod
    def for_stepper(cls, stepper) -> "PointOutputs | None":
        if (not isinstance(stepper, Stepper) or type(stepper).outputs is not Stepper.outputs
                or type(stepper).outputs_of is not Stepper.outputs_of or not stepper.n_mesh):
            return None
        return cls(stepper)

    def point(self, stepper):
        """``(state, values)`` at the stepper's point: q and q' as raw float64 bytes (a copy)
        and the mesh-function values ``outputs()`` would use (a tuple of floats); None when
        ``outputs()`` would evaluate the mesh functions itself."""
        p = stepper.point
        if p.mesh_values is None or not self.enabled:
            return None
        if not self._verified:
            self._verified = True
            dte, force = self.mesh_outputs(np.array(p.x)[None, :], [p.mesh_values], [p.inputs])
            out = stepper.outputs()
            if (dte[0].tobytes() != np.asarray(out.transmission_error).tobytes()
                    or force[0].tobytes() != np.asarray(out.mesh_force).tobytes()):
                self.enabled = False
                return None
            self.ready = True
        return p.x.tobytes(), p.mesh_values

    def mesh_outputs(self, x, values, held):
        """dte and force of k points (:meth:`Stepper.outputs_of`).

        Parameters
        ----------
        x : ndarray (k, 2 n_dof)
            [q, q'] of each point [m, rad, m/s, rad/s].
        values : list of k tuples
            The mesh functions at each point (:meth:`point`).
        held : list of k StepInputs
            The stepper's held inputs at each point (its STE input and mode).

        Returns
        -------
        dte, force : ndarray (k, n_mesh)
            [m], [N].
        """
        return self._stepper.outputs_of(x, values, held)
