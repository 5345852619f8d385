"""Signal source FMU (FMI 2.0 co-simulation, pythonfmu): shaft speed, angle and torque.

Drives the gearbox FMU (or any consumer) in a co-simulation with a prescribed operating point:
a constant, a run-up ramp, a step or a sine, chosen independently for the speed and the torque
channel by parameters. The FMU has no inputs; its only state is the communication time, so
``fmi2GetFMUstate``/``fmi2SetFMUstate`` (and serialization) are exact.

Each channel ``c`` in {``speed``, ``torque``} has the parameters

=====================  =========================================================================
``c_waveform``         0 constant, 1 ramp, 2 step, 3 sine [-]
``c_offset``           value before ``c_start_time`` (and the mean of the sine) [Hz or N m]
``c_amplitude``        ramp rise, step height or sine amplitude [Hz or N m]
``c_start_time``       time at which the ramp, step or sine begins, t0 [s]
``c_duration``         ramp duration D; D = 0 makes the ramp a step [s]
``c_frequency``        sine frequency f [Hz]
=====================  =========================================================================

and with s = max(t - t0, 0) the output is

- constant: ``offset``
- ramp:     ``offset + amplitude * min(s / D, 1)``
- step:     ``offset + amplitude * [t >= t0]``
- sine:     ``offset + amplitude * sin(2 pi f s)``

The output ``angle`` [rev] is the exact integral of ``speed`` from t = 0 (closed form, no
integration error), so a consumer that needs the reference-gear angle theta gets it without
integrating the speed itself.

Outputs are sampled at the communication points: after ``doStep(t, h)`` they hold the values
at ``t + h``; before the first step they hold the values at the experiment start time.

This file is the FMU's slave script; it imports only the standard library and pythonfmu, so the
FMU runs in any host Python that has pythonfmu's runtime (embedded in the FMU) and nothing else.
The build copies it under the unique module name ``gearbox_signal_source`` (all pythonfmu FMUs
in one process share ``sys.modules``).
"""
from __future__ import annotations

import math
import traceback
from xml.etree.ElementTree import SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

CONSTANT, RAMP, STEP, SINE = 0, 1, 2, 3
WAVEFORM_NAMES = {CONSTANT: "constant", RAMP: "ramp", STEP: "step", SINE: "sine"}
CHANNELS = ("speed", "torque")
_UNITS = {"speed": "Hz", "torque": "N m"}


def evaluate_waveform(waveform: int, offset: float, amplitude: float, start_time: float,
                      duration: float, frequency: float, time: float) -> tuple[float, float]:
    """Value of one channel and its integral from t = 0.

    Parameters
    ----------
    waveform : int
        0 constant, 1 ramp, 2 step, 3 sine.
    offset, amplitude : float
        Level before ``start_time`` and ramp rise / step height / sine amplitude. [unit of the
        channel]
    start_time : float
        Time t0 at which the change begins. [s]
    duration : float
        Ramp duration D >= 0 (0 makes the ramp a step). [s]
    frequency : float
        Sine frequency f >= 0. [Hz]
    time : float
        Time t. [s]

    Returns
    -------
    value : float
        Signal at ``time``. [unit of the channel]
    integral : float
        Integral of the signal over [0, ``time``]. [unit of the channel times s]
    """
    s = max(time - start_time, 0.0)
    base, base_integral = offset, offset * time
    if waveform == CONSTANT:
        return base, base_integral
    if waveform == STEP or (waveform == RAMP and duration == 0.0):
        on = 1.0 if time >= start_time else 0.0
        return base + amplitude * on, base_integral + amplitude * s
    if waveform == RAMP:
        if s < duration:
            return (base + amplitude * s / duration,
                    base_integral + amplitude * s * s / (2.0 * duration))
        return base + amplitude, base_integral + amplitude * (s - 0.5 * duration)
    if waveform == SINE:
        omega = 2.0 * math.pi * frequency
        if omega == 0.0:
            return base, base_integral
        return (base + amplitude * math.sin(omega * s),
                base_integral + amplitude * (1.0 - math.cos(omega * s)) / omega)
    return math.nan, math.nan


class GearboxSignalSource(Fmi2Slave):
    """Prescribed speed, angle and torque for a gearbox co-simulation."""

    author = "gearbox contributors"
    description = ("Signal source: constant, ramp (run-up), step or sine speed [Hz] and torque "
                   "[N m], and the exact angle [rev] of the speed")
    license = "MIT"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        defaults = {"waveform": CONSTANT, "offset": 0.0, "amplitude": 0.0, "start_time": 0.0,
                    "duration": 1.0, "frequency": 1.0}
        for channel in CHANNELS:
            for name, value in defaults.items():
                setattr(self, f"{channel}_{name}", value)
            unit = _UNITS[channel]
            self.register_variable(Integer(
                f"{channel}_waveform", causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.tunable,
                description=f"{channel} waveform: 0 constant, 1 ramp, 2 step, 3 sine"))
            for name, text in (("offset", f"level before start_time, sine mean [{unit}]"),
                               ("amplitude", f"ramp rise, step height, sine amplitude [{unit}]"),
                               ("start_time", "time the ramp, step or sine begins [s]"),
                               ("duration", "ramp duration, 0 makes a step [s]"),
                               ("frequency", "sine frequency [Hz]")):
                self.register_variable(Real(
                    f"{channel}_{name}", causality=Fmi2Causality.parameter,
                    variability=Fmi2Variability.tunable, description=f"{channel} {text}"))
        # Outputs are computed on demand from the time and the parameters, so they are right
        # in initialization mode and after a state restore without extra bookkeeping.
        self.register_variable(Real(
            "speed", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
            description="shaft speed [Hz]", getter=lambda: self._channel("speed")[0]))
        self.register_variable(Real(
            "angle", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
            description="shaft angle, integral of speed from t = 0 [rev]",
            getter=lambda: self._channel("speed")[1]))
        self.register_variable(Real(
            "torque", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
            description="torque [N m]", getter=lambda: self._channel("torque")[0]))

    def _channel(self, channel: str) -> tuple[float, float]:
        get = lambda name: getattr(self, f"{channel}_{name}")  # noqa: E731
        return evaluate_waveform(int(get("waveform")), float(get("offset")),
                                 float(get("amplitude")), float(get("start_time")),
                                 float(get("duration")), float(get("frequency")), self.time)

    def problems(self) -> list[str]:
        """Every parameter that breaks a rule, as "name: rule, got value" strings."""
        found = []
        for channel in CHANNELS:
            waveform = getattr(self, f"{channel}_waveform")
            if waveform not in WAVEFORM_NAMES:
                found.append(f"{channel}_waveform: must be one of {sorted(WAVEFORM_NAMES)}, "
                             f"got {waveform!r}")
            for name in ("offset", "amplitude", "start_time", "duration", "frequency"):
                value = getattr(self, f"{channel}_{name}")
                if not math.isfinite(value):
                    found.append(f"{channel}_{name}: must be finite, got {value!r}")
                elif name in ("duration", "frequency") and value < 0.0:
                    found.append(f"{channel}_{name}: must be >= 0, got {value!r}")
        return found

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.time = float(start_time)

    def do_step(self, current_time, step_size):
        # An exception here would become fmi2Fatal and leave the instance corrupt; report the
        # problem through the FMI logger and return fmi2Discard instead.
        try:
            found = self.problems()
            if found:
                self.log("invalid parameters:\n  " + "\n  ".join(found), Fmi2Status.error)
                return False
            self.time = current_time + step_size
            return True
        except Exception:  # noqa: BLE001 - every failure must reach the host as a log message
            self.log(traceback.format_exc(), Fmi2Status.error)
            return False

    def _get_fmu_state(self):
        state = super()._get_fmu_state()
        state["time"] = self.time  # not a registered variable, restored by setattr
        return state

    def to_xml(self, model_options=None):
        # pythonfmu writes no ModelStructure/InitialUnknowns, which fmpy validate requires.
        root = super().to_xml(model_options if model_options is not None else {})
        structure = root.find("ModelStructure")
        initial_unknowns = SubElement(structure, "InitialUnknowns")
        for index, variable in enumerate(self.vars.values(), start=1):
            if variable.causality == Fmi2Causality.output:
                SubElement(initial_unknowns, "Unknown", attrib={"index": str(index)})
        return root
