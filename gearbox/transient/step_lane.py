"""The fast stepper's communication step in C, for a host that steps without calling Python.

An FMU's host calls setReal, doStep and getReal once per communication step; through Python
each call costs microseconds before any numerics (the interpreter, the FMI checks, the
stepper's bookkeeping), several times the compiled kernel's own step. A :class:`StepLane` holds
what one such step needs in C memory (``gbx_lane`` of ``stepper_kernel.c``): the state, the
held inputs, the outputs, and the sub-step matrices of the intervals the stepper has already
taken (its hot table, keyed by the interval and the last bits of its end time). The FMU's native
layer then serves those calls itself with ``gbx_lane_step``, ``gbx_lane_get`` and
``gbx_lane_set``; whatever they do not serve exactly as the Python path would (a new step
size or speed, a refused value, a failing step, any other call) they hand back unchanged, and
the Python path serves it after :meth:`StepLane.pull` has given the stepper the lane's point.

Bit for bit: the lane runs the kernel's ``gbx_step`` (the stepper's own call), forms theta, the
divergence guard and the outputs with the Python path's floating-point operations in its
order, and [W q; W q'] with the kernel's sum, which every output path of a kernel run uses
(``gbx_mesh_w``). tests/test_step_lane.py drives a run through the lane and through Python
side by side.
"""
from __future__ import annotations

import ctypes

import numpy as np

from .step_io import StepInputs, frozen

HOT = 8                          # GBX_LANE_HOT: intervals the lane keeps matrices for
LANE_VERSION = 4                 # GBX_LANE_VERSION of the kernel source

_c_long, _c_double, _vp = ctypes.c_long, ctypes.c_double, ctypes.c_void_p


class _Hot(ctypes.Structure):
    _fields_ = ([("model", _vp)]
                + [(n, _c_double) for n in ("dt", "ulp", "period", "hn", "hs")]
                + [("n_sub", _c_long), ("ns", _c_long), ("speed", _c_double)])


class _Lane(ctypes.Structure):
    _fields_ = ([("version", _c_long)]
                + [(n, _c_long) for n in ("n2", "n_mesh", "g", "n_gear_dof", "n_out", "n_vr",
                                          "mode", "n_hot")]
                + [("hot", _Hot * HOT)]
                + [(n, _c_double) for n in ("t", "theta", "max_deflection", "last_step")]
                + [(n, _c_long) for n in ("steps", "rhs", "advanced")]
                + [(n, _vp) for n in ("cd", "slot", "io", "backup", "inputs", "out",
                                      "held", "log")]
                + [(n, _c_long) for n in ("log_cap", "log_width", "log_head", "log_tail",
                                          "speed_free", "max_substeps")]
                + [(n, _c_double) for n in ("max_step", "max_phase_step", "rate", "speed_max")])


class LogRows:
    """Points the lane logged (:meth:`StepLane.take`), k rows each.

    Attributes
    ----------
    t, theta, clock, wall, steps, rhs_evaluations : ndarray (k,)
        [s], [rad], CLOCK_MONOTONIC at the end of the step (Python's perf_counter) [s], the
        step's wall time [s], the stepper's counters after it.
    held : ndarray (k, 1 + n_gears + n_mesh)
        The inputs held over the step: speed [Hz], torques [N m], STEs [m].
    x : ndarray (k, 2 n_dof)
    dte, force : ndarray (k, n_mesh)
        [m], [N], as the lane gave them to the host (Stepper.outputs()'s, bit for bit).
    """
    __slots__ = ("t", "theta", "clock", "wall", "steps", "rhs_evaluations", "held", "x", "dte",
                 "force")


class LanePoint:
    """What the lane did since it was armed (:meth:`StepLane.pull`)."""
    __slots__ = ("advanced", "t", "theta", "x", "mesh_values", "mesh_w", "held", "outputs",
                 "steps", "rhs_evaluations", "last_step")


class StepLane:
    """The C side of one fast stepper with its compiled kernel, for an FMU's native step.

    Parameters
    ----------
    stepper : gearbox.transient.exponential.FastStepper
        With the compiled kernel (``options["kernel"] == "c"``) and at least one mesh.
    slots : dict
        Value reference -> output index k (>= 0) or input index i as ``-2 - i`` (inputs in the
        order speed, gear torques, mesh STEs).
    n_gear_dof : int
        Leading displacement (and velocity) DOFs in the outputs (6 per gear).
    n_out : int
        Outputs: theta, n_gear_dof displacements, n_gear_dof velocities, (dte, force) per mesh.
    """

    def __init__(self, stepper, slots: dict, n_gear_dof: int, n_out: int,
                 speed_max: float = float("inf"), max_substeps: int = 100_000):
        lib = stepper._lib
        if lib is None or not stepper.n_mesh:
            raise ValueError("a step lane needs the compiled kernel and at least one mesh")
        if lib.gbx_lane_version() != LANE_VERSION:
            raise ValueError(f"the stepper kernel's lane is version {lib.gbx_lane_version()}, "
                             f"not {LANE_VERSION}")
        nm, g, n2 = stepper.n_mesh, stepper.n_gears, 2 * stepper._n_dof
        if n_out != 1 + 2 * n_gear_dof + 2 * nm:
            raise ValueError(f"{n_out} outputs for {n_gear_dof} gear DOFs and {nm} meshes")
        self.stepper, self.lib = stepper, lib
        n_vr = max(slots) + 1 if slots else 0
        self._slot = np.full(n_vr, -1, dtype=np.int64)
        for vr, s in slots.items():
            self._slot[vr] = s
        self._cd = np.ascontiguousarray(stepper._cd0, dtype=float)
        self._i_x = 6 + nm + g
        self._io = np.zeros(self._i_x + n2 + 10 * nm)
        self._backup = np.zeros(n2 + 10 * nm)
        self._inputs = np.zeros(1 + g + nm)
        self._held = np.zeros(1 + g + nm)
        self._out = np.zeros(n_out)
        L = self.struct = _Lane()
        L.version, L.n2, L.n_mesh, L.g, L.n_gear_dof = LANE_VERSION, n2, nm, g, n_gear_dof
        L.n_out, L.n_vr = n_out, n_vr
        L.max_deflection = stepper._max_deflection
        # a new speed in C (FastStepper.substeps and the FMU's budget): without a gyroscopic
        # term the sub-step matrices depend on the interval only
        L.speed_free = int(stepper.speed_key(1.0) is None)
        L.max_substeps, L.speed_max = int(max_substeps), float(speed_max)
        L.max_step = stepper.options["max_step"]
        L.max_phase_step = stepper.options["max_phase_step"]
        L.rate = stepper.table.max_rate()
        for name, a in (("cd", self._cd), ("slot", self._slot), ("io", self._io),
                        ("backup", self._backup), ("inputs", self._inputs), ("out", self._out),
                        ("held", self._held)):
            setattr(L, name, a.ctypes.data)
        self.address = ctypes.addressof(L)
        fn = lambda f: ctypes.cast(f, _vp).value   # noqa: E731
        self.functions = (fn(lib.gbx_lane_step), fn(lib.gbx_lane_get), fn(lib.gbx_lane_set))
        self._models = []            # the kernel models of the hot entries, kept alive
        self._log = self._rows = None

    @property
    def log_capacity(self) -> int:
        """Points the lane keeps for a run log (0: no log)."""
        return 0 if self._log is None else self._log.shape[0]

    def enable_log(self, capacity: int) -> None:
        """Keep the points of the lane's steps for a run log, ``capacity`` at most: a step
        that finds the ring full is left to Python (which takes the rows first)."""
        L, st = self.struct, self.stepper
        width = 6 + (1 + st.n_gears + st.n_mesh) + L.n2 + 2 * st.n_mesh
        self._log = np.zeros((capacity, width))
        self._rows = np.zeros((capacity, width))
        L.log_cap, L.log_width, L.log_head, L.log_tail = capacity, width, 0, 0
        L.log = self._log.ctypes.data

    def take(self) -> LogRows | None:
        """The rows logged since the last take, oldest first (None: none). One caller at a
        time (the run log's lock)."""
        if self._log is None:
            return None
        buf = self._rows
        k = self.lib.gbx_lane_take(self.address, buf.ctypes.data, buf.shape[0])
        if not k:
            return None
        rows = buf[:k].copy()
        st, nm = self.stepper, self.stepper.n_mesh
        n_in = 1 + st.n_gears + nm
        r = LogRows()
        r.t, r.theta, r.clock, r.wall = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3]
        r.steps, r.rhs_evaluations = rows[:, 4].astype(np.int64), rows[:, 5].astype(np.int64)
        r.held = rows[:, 6:6 + n_in]
        r.x = rows[:, 6 + n_in:6 + n_in + self.struct.n2]
        pairs = rows[:, 6 + n_in + self.struct.n2:]
        r.dte, r.force = pairs[:, 0::2], pairs[:, 1::2]
        return r

    @staticmethod
    def supports(stepper) -> bool:
        """Whether a lane can step for ``stepper``: the fast method with its compiled kernel
        and at least one mesh."""
        return getattr(stepper, "_rows", None) is not None and stepper.n_mesh > 0

    def arm(self, speed: float, torque, ste, outputs) -> bool:
        """Load the stepper's current point, the held inputs and the FMU's current outputs;
        False (nothing loaded) when the lane cannot take the next step: the stepper is not
        ready, its point carries no kernel values, or it has no hot interval at this speed."""
        st, L = self.stepper, self.struct
        p = st.point
        if st.status != "ready" or p.mesh_values is None or p.inputs.speed_hz_end is not None:
            return False
        # the intervals of a held speed the stepper took, the most recent last: without a
        # gyroscopic term one per (interval, last bits of its end, sub-steps) at any speed
        free = bool(L.speed_free)
        hot = {}
        for (dt, ulp, s0, s1), v in st._hot.items():
            if s1 is None and (free or s0 == speed):
                key = (dt, ulp, v[5]) if free else (dt, ulp, v[5], s0)
                hot.pop(key, None)
                hot[key] = (dt, ulp, s0, v)
        hot = list(hot.values())[-HOT:]
        if not hot:
            return False
        self._models = []
        # (a and c of the entry: the kernel forms them from the held speed)
        for i, (dt, ulp, s0, (kernel, period, _, _, hn, n_sub, ns, hs)) in enumerate(hot):
            e = L.hot[i]
            e.model = kernel.ptr
            e.dt, e.ulp, e.period, e.hn, e.hs = dt, ulp, period, hn, hs
            e.n_sub, e.ns, e.speed = n_sub, ns, s0
            self._models.append(kernel)
        L.n_hot = len(hot)
        nm, i = st.n_mesh, self._i_x
        n2 = 2 * st._n_dof
        w_at = st._w_at
        w = w_at[1] if w_at[0] is p.x else st._mesh_w(p.x[None, :])[0]
        self._io[i:i + n2] = p.x
        self._io[i + n2:i + n2 + 6 * nm] = p.mesh_values
        self._io[i + n2 + 6 * nm:] = w
        self._inputs[0] = speed
        self._inputs[1:1 + st.n_gears] = torque
        self._inputs[1 + st.n_gears:] = ste
        self._out[:] = outputs
        L.mode = int(p.inputs.ste_mode != "add")
        L.t, L.theta = p.t, p.theta
        L.steps, L.rhs, L.advanced = st.steps, st.rhs_evaluations, 0
        L.last_step = 0.0
        return True

    def inputs(self) -> list:
        """The held inputs as the lane has them: [speed, torques..., STEs...]."""
        return self._inputs.tolist()

    def pull(self) -> LanePoint | None:
        """The point the lane reached (state, mesh values and [W q; W q'], the inputs held over
        its last step, the outputs, the stepper's counters); None when it made no step since
        it was pulled or armed."""
        L, st = self.struct, self.stepper
        if not L.advanced:
            return None
        nm, i, n2 = st.n_mesh, self._i_x, L.n2
        io = self._io
        p = LanePoint()
        p.advanced, p.t, p.theta = L.advanced, L.t, L.theta
        p.x = io[i:i + n2].copy()
        p.x.flags.writeable = False
        p.mesh_values = tuple(io[i + n2:i + n2 + 6 * nm].tolist())
        p.mesh_w = io[i + n2 + 6 * nm:].copy()
        p.mesh_w.flags.writeable = False
        p.held = self._held.tolist()
        p.outputs = self._out.tolist()
        p.steps, p.rhs_evaluations, p.last_step = L.steps, L.rhs, L.last_step
        L.advanced = 0
        return p


def held_inputs(values: list, n_gears: int, ste_mode: str) -> StepInputs:
    """StepInputs of the lane's [speed, torques..., STEs...] (read-only arrays)."""
    return StepInputs(float(values[0]), frozen(values[1:1 + n_gears]),
                      frozen(values[1 + n_gears:]), ste_mode)
