"""The stepper method "fast": exponential Lobatto collocation (see :mod:`gearbox.transient.stepper`).

Listed in :data:`gearbox.transient.methods.METHODS`. The matrices are built with numpy; the
sequential part runs in numpy or in the compiled kernel of :mod:`gearbox.transient.ckernel`
(option ``kernel``).
"""
from __future__ import annotations

import math
import os
import sys
from collections import OrderedDict

import numpy as np

from ..core.errors import SolverError, SpecError
from ..core.threads import limited_blas_threads
from . import ckernel
from .integrators import CollocationMatrices, ModalModel, SubstepMaps, lobatto_nodes
from .step_io import GridPoints, StepPoint, StepReport
from .stepper import Stepper

_new_tuple = tuple.__new__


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
    kernel : {"auto", "c", "numpy"}, default "auto"
        Where the sequential part runs: ``"c"`` the compiled kernel
        (:mod:`gearbox.transient.ckernel`, built at first use with the system C compiler),
        ``"numpy"`` the numpy path (the reference), ``"auto"`` the kernel when it builds, else
        numpy with a one-line notice; the environment variable ``GEARBOX_KERNEL`` (``c`` or
        ``numpy``) picks for ``"auto"`` (e.g. in an FMU's host). The two agree to rounding
        (~1e-13 relative), not to the bit, so :attr:`options` holds the kernel actually used
        (``"c"`` or ``"numpy"``): a run log records it and a replay runs the same one.
    """

    default_options = {"order": 6, "max_step": 1e-4, "max_phase_step": 2.5,
                       "max_mesh_deflection": 1e-2, "kernel": "auto"}
    #: reasons already reported by the "auto" fallback (one notice per reason and process)
    _noticed: set = set()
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
        kernel = options.get("kernel")
        if kernel not in ("auto", "c", "numpy"):
            problems.append(("options.kernel", "must be 'auto', 'c' or 'numpy'", kernel))
        if problems:
            raise SpecError(problems)
        lib = None
        if kernel == "auto" and os.environ.get(ckernel.ENV_KERNEL) in ("c", "numpy"):
            kernel_auto = os.environ[ckernel.ENV_KERNEL]      # a host's choice for "auto"
        else:
            kernel_auto = kernel
        if kernel_auto != "numpy":
            lib = ckernel.load()
            if lib is None:
                reason = ckernel.failure()
                if kernel == "c":
                    raise SpecError([("options.kernel", "'c' needs the compiled stepper kernel, "
                                      f"which is not available: {reason}", kernel)])
                if reason not in self._noticed:
                    self._noticed.add(reason)
                    print(f"gearbox: stepper kernel 'c' not available ({reason}); using numpy",
                          file=sys.stderr)
        options["kernel"] = "numpy" if lib is None else "c"
        super().__init__(system, method, t0, theta0, q0, qdot0, options)
        self.nodes = lobatto_nodes(options["order"])
        with limited_blas_threads():
            self.model = ModalModel(system, self.torque_dofs)
        # with a gyroscopic term the mean system depends on the speed (the maps are keyed by it)
        self._gyroscopic = system.has_gyroscopic
        self._cache = OrderedDict()
        self._tau_cache = {}
        # (h, ulp(t_end), SubstepMaps, speed key) of the last lookup
        self._last_maps = (None, None, None, None)
        self._seen_h = {}           # (h, ulp(t_end), speed key) -> SubstepMaps, see _matrices
        self._n_sub_of = {}         # (dt, ulp(t_end), speeds) -> sub-steps, see _step_impl
        self._phase_cache = {}      # (2 pi speed, n_sub, h) -> CoefficientTable.phase_factors
        # (dt, ulp(t1), speeds) -> (kernel, ...) of intervals on the kernel's path, see _step_impl
        self._hot = {}
        # highest harmonic of the mesh functions [rad of phase per rad of theta]
        self._rate = self.table.max_rate()
        self._lib = lib if self.n_mesh else None        # no mesh: E x + b, numpy is enough
        self._source = (ckernel.harmonic_source(self.table, system.meshes)
                        if self._lib is not None else None)
        self._rows = (ckernel.MeshRows(self._lib, self._W, 2 * self._n_dof)
                      if self._lib is not None else None)

    def _mesh_w(self, x):
        # a kernel run: the kernel's sum, as its steps form it (StepReport.mesh_w)
        return super()._mesh_w(x) if self._rows is None else self._rows(x)

    def substeps(self, dt: float, speed_hz: float, speed_hz_end: float | None = None,
                 t_end: float = 0.0) -> int:
        """Number of equal sub-steps for an interval dt [s] at the given speed(s) [rev/s]:
        h <= max_step and h * (highest mesh-function harmonic [rad/s]) <= max_phase_step.

        ``t_end`` [s], the time at the end of the interval: dt = t_end - t carries the rounding
        of both times (a few ulp(t_end)), so an interval meant to be a whole number of sub-steps
        can come out longer by that much; this slack adds no sub-step (without it, a host
        stepping 1e-4 s at t > ~0.5 s got two sub-steps on about half of its steps).
        """
        h = self.largest_substep(speed_hz, speed_hz if speed_hz_end is None else speed_hz_end)
        slack = 1e-12 * dt + 4.0 * math.ulp(abs(t_end))
        return max(1, math.ceil((dt - slack) / h))

    def largest_substep(self, speed_hz: float, speed_hz_end: float) -> float:
        """The largest sub-step [s] over an interval from ``speed_hz`` to ``speed_hz_end``
        [rev/s]: max_step, or less where the highest mesh-function harmonic would advance more
        than max_phase_step in it (:meth:`substeps`, and :meth:`advance_grid` per interval)."""
        f = max(abs(speed_hz), abs(speed_hz_end))
        h = self.options["max_step"]
        if f * self._rate > 0:
            h = min(h, self.options["max_phase_step"] / (2.0 * math.pi * f * self._rate))
        return h

    @staticmethod
    def matrix_key(h: float, t_end: float = 0.0) -> float:
        """The sub-step size the matrices are built for: h rounded to 12 significant digits,
        fewer when the rounding of times near ``t_end`` [s] (8 ulp) is larger than that, so
        that a fixed communication step keeps one set of matrices over a long run."""
        rel = 8.0 * math.ulp(abs(t_end)) / h if h > 0 else 0.0
        digits = 12 if rel <= 1e-12 else max(6, min(12, int(-math.log10(rel))))
        return float(f"{h:.{digits}g}")

    #: significant digits of the speed the gyroscopic term of a step is taken at
    GYROSCOPIC_SPEED_DIGITS = 5

    def speed_key(self, speed_hz: float, speed_hz_end: float | None = None,
                  digits: int | None = None):
        """The speed [Hz] the gyroscopic term of an interval is taken at, None for a system
        without one: the interval's mean speed rounded to :attr:`GYROSCOPIC_SPEED_DIGITS`
        significant digits (the gyroscopic term within 5e-5 of its own size; exact for a speed
        of five significant digits, e.g. 200 or 1234.5 Hz). The mean system and its sub-step
        matrices are rebuilt for every new value (about 2 ms for a pair): a run-up pays that
        once per 1e-4 of relative speed change, a constant speed once. Over a ramp the mean
        speed of the interval stands for the speed of the moment (measured on a helical pair,
        200 -> 220 Hz in 30 ms at 1e-4 s steps: the tilt within 6e-5 of RK45 against 5e-5
        without gyroscopic term, tests/test_gyroscopic_ltv.py). The Floquet scan's
        :meth:`transition_matrix` uses the exact speed.
        """
        if not self._gyroscopic:
            return None
        end = speed_hz if speed_hz_end is None else speed_hz_end
        d = self.GYROSCOPIC_SPEED_DIGITS if digits is None else digits
        return float(f"{0.5 * (speed_hz + end):.{d}g}")

    def _matrices(self, h: float, t_end: float = 0.0, speed_key=None) -> SubstepMaps:
        last = self._last_maps            # the same h as last step (a fixed communication step)
        ulp = math.ulp(abs(t_end))
        if last[0] == h and last[1] == ulp and last[3] == speed_key:
            return last[2]
        # h of a fixed communication step comes in a few last-bit variants (the rounding of
        # t_end - t): each is looked up once (matrix_key formats a string)
        seen = self._seen_h.get((h, ulp, speed_key))
        if seen is not None:
            self._last_maps = (h, ulp, seen, speed_key)
            return seen
        hk = self.matrix_key(h, t_end)
        key = hk if speed_key is None else (hk, speed_key)
        maps = self._cache.get(key)
        if maps is None:
            # one BLAS thread (gearbox.core.threads): small matrices, and the same bits whatever
            # the host process's BLAS threads (an FMU and the replay of its log agree)
            with limited_blas_threads():
                # the mean system at the speed: Omega G1 joins the damping
                model = self.model if speed_key is None else self.model.at_speed(speed_key)
                mats = CollocationMatrices(model, hk, self.nodes)
                maps = (SubstepMaps(mats, model.Cz, self.n_mesh, self.table.means)
                        if self.n_mesh else mats)
                if self._lib is not None:
                    maps.kernel = ckernel.KernelModel(self._lib, mats, model.Cz, self.n_mesh,
                                                      self.table.means, self.nodes, self._source,
                                                      self.table.period_rad, self._W)
            self._cache[key] = maps
            if len(self._cache) > self._CACHE_SIZE:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(key)
        self._last_maps = (h, ulp, maps, speed_key)
        if len(self._seen_h) >= 64:
            self._seen_h.clear()
        self._seen_h[(h, ulp, speed_key)] = maps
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

    def transition_matrix(self, duration: float, speed_hz: float) -> np.ndarray:
        """State-transition matrix of the homogeneous equations over ``duration`` [s] at a
        constant speed [rev/s], from theta = 0: x(duration) = Phi x(0) without STE and torque.

        The sub-steps are those :meth:`advance` would take (:meth:`substeps`), so over a period
        of the mesh functions Phi is the monodromy matrix of this discretisation (the Floquet
        scan of :mod:`gearbox.solve.stability`).

        Returns
        -------
        ndarray (2 n_dof, 2 n_dof)
            In [q, q'] coordinates.
        """
        n_sub = self.substeps(duration, speed_hz)
        h = duration / n_sub
        maps = self._matrices(h, 0.0, self.speed_key(speed_hz, digits=15))   # the exact speed
        if self.n_mesh == 0:
            return np.linalg.matrix_power(maps.E, n_sub)
        Phi = np.eye(2 * self._n_dof)
        a = 2.0 * np.pi * speed_hz
        zeros_ste, zeros_tau = np.zeros(self.n_mesh), np.zeros(self.n_gears)
        for j0 in range(0, n_sub, self._CHUNK):
            p = min(n_sub, j0 + self._CHUNK) - j0
            tau = (np.arange(j0, j0 + p)[:, None] + self.nodes[None, :]) * h
            T, _ = maps.maps(self.table.values(a * tau), zeros_ste, zeros_tau, "add")
            for k in range(p):
                Phi = T[k] @ Phi
        return Phi

    def advance_grid(self, t_targets, inputs) -> GridPoints:
        """:meth:`Stepper.advance_grid`; with the compiled kernel the whole grid is one pass:
        the per-interval quantities of :meth:`_step_impl` (sub-steps, node spacing, angles)
        are formed for all intervals at once with the same floating-point operations, and the
        kernel advances over every interval that shares a set of matrices in one call. The
        states are those of one :meth:`advance` per target, bit for bit (tested)."""
        targets = np.asarray(t_targets, dtype=float).reshape(-1)
        if (self._lib is None or self._status != "ready" or targets.size == 0
                or not np.all(np.isfinite(targets))):
            return super().advance_grid(targets, inputs)
        p0 = self.point
        T = np.concatenate([[p0.t], targets])
        dt = np.diff(T)
        if not np.all(dt > 0):
            return super().advance_grid(targets, inputs)     # the base class reports it
        inputs = self._check(targets[0], inputs)
        s0, s1 = inputs.speed_hz, inputs.end_speed_hz
        # substeps(), vectorized: the same operations on each interval
        h = self.largest_substep(s0, s1)
        ulp = np.spacing(np.abs(targets))
        slack = 1e-12 * dt + 4.0 * ulp
        n_sub = np.maximum(1, np.ceil((dt - slack) / h)).astype(np.int64)
        hs = dt / n_sub
        # theta at each interval start: advance's theta + pi dt (s0 + s1), accumulated in order
        theta = np.add.accumulate(np.concatenate([[p0.theta], math.pi * dt * (s0 + s1)]))
        theta_mod = np.remainder(theta[:-1], self.table.period_rad)
        a = 2.0 * math.pi * s0
        c = math.pi * (s1 - s0) / dt
        key = self.speed_key(s0, inputs.end_speed_hz)
        maps_of, seg = {}, []
        for k, (hk, uk) in enumerate(zip(hs.tolist(), ulp.tolist())):
            m = maps_of.get((hk, uk))
            if m is None:
                self._last_maps = (None, None, None, None)
                m = maps_of[(hk, uk)] = self._matrices(hk, targets[k], key)
            if not seg or seg[-1][0] is not m:
                seg.append((m, k))
        hn = hs.copy()
        k_all = targets.size
        xs = np.empty((k_all, 2 * self._n_dof))
        vals = np.empty((k_all, self.n_mesh, 6))
        ste = np.broadcast_to(inputs.ste, (k_all, self.n_mesh))
        torque = np.broadcast_to(inputs.torque, (k_all, self.n_gears))
        mode = np.full(k_all, int(inputs.ste_mode != "add"), dtype=np.int32)
        x, done = p0.x, 0
        for i, (m, k0) in enumerate(seg):
            k1 = seg[i + 1][1] if i + 1 < len(seg) else k_all
            few = n_sub[k0:k1] <= self._DIRECT
            hn[k0:k1][few] = m.h
            sl = slice(k0, k1)
            xs[sl], vals[sl], got = m.kernel.advance_many(
                x, theta_mod[sl], np.full(k1 - k0, a), c[sl], hn[sl], n_sub[sl], ste[sl],
                torque[sl], mode[sl])
            done = k0 + got
            if got < k1 - k0:
                break
            x = xs[k1 - 1]
        # the divergence guard of advance() on every point reached
        if done:
            defl = np.abs(xs[:done] @ self._W2[0:2 * self.n_mesh:2].T)
            bad = np.nonzero(~np.isfinite(xs[:done]).all(axis=1)
                             | (defl.max(axis=1) > self.options["max_mesh_deflection"]))[0]
            if bad.size:
                done = int(bad[0])
        steps = self.steps + np.cumsum(n_sub[:done])
        s = self.nodes.size
        rhs = self.rhs_evaluations + s * np.cumsum(n_sub[:done])
        rej = np.full(done, self.rejected_steps, dtype=np.int64)
        mesh = vals[:done].reshape(done, 6 * self.n_mesh).tolist()
        mesh = [tuple(v) for v in mesh]
        grid = GridPoints(targets[:done], theta[1:done + 1], xs[:done], mesh, steps, rhs, rej,
                          inputs)
        if done:
            xe = xs[done - 1].copy()
            xe.flags.writeable = False
            self.point = StepPoint(float(targets[done - 1]), float(theta[done]), xe, inputs,
                                   mesh[-1])
            self.steps, self.rhs_evaluations = int(steps[-1]), int(rhs[-1])
            self.last_step = float(hs[done - 1])
        if done < k_all:
            # the failing interval again, one step: advance() reports it as it would
            try:
                self.advance(float(targets[done]), inputs)
            except SolverError as err:
                err.grid = grid
                raise
            raise SolverError(f"{self.method}: the kernel failed at t = {targets[done]!r} s "
                              "where a single step did not")     # pragma: no cover
        return grid

    def _step_impl(self, t0, t1, x, theta0, inputs) -> StepReport:
        dt = t1 - t0
        # a fixed communication step repeats a few (dt, ulp(t1)) pairs: substeps() once each
        key = (dt, math.ulp(t1), inputs.speed_hz, inputs.speed_hz_end)
        hot = self._hot.get(key)
        if hot is not None:
            # a step, speeds and last bits of t1 seen before (a host stepping at a fixed step and
            # speed: dt = t1 - t0 comes in a few last-bit variants): the sub-steps, matrices and
            # node parameters the lines below derived from this key then, in one lookup
            kernel, theta_period, a, c, hn, n_sub, ns, hs = hot
            x, vals, w, ok = kernel.advance(x, theta0 % theta_period, a, c, hn, n_sub,
                                            inputs.ste, inputs.torque, inputs.ste_mode != "add")
            if not ok:                       # a singular stage system: the base class fails
                x = np.full_like(x, np.nan)
            return _new_tuple(StepReport, (x, n_sub, ns, 0, vals, hs, None, w))
        n_sub = self._n_sub_of.get(key)
        if n_sub is None:
            n_sub = self.substeps(dt, inputs.speed_hz, inputs.speed_hz_end, t1)
            if len(self._n_sub_of) >= 64:
                self._n_sub_of.clear()
            self._n_sub_of[key] = n_sub
        hs = dt / n_sub
        maps = self._matrices(hs, t1, self.speed_key(inputs.speed_hz, inputs.end_speed_hz))
        s = self.nodes.size
        if self.n_mesh == 0:
            bt = maps.Ht @ inputs.torque
            for _ in range(n_sub):
                x = maps.E @ x + bt
            return StepReport(x, n_sub, 0, last_step=hs)
        theta_mod = theta0 % self.table.period_rad
        a = 2.0 * math.pi * inputs.speed_hz
        c = math.pi * (inputs.end_speed_hz - inputs.speed_hz) / dt
        if self._lib is not None:
            # the compiled kernel: every sub-step of the interval in one call; node times as
            # the numpy path forms them (maps.h for one or two sub-steps, else hs)
            hn = maps.h if n_sub <= self._DIRECT else hs
            if len(self._hot) >= 64:
                self._hot.clear()
            self._hot[key] = (maps.kernel, self.table.period_rad, a, c, hn, n_sub, n_sub * s, hs)
            x, vals, w, ok = maps.kernel.advance(x, theta_mod, a, c, hn, n_sub, inputs.ste,
                                                 inputs.torque, inputs.ste_mode != "add")
            if not ok:                       # a singular stage system: the base class fails
                x = np.full_like(x, np.nan)
            return StepReport(x, n_sub, n_sub * s, 0, vals, hs, None, w)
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
            # positional: keywords cost a little on the FMU's hot path
            return StepReport(x, n_sub, n_sub * s, 0, tuple(vals[-1, -1].ravel().tolist()), hs)
        for j0 in range(0, n_sub, self._CHUNK):
            p = min(n_sub, j0 + self._CHUNK) - j0
            tau = (np.arange(j0, j0 + p)[:, None] + self.nodes[None, :]) * hs
            th = theta_mod + a * tau if c == 0.0 else theta_mod + tau * (a + c * tau)
            vals = self.table.values(th)
            T, b = maps.maps(vals, inputs.ste, inputs.torque, inputs.ste_mode)
            for k in range(p):
                x = T[k] @ x + b[k]
        return StepReport(x, n_sub, n_sub * s, last_step=hs,
                          mesh_values=tuple(vals[-1, -1].ravel().tolist()))
