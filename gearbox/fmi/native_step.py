"""The FMU's native step: the slave's side of the native layer's step lane.

The FMU's native layer (fmu_src/native/gearbox_fmi2.c) owns a small header per instance
(``gearbox_lane``: armed, dirty, stopTime and the three entry points); while it is armed the
layer serves doStep, getReal and setReal of outputs and inputs in C with a
:class:`~gearbox.transient.step_lane.StepLane`, without calling Python, and before any call
into Python it disarms the lane and lets the slave pull what the lane did. :class:`NativeStep`
arms the lane after each step the slave took itself (when the lane can take the next one:
transient mode, the compiled kernel) and pulls its point; with a run log the lane keeps the
points of its steps in a ring that the log takes in blocks.

``GEARBOX_FMU_NATIVE_STEP=0`` in the host's environment keeps every call on the Python path
(the same results, bit for bit; read when the instance is created).
"""
from __future__ import annotations

import os

from ..transient.step_lane import StepLane, held_inputs

ENV = "GEARBOX_FMU_NATIVE_STEP"


class NativeStep:
    """Arms the native layer's lane header for the slave's stepper and pulls its point.

    Parameters
    ----------
    header : ctypes structure
        The native layer's ``gearbox_lane`` (fields armed, data, step, get, set).
    output_index, input_index : dict
        Value reference -> position in the outputs, and in the inputs (speed, torques, STEs).
    n_gears : int
    """

    def __init__(self, header, output_index: dict, input_index: dict, n_gears: int):
        self.header = header
        self.enabled = os.environ.get(ENV, "1") != "0"
        self.n_gears = n_gears
        self._slots = dict(output_index)
        self._slots.update({vr: -2 - i for vr, i in input_index.items()})
        self._lane = None
        self.lane_steps = 0          # communication steps the lane took (pulled so far)

    def arm(self, stepper, speed: float, torque: list, ste: list, outputs: list,
            recorder=None, ste_mode: str = "add", speed_max: float = float("inf"),
            max_substeps: int = 100_000) -> bool:
        """Arm the lane at the stepper's point with the held inputs and current outputs;
        False (left disarmed) when it cannot take the next step. With a run log
        (``recorder``, a TransientLog) the lane keeps its points for it, and the log takes
        them (:meth:`log_rows`) at its flush deadlines too. ``speed_max`` [Hz] and
        ``max_substeps``: the slave's speed limit and sub-step budget, which the lane checks as
        the slave does."""
        if not self.enabled or not StepLane.supports(stepper):
            return False
        lane = self._lane
        if lane is None or lane.stepper is not stepper:
            lane = self._lane = StepLane(stepper, self._slots, 6 * self.n_gears, len(outputs),
                                         speed_max, max_substeps)
        if not lane.arm(speed, torque, ste, outputs):
            return False
        if recorder is not None:
            if lane.log_capacity == 0:
                lane.enable_log(recorder.BLOCK_ROWS)
            recorder.set_source(lambda: self._taken(lane, ste_mode))
        h = self.header
        h.data = lane.address
        h.step, h.get, h.set = lane.functions
        h.armed = 1
        return True

    @staticmethod
    def _taken(lane, ste_mode):
        rows = lane.take()
        return None if rows is None else (rows, lane.stepper.rejected_steps, ste_mode)

    @staticmethod
    def log_rows(recorder) -> None:
        """Hand the points the lane kept to the run log (before its point is pulled): through
        the log's source, under its lock, as its flush thread takes them (one reader of the
        lane's ring at a time)."""
        recorder.drain_source()

    def pull(self, ste_mode: str):
        """(the lane's current inputs [speed, torques..., STEs...] or None, the point it
        reached as a LanePoint or None, the StepInputs held over its last step or None; None
        too when they are the current inputs: the caller holds those)."""
        lane = self._lane
        if lane is None:
            return None, None, None
        current, point = lane.inputs(), lane.pull()
        if point is None:
            return current, None, None
        self.lane_steps += point.advanced
        held = None if point.held == current else held_inputs(point.held, self.n_gears, ste_mode)
        return current, point, held
