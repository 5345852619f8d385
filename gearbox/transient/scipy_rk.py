"""The stepper methods "rk45" and "dop853": scipy's adaptive Runge-Kutta (see
:mod:`gearbox.transient.stepper`). Listed in :data:`gearbox.transient.methods.METHODS`; scipy
is imported only when one is created.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.errors import SolverError, SpecError
from ..core.threads import limited_blas_threads
from .integrators import ltv_rhs
from .step_io import StepReport
from .stepper import Stepper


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

    default_options = {"rtol": 1e-8, "atol": None, "max_step": math.inf,
                       "max_mesh_deflection": 1e-2}

    def __init__(self, system, method, t0, theta0, q0, qdot0, options):
        super().__init__(system, method, t0, theta0, q0, qdot0, options)
        from scipy.integrate import DOP853, RK45  # here: the fast path needs numpy only
        self._solver_class = {"rk45": RK45, "dop853": DOP853}[method]
        n = system.n_dof
        M = np.asarray(system.M, dtype=float)
        with limited_blas_threads():        # the same bits whatever the host's BLAS threads
            self._Minv = np.linalg.inv(M)
        self._Ks = np.asarray(system.K_support, dtype=float)
        self._Cs = None if system.C_support is None else system.support_damping()
        self._G1 = np.asarray(system.G1, dtype=float) if system.has_gyroscopic else None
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

    def _step_impl(self, t0, t1, x, theta0, inputs) -> StepReport:
        rhs = ltv_rhs(self._W, self._cd, self._Ks, self._Minv, self.table, self.torque_dofs,
                      t0, t1, theta0, inputs, self._Cs, self._G1)
        h = self.next_step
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
        return StepReport(solver.y.copy(), steps, solver.nfev, attempts - steps,
                          next_step=float(solver.h_abs))
