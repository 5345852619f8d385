"""Derived outputs of logged communication points, computed per block, bit for bit as the stepper.

:class:`~gearbox.io.runlog.TransientLog` logs, at every communication point, the outputs of
:meth:`Stepper.outputs`: q, q', the dynamic transmission error and the mesh force

    dte = w0 q - e,     force = a0 dte + a1 w1 q + c_d (a0 w0 q' + a1 w1 q')

(:class:`~gearbox.transient.stepper.StepOutputs`; e = STE input + model STE in ``"add"`` mode, the STE
input alone in ``"replace"`` mode; a0, a1, e the mesh functions at theta). Calling
``outputs()`` once per point costs about a quarter of a fast step, almost all of it numpy
overhead on arrays of a few elements. A log does not need the values at once, so it keeps the
point's raw ingredients instead: the state q, q' (copied as bytes), the mesh-function values
the exponential method evaluated at the end of its interval (an immutable tuple the stepper
already holds, and the one ``outputs()`` uses) and the held inputs (read-only), and derives
dte and force for a whole block with the same numpy operations in the same order:

- [W q; W q'] is computed per point by the same BLAS matrix-vector product as the stepper's
  (``np.matmul`` of its block matrix ``_W2`` with a stack of (2n, 1) columns calls gemv once
  per point, as ``_W2 @ x`` does; a matrix-matrix product would round differently);
- dte and force come from :func:`gearbox.transient.stepper.mesh_outputs`, the function
  ``outputs()`` itself calls: element-wise IEEE operations, exact whatever the array shape.

The result is bit-identical to ``outputs()``; :class:`PointOutputs` checks this on the first
point it derives, and the log checks the last point of every block; on a difference (the
stepper's formulas changed) derivation stops and ``outputs()`` is called per point again.
Points whose mesh functions the stepper would evaluate itself (before the first step, the
Runge-Kutta methods, a theta that changed since) are not derived: their outputs come from
``outputs()``.

This module reads the stepper's internal arrays (``_x``, ``_internal``, ``_W2``, ``_cd0``);
the formula itself is shared (``tests/test_runlog.py`` compares the two paths bit for bit on
long runs). It is used only for steppers whose class does not override :meth:`Stepper.outputs`.
"""
from __future__ import annotations

import itertools

import numpy as np

__all__ = ["PointOutputs"]


class PointOutputs:
    """Deriver of dte and force for blocks of logged points of one stepper.

    Use :meth:`for_stepper`; None means this stepper's outputs cannot be derived.
    """

    def __init__(self, stepper):
        n = stepper.system.n_dof
        self.n_dof, self.n_mesh = n, stepper.n_mesh
        # [W q; W q'] is one product of the stepper's block matrix, as in Stepper.outputs
        self._W2 = stepper._W2
        self._cd = stepper._cd0
        self._verified = False
        self.enabled = True
        self.ready = False      # verified and enabled: TransientLog.record inlines point()

    @classmethod
    def for_stepper(cls, stepper) -> "PointOutputs | None":
        from ..transient.stepper import Stepper

        if type(stepper).outputs is not Stepper.outputs or not stepper.n_mesh:
            return None
        if not all(hasattr(stepper, a) for a in ("_x", "_internal", "_W2", "_cd0", "_theta",
                                                 "_t", "_inputs")):
            return None
        return cls(stepper)

    def point(self, stepper):
        """``(state, values)`` at the stepper's point: q and q' as raw float64 bytes (a copy)
        and the mesh-function values ``outputs()`` would use (a tuple of 6 n_mesh floats); None
        when ``outputs()`` would evaluate the mesh functions itself."""
        internal = stepper._internal
        values = internal.get("end_values")
        if values is None or internal.get("end_theta") != stepper._theta or not self.enabled:
            return None
        if not self._verified:
            self._verified = True
            dte, force = self.mesh_outputs(np.array(stepper._x)[None, :], [values],
                                           [stepper.inputs])
            out = stepper.outputs()
            if (dte[0].tobytes() != np.asarray(out.transmission_error).tobytes()
                    or force[0].tobytes() != np.asarray(out.mesh_force).tobytes()):
                self.enabled = False
                return None
            self.ready = True
        return stepper._x.tobytes(), values

    def mesh_outputs(self, x, values, held):
        """dte and force of k points, as :meth:`Stepper.outputs` computes them.

        Parameters
        ----------
        x : ndarray (k, 2 n_dof)
            [q, q'] of each point [m, rad, m/s, rad/s].
        values : list of k tuples of 6 n_mesh floats
            The mesh functions at each point (:meth:`point`).
        held : list of k StepInputs
            The stepper's held inputs at each point (its STE input and mode).

        Returns
        -------
        dte, force : ndarray (k, n_mesh)
            [m], [N].
        """
        from ..transient.stepper import mesh_outputs

        k = len(values)
        # the same floats; fromiter reads the tuples ~1.3 x faster than np.array
        vals = np.fromiter(itertools.chain.from_iterable(values), float).reshape(
            k, self.n_mesh, -1)
        w = np.matmul(self._W2, x[:, :, None])[:, :, 0]       # one gemv per point, as W2 @ x
        first = held[0]
        if all(h is first for h in held):
            return mesh_outputs(w, vals, first.ste, first.ste_mode == "add", self._cd)
        ste = np.array([h.ste for h in held])
        add = np.array([h.ste_mode == "add" for h in held])[:, None]
        return mesh_outputs(w, vals, ste, add, self._cd)
