"""FMI 2.0 co-simulation slave of the gearbox library: a thin adapter over its stepper.

Built by ``build_fmu.py`` under the unique module name ``gearbox_fmu_slave`` (all pythonfmu FMUs
in a process share ``sys.modules``) into ``dist/Gearbox.fmu``; the FMU's ``resources/`` holds the
``gearbox`` package, the build-time transmission description and ``gearbox_fmu.json`` (its label,
SHA-256, gear and mesh names, which fix the variables). Variable names, units and order come
from :mod:`gearbox.fmi.variables`; the physics is the library's: the system from
:func:`gearbox.model.settings.build`, time integration by :class:`gearbox.transient.stepper.Stepper`, the steady
state by :func:`gearbox.solve.harmonic_balance.solve`. See docs/fmu.md.

The FMU's native layer (fmu_src/native, docs/fmu.md) calls this class through a bridge that
checks every value reference, type, state and value first and turns any exception into
fmi2Error with a message. The adapter's own rules: no exception leaves a setter, ``do_step`` or
an initialisation call except ``_set_fmu_state`` (the bridge then restores the previous state);
a problem is logged at error level naming its cause; ``exit_initialization_mode`` returns False
(fmi2Error) when the parameters, the description or the log path are wrong; ``do_step``
returns False (fmi2Discard) when a step cannot be completed, including a step beyond the
sub-step budget (MAX_SUBSTEPS); ``check_value`` refuses a speed beyond that budget at once; the
instance stays usable (a later step, a state restore or a reset works). Run-time imports are
numpy and the gearbox modules; the harmonic balance (scipy) is imported only in steady_state
mode, the MCAP recorder only when ``log_path`` is set.
"""
import hashlib
import json
import math
import os
import struct
import time
import traceback
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

BUILD_INFO = "gearbox_fmu.json"
#: most internal sub-steps one doStep may take (about 1 s of wall clock with the fast method):
#: a longer step or a higher speed is refused at once instead of running unbounded
MAX_SUBSTEPS = 100_000
_STATE_MAGIC = b"GEARBOX-FMU-STATE\x00"
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_CAUSALITY = {"input": Fmi2Causality.input, "output": Fmi2Causality.output,
              "parameter": Fmi2Causality.parameter}


def p_transient(params) -> bool:
    """Transient mode integrates in sub-steps; steady_state samples a periodic solution."""
    return params["mode"] == "transient"


def _resources_sha256(folder: Path) -> str:
    """SHA-256 over the shipped resources (relative path and bytes of every file, sorted)."""
    digest = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        digest.update(path.relative_to(folder).as_posix().encode() + b"\x00")
        digest.update(path.read_bytes())
    return digest.hexdigest()


class Gearbox(Fmi2Slave):
    """Vibration of a multi-mesh gear train (Vinayak, Singh & Padmanabhan 1995), FMI 2.0 CS."""

    author = "gearbox"
    description = ("Linear time-varying vibration of a multi-mesh gear transmission: 6-DOF rigid "
                   "gears, distributed mesh stiffness, transient or harmonic-balance steady state")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # the order is the message of a missing package: numpy first, then scipy
        # isort: off
        import gearbox.model.settings  # noqa: F401 - numpy: a missing one fails fmi2Instantiate
        import scipy  # noqa: F401 - (steady-state mode): likewise
        from gearbox.fmi import variables as fv
        # isort: on

        self._resources = Path(self.resources)
        self._build = json.loads((self._resources / BUILD_INFO).read_text(encoding="utf-8"))
        self._gears = list(self._build["gear_names"])
        self._meshes = list(self._build["mesh_names"])
        self._params = {name: start for name, _, start, _, _ in fv.PARAMETERS}
        self._params["description"] = self._build["label"]
        self._speed = 0.0
        self._torque = [0.0] * len(self._gears)
        self._ste = [0.0] * len(self._meshes)
        self._out = [0.0] * len(fv.output_names(self._gears, self._meshes))
        self._start_time = 0.0
        self._initialized = False   # after exit_initialization_mode: parameters are fixed
        self._stepper = None
        self._harmonic_rate = 0.0
        self._speed_max = math.inf  # |speed| limit of the step budget, known once configured
        self._config_error = ""     # why the instance cannot step (bad parameters, description)
        self._refused = []          # parameters set after initialisation, reported by do_step
        self._steady_cache = {}
        self._inputs_key = self._inputs_held = None
        self._sub_key = (None, 0)   # ((step, speed, transient), sub-steps) of the last doStep
        from gearbox.core.errors import SolverError
        self._solver_error = SolverError
        self._recorder = None
        self._failures = 0
        self._output_index, self._input_index = {}, {}   # value reference -> position
        self._units = {}                                   # variable name -> SI unit
        inputs = iter(range(len(self._torque) + len(self._ste) + 1))
        outputs = iter(range(len(self._out)))
        for var in fv.fmu_variables(self._gears, self._meshes, self._build["label"]):
            kind = _TYPES[var.type]
            text = f"{var.description} [{var.unit}]" if var.unit else var.description
            extra = {}
            index = None
            if var.causality == "output":
                i = index = next(outputs)
                extra["getter"] = lambda i=i: self._out[i]
                variability = Fmi2Variability.continuous
            elif var.causality == "input":
                i = index = next(inputs)
                extra["getter"] = lambda i=i: self._get_input(i)
                extra["setter"] = lambda value, i=i: self._set_input(i, value)
                variability = Fmi2Variability.continuous
            else:
                extra["getter"] = lambda name=var.name: self._params[name]
                extra["setter"] = lambda value, name=var.name: self._set_param(name, value)
                variability = Fmi2Variability.fixed  # refused after initialisation
            scalar = kind(var.name, causality=_CAUSALITY[var.causality],
                          variability=variability, description=text, **extra)
            self.register_variable(scalar)
            if var.unit and var.type == "Real":
                self._units[var.name] = var.unit
            if index is not None and var.type == "Real":
                table = self._output_index if var.causality == "output" else self._input_index
                table[scalar.value_reference] = index
        self._output_refs = sorted(self._output_index, key=self._output_index.get)
        self._speed_vr = next(vr for vr, i in self._input_index.items() if i == 0)
        self._native = None         # the native layer's step lane (attach_lane)
        self._python_steps = 0      # transient steps taken here (the lane counts its own)

    # -- the native layer's step lane (gearbox.fmi.native_step) ----------------------------
    def attach_lane(self, header):
        """The bridge hands over the native layer's lane header: after each step this class
        takes, the layer may take the next ones in C (the same results, bit for bit)."""
        from gearbox.fmi.native_step import NativeStep
        self._native = NativeStep(header, self._output_index, self._input_index,
                                  len(self._gears))

    def lane_sync(self):
        """Take what the lane did since it was armed (the bridge calls this before any other
        call once the lane has served a step or an input): its inputs, point and outputs.
        Returns the FMU's new time [s], or None when the lane made no step."""
        mode = self._params["ste_mode"]
        if self._recorder is not None:
            try:
                self._native.log_rows(self._recorder)
            except Exception as exc:  # noqa: BLE001 - logging must never break the simulation
                self._failures += 1
                self.log(f"logging the native step's points failed: {self._describe(exc)}",
                         Fmi2Status.error)
        current, point, held = self._native.pull(mode)
        if current is None:
            return None
        g = len(self._gears)
        self._speed, self._torque, self._ste = current[0], current[1:1 + g], current[1 + g:]
        if point is None:
            return None
        # the current inputs: the object the next step passes (its fast check)
        self._stepper.adopt(point, self._inputs() if held is None else held)
        self._out = point.outputs
        return point.t

    # -- variable access ----------------------------------------------------------------------
    # pythonfmu's C layer calls get_real/set_real by name with a list of value references
    # and reads back a list of floats; the base class then calls one getter/setter closure
    # per variable after an isinstance check. Outputs and inputs, the per-step traffic, are
    # served here straight from their lists; any other reference takes the base class's path
    # (same values, same TypeError for a non-Real reference).
    def get_real(self, vrs):
        out, index = self._out, self._output_index
        if type(vrs) is list and vrs == self._output_refs:   # all outputs in order (usual)
            return out[:]
        try:
            return [out[index[vr]] for vr in vrs]
        except KeyError:
            return super().get_real(vrs)

    def set_real(self, vrs, values):
        index = self._input_index
        for vr, value in zip(vrs, values):
            i = index.get(vr)
            if i == 0:                       # the speed, the input a host sets every step
                self._speed = float(value)
            elif i is None:
                super().set_real([vr], [value])
            else:
                self._set_input(i, value)

    # the closures behind every variable (never raise)
    def _get_input(self, i):
        if i == 0:
            return self._speed
        i -= 1
        return self._torque[i] if i < len(self._torque) else self._ste[i - len(self._torque)]

    def _set_input(self, i, value):
        value = float(value)
        if i == 0:
            self._speed = value
        elif i - 1 < len(self._torque):
            self._torque[i - 1] = value
        else:
            self._ste[i - 1 - len(self._torque)] = value

    def _set_param(self, name, value):
        if self._initialized:
            if value != self._params[name]:
                message = (f"parameter {name!r} cannot change after initialisation; the value "
                           f"{value!r} is ignored (it stays {self._params[name]!r})")
                self.log(message, Fmi2Status.error)
                self._refused.append(message)
            return
        self._params[name] = value

    # -- configuration -------------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._start_time = float(start_time)

    def exit_initialization_mode(self):
        """Build the system and stepper; False (fmi2Error in the FMU) when that fails."""
        try:
            self._configure()
        except Exception as exc:  # noqa: BLE001 - reported by every do_step, never raised
            self._config_error = self._describe(exc)
            self.log(f"cannot initialise: {self._config_error}", Fmi2Status.error)
        self._initialized = True
        return not self._config_error

    def check_value(self, vr, value):
        """Why an input value is refused at once (the FMU's setReal returns fmi2Error), or ""."""
        if vr != self._speed_vr or not abs(value) > self._speed_max:
            return ""
        return (f"speed = {value!r} Hz: beyond what the step budget can integrate (|speed| "
                f"<= {self._speed_max:.6g} Hz with max_step = {self._params['max_step']!r} s: "
                f"at most {MAX_SUBSTEPS} sub-steps per doStep)")

    def _substeps(self, h, speed):
        """Sub-steps a step h [s] at speed [Hz] takes: h / max_step, and the fast method's
        phase-step rule for the highest mesh harmonic (a lower bound for rk45's adaptive steps)."""
        st = self._stepper
        n = h / st.options["max_step"]
        rate = self._harmonic_rate
        if rate > 0:
            n = max(n, h * 2.0 * math.pi * abs(speed) * rate
                    / st.options.get("max_phase_step", 2.5))
        return math.ceil(n) if math.isfinite(n) else math.inf

    def _speed_limit(self):
        """Largest |speed| [Hz] one communication step of max_step can integrate in budget."""
        rate = self._harmonic_rate
        if not rate > 0:
            return math.inf
        st = self._stepper
        return (MAX_SUBSTEPS * st.options.get("max_phase_step", 2.5)
                / (2.0 * math.pi * rate * st.options["max_step"]))

    @staticmethod
    def _describe(exc):
        from gearbox.core.errors import SpecError
        if isinstance(exc, SpecError):
            return "; ".join(str(p) for p in exc.problems)
        if type(exc).__module__.startswith("gearbox"):
            return str(exc)
        return "".join(traceback.format_exception(exc)).strip()

    def _problems(self):
        from gearbox.transient.methods import METHODS
        p, out = self._params, []
        choices = {"model": ("LTV", "LTI"), "mode": ("transient", "steady_state"),
                   "ste_mode": ("add", "replace"), "case": ("", "I", "II", "III", "IV"),
                   "method": tuple(sorted(METHODS)), "start": ("rest", "static", "steady"),
                   "gyroscopic": ("", "on", "off")}
        for key, allowed in choices.items():
            if p[key] not in allowed:
                out.append(f"parameter {key}: must be one of {list(allowed)}, got {p[key]!r}")
        if not math.isfinite(p["damping"]):
            out.append(f"parameter damping: must be finite (negative keeps the description's), "
                       f"got {p['damping']!r}")
        if not (math.isfinite(p["max_step"]) and p["max_step"] > 0):
            out.append(f"parameter max_step: must be a finite number > 0 [s], got {p['max_step']!r}")
        if not (0 < p["rtol"] < 1):
            out.append(f"parameter rtol: must be in (0, 1), got {p['rtol']!r}")
        if p["n_mesh_harmonics"] < 1:
            out.append(f"parameter n_mesh_harmonics: must be >= 1, got {p['n_mesh_harmonics']!r}")
        if p["n_shaft_harmonics"] < 0:
            out.append(f"parameter n_shaft_harmonics: must be >= 0, got {p['n_shaft_harmonics']!r}")
        if not p["shaft_cutoff_hz"] >= 0:
            out.append(f"parameter shaft_cutoff_hz: must be >= 0 [Hz] (inf keeps every shaft "
                       f"mode), got {p['shaft_cutoff_hz']!r}")
        return out

    def _load_description(self):
        """(text, label, base_dir) of the ``description`` parameter."""
        from gearbox.io.description_file import description_text
        value = self._params["description"]
        if value in ("", self._build["label"]):
            text = (self._resources / self._build["description_file"]).read_text(encoding="utf-8")
            return text, self._build["label"], str(self._resources)
        text, label = description_text(value)
        base = str(Path(label).resolve().parent) if not label.startswith("embedded:") else None
        return text, label, base

    def _configure(self):
        from gearbox.core.errors import SpecError
        from gearbox.fmi import variables as fv
        from gearbox.io.description_file import parse_text, text_hash
        from gearbox.model import settings as gm
        from gearbox.transient.methods import create_stepper

        problems = self._problems()
        if problems:
            raise SpecError([("parameters", "; ".join(problems), "")])
        text, label, base_dir = self._load_description()
        tx = parse_text(text, label, base_dir=base_dir)
        gears, meshes = list(tx.gear_names), [m.name for m in tx.meshes]
        if gears != self._gears or meshes != self._meshes:
            raise SpecError([("description", f"must have the gears {self._gears} and meshes "
                              f"{self._meshes} this FMU was built with (its variables are fixed); "
                              f"{label} has gears {gears} and meshes {meshes}", label)])
        p = self._params
        self._settings = gm.ModelSettings(model=p["model"],
                                          damping=None if p["damping"] < 0 else float(p["damping"]),
                                          case=p["case"] or None,
                                          gyroscopic={"": None, "on": True,
                                                      "off": False}[p["gyroscopic"]],
                                          shaft_cutoff_hz=float(p["shaft_cutoff_hz"]))
        self._system = gm.build(tx, self._settings, base_dir=base_dir)
        outputs = fv.displacement_names(self._gears)
        if list(self._system.dof_names[:len(outputs)]) != outputs:
            raise SpecError([("description", "the system's first DOFs must be the gears' "
                              f"{outputs[:2]}..., the outputs of this FMU",
                              list(self._system.dof_names[:2]))])
        self._tx, self._description_text, self._description_label = tx, text, label
        self._base_dir = base_dir
        self._description_sha256 = text_hash(text)
        options = {"max_step": float(p["max_step"])}
        if p["method"] != "fast":
            options["rtol"] = float(p["rtol"])
        if p["start"] != "rest":
            # start where the train is (docs/fmu.md): the steady state needs the speed input
            from gearbox.solve.initial_state import initial_state
            if p["start"] == "steady" and not self._speed > 0:
                raise SpecError([("start", "steady needs a speed input > 0 at initialisation",
                                  self._speed)])
            options["q0"], options["qdot0"] = initial_state(
                self._system, self._speed or 1.0, p["start"],
                harmonics=self._harmonic_set() if p["start"] == "steady" else None)
        self._stepper = create_stepper(self._system, p["method"], t0=self._start_time, **options)
        self._harmonic_rate = self._stepper.table.max_rate()
        self._sub_key = (None, 0)           # sub-steps of the new stepper's options
        self._speed_max = self._speed_limit()
        if abs(self._speed) > self._speed_limit():
            raise SpecError([("speed", f"must be at most {self._speed_limit():.6g} Hz in "
                              f"magnitude (the step budget of {MAX_SUBSTEPS} sub-steps per "
                              f"max_step)", repr(self._speed))])
        self._steady_cache = {}
        self._harmonics = self._harmonic_set() if p["mode"] == "steady_state" else None
        self._config_error = ""
        # outputs at the start time reflect the inputs set during initialisation
        self._hold_inputs()
        if p["mode"] == "steady_state" and self._speed > 0:
            self._steady(self._stepper.t, self._stepper.theta)
        self._update_outputs()
        if p["log_path"]:
            self._open_log()

    # -- stepping ----------------------------------------------------------------------------
    def _inputs(self):
        key = (self._speed, tuple(self._torque), tuple(self._ste), self._params["ste_mode"])
        if key != self._inputs_key:   # held inputs rarely all change: reuse the frozen object
            self._inputs_key, self._inputs_held = key, self._make_inputs()
        return self._inputs_held

    def _make_inputs(self):
        import numpy as np

        from gearbox.transient.stepper import StepInputs
        torque, ste = np.array(self._torque, dtype=float), np.array(self._ste, dtype=float)
        torque.flags.writeable = ste.flags.writeable = False  # states share them
        return StepInputs(float(self._speed), torque, ste, self._params["ste_mode"])

    def _hold_inputs(self):
        """Make the stepper's held inputs the current ones (they define the outputs' STE)."""
        from dataclasses import replace
        st = self._stepper
        st.set_state(replace(st.get_state(), inputs=self._inputs()))

    def _bad_inputs(self):
        bad = [("speed", self._speed)] if not math.isfinite(self._speed) else []
        bad += [(f"{g}.torque", v) for g, v in zip(self._gears, self._torque) if not math.isfinite(v)]
        bad += [(f"{m}.ste", v) for m, v in zip(self._meshes, self._ste) if not math.isfinite(v)]
        return ", ".join(f"{n} = {v!r}" for n, v in bad)

    def do_step(self, current_time, step_size):
        try:
            return self._do_step(current_time, step_size)
        except Exception as exc:  # noqa: BLE001 - an exception here would be fmi2Fatal
            return self._discard(f"step from t = {current_time!r} s failed: {self._describe(exc)}")

    def _discard(self, message):
        self._failures += 1
        self.log(message, Fmi2Status.error)
        if self._recorder is not None:
            self._event(message, "error")
        return False

    def _do_step(self, current_time, step_size):
        SolverError = self._solver_error
        if self._config_error:
            return self._discard(f"the instance is not configured: {self._config_error}")
        if not self._initialized or self._stepper is None:
            return self._discard("doStep before exitInitializationMode")
        if self._refused:
            message = "; ".join(self._refused)
            self._refused = []
            return self._discard(f"step refused: {message}")
        if not (math.isfinite(step_size) and step_size > 0):
            return self._discard(f"step size must be a finite number > 0 [s], got {step_size!r}")
        st = self._stepper
        t = st.point.t
        if not math.isfinite(current_time) or abs(current_time - t) > 1e-9 * max(1.0, abs(t)):
            return self._discard(f"communication time t = {current_time!r} s differs from the "
                                 f"FMU's time {t!r} s (restore a state to step from elsewhere)")
        # one sum is finite for finite inputs (or overflows to inf: then the detailed check)
        bad = (self._bad_inputs() if not math.isfinite(self._speed + sum(self._torque)
                                                        + sum(self._ste)) else "")
        if bad:
            return self._discard(f"non-finite inputs at t = {current_time!r} s: {bad}")
        transient = self._params["mode"] == "transient"
        sub_key = (step_size, self._speed, transient)
        if sub_key == self._sub_key[0]:      # the same step and speed as last time (usual)
            n_sub = self._sub_key[1]
        else:
            n_sub = self._substeps(step_size, self._speed) if transient else 1
            self._sub_key = (sub_key, n_sub)
        if n_sub > MAX_SUBSTEPS:
            return self._discard(f"a step of {step_size!r} s at speed {self._speed!r} Hz needs "
                                 f"{n_sub:.3g} sub-steps, more than the budget of {MAX_SUBSTEPS}; "
                                 f"step at most {step_size * MAX_SUBSTEPS / n_sub:.3g} s")
        t1 = current_time + step_size
        recorder = self._recorder
        if recorder is not None:
            wall = time.perf_counter()
        try:
            if transient:
                st.advance(t1, self._inputs())
            else:
                # theta: the exact integral of the held speed, as the stepper would compute it
                theta = st.theta + math.pi * (t1 - st.t) * (2.0 * self._speed)
                self._steady(t1, theta)
        except SolverError as exc:
            return self._discard(f"solver failed at t = {current_time!r} s: {exc}")
        self._update_outputs()
        if recorder is not None:
            self._log_step(time.perf_counter() - wall)
        if self._native is not None and transient:
            self._native.arm(st, self._speed, self._torque, self._ste, self._out, recorder,
                             self._params["ste_mode"], self._speed_max, MAX_SUBSTEPS)
        self._python_steps += 1
        return True

    def _steady(self, t, theta):
        """Set the stepper's state to the harmonic-balance solution at the held inputs."""
        from dataclasses import replace

        import numpy as np

        from gearbox.core.errors import SolverError
        if not self._speed > 0:
            raise SolverError(f"steady_state mode needs a speed > 0 Hz, got {self._speed!r}")
        key = (self._speed, tuple(self._torque), tuple(self._ste))
        solution = self._steady_cache.get(key)
        if solution is None:
            solution = self._steady_solution()
            if len(self._steady_cache) > 64:
                self._steady_cache.clear()
            self._steady_cache[key] = solution
        # the harmonic balance's phase is theta = 2 pi f t: sample it at the current angle
        t_equiv = [theta / (2.0 * math.pi * self._speed)]
        q = solution.time_history(t_equiv)[1][:, 0]
        v = solution.time_history(t_equiv, derivative=1)[1][:, 0]
        st = self._stepper
        q, v = np.array(q), np.array(v)
        q.flags.writeable = v.flags.writeable = False
        st.set_state(replace(st.get_state(), t=float(t), theta=float(theta), q=q, qdot=v,
                             inputs=self._inputs()))

    def _steady_solution(self):
        """Harmonic balance (eqs. 31-38) at the current speed with the held inputs as constants."""
        from dataclasses import replace

        from gearbox.core.fourier import FourierSeries
        from gearbox.solve import harmonic_balance as hb
        system, N = self._system, self._system.period_revs
        add = self._params["ste_mode"] == "add"
        meshes = tuple(replace(m, ste=(m.ste + e) if add else FourierSeries.constant(e, N))
                       if (e != 0.0 or not add) else m for m, e in zip(system.meshes, self._ste))
        system = replace(system, meshes=meshes)
        force = {f"{g}.theta_z": FourierSeries.constant(tau, N)
                 for g, tau in zip(self._gears, self._torque) if tau != 0.0}
        return hb.solve(system, self._speed, self._harmonics, external_force=force or None)

    def _harmonic_set(self):
        """The paper's set (eq. 38) of every mesh with n_mesh_harmonics and n_shaft_harmonics,
        plus every order the excitation contains: the rule of the library and the CLI
        (:func:`gearbox.solve.harmonic_sets.paper_harmonic_set`)."""
        from gearbox.solve.harmonic_sets import paper_harmonic_set
        return paper_harmonic_set(self._tx, int(self._params["n_mesh_harmonics"]),
                                  int(self._params["n_shaft_harmonics"]), system=self._system,
                                  include_excitation=True)

    def _update_outputs(self):
        # order of fmu_variables.output_names: theta, q, q', then (dte, force) of each mesh;
        # q and q' of the gears only: a Craig-Bampton system's shaft modal coordinates follow
        # the gear DOFs (checked in _configure) and stay internal state. Built as a list from
        # the arrays' own floats (tolist: the same values as the arrays hold)
        o = self._stepper.outputs()
        n = 6 * len(self._gears)
        out = [o.theta]
        out += o.displacement[:n].tolist()
        out += o.velocity[:n].tolist()
        dte, force = o.transmission_error, o.mesh_force
        if dte.size == 1:
            out.append(dte.item())
            out.append(force.item())
        else:
            for pair in zip(dte.tolist(), force.tolist()):
                out += pair
        self._out = out

    # -- state --------------------------------------------------------------------------------
    def _get_fmu_state(self):
        return {"stepper": None if self._stepper is None else self._stepper.serialize(),
                "adapter": {"params": dict(self._params), "speed": self._speed,
                            "torque": list(self._torque), "ste": list(self._ste),
                            "start_time": self._start_time, "initialized": self._initialized,
                            "config_error": self._config_error, "refused": list(self._refused),
                            "out": list(self._out)}}

    def _set_fmu_state(self, state):
        try:
            a = state["adapter"]
            changed = a["params"] != self._params or self._stepper is None
            self._params = dict(a["params"])
            self._speed, self._torque, self._ste = a["speed"], list(a["torque"]), list(a["ste"])
            self._start_time = a["start_time"]
            self._refused = list(a["refused"])
            if a["initialized"] and changed and not a["config_error"]:
                recorder, self._recorder = self._recorder, None
                self._configure_keep_log(recorder)
            self._initialized, self._config_error = a["initialized"], a["config_error"]
            if state["stepper"] is not None and self._stepper is not None:
                self._stepper.deserialize(state["stepper"])
            self._out = list(a["out"])
            if self._recorder is not None:
                self._event(f"state restored to t = {self._stepper.t!r} s", "info")
        except Exception as exc:  # noqa: BLE001 - the FMU's bridge restores the previous state
            self._config_error = f"restoring a state failed: {self._describe(exc)}"
            raise ValueError(self._config_error) from None

    def _configure_keep_log(self, recorder):
        log_path, self._params["log_path"] = self._params["log_path"], ""
        try:
            self._configure()
        finally:
            self._params["log_path"] = log_path
            self._recorder = recorder

    @staticmethod
    def _fmu_state_to_bytes(state):
        header = json.dumps(state["adapter"]).encode("utf-8")
        stepper = state["stepper"] or b""
        return _STATE_MAGIC + struct.pack("<II", len(header), len(stepper)) + header + stepper

    @staticmethod
    def _fmu_state_from_bytes(data):
        data = bytes(data)
        m = len(_STATE_MAGIC)
        if data[:m] != _STATE_MAGIC:
            raise ValueError("not a serialized gearbox FMU state")
        n_header, n_stepper = struct.unpack("<II", data[m:m + 8])
        header = json.loads(data[m + 8:m + 8 + n_header].decode("utf-8"))
        stepper = data[m + 8 + n_header:m + 8 + n_header + n_stepper]
        return {"adapter": header, "stepper": stepper or None}

    # -- logging ------------------------------------------------------------------------------
    def _open_log(self):
        """Log the run with the library's transient-run layout (gearbox.io.runlog), so that
        ``gearbox replay`` re-drives the same stepper with the logged inputs."""
        from gearbox.io.runlog import TransientLog
        p = self._params
        metadata = {f"fmu.{k}": v for k, v in p.items()}
        metadata.update({"fmu.instance_name": self.instance_name, "fmu.guid": self._guid(),
                         "fmu.resources_sha256": _resources_sha256(self._resources),
                         "fmu.build_description_label": self._build["label"],
                         "fmu.speed_interpolation": "hold"})
        created = self.__dict__.setdefault("_created_logs", set())   # paths this instance wrote
        self._recorder = TransientLog(
            p["log_path"], stepper=self._stepper, description_text=self._description_text,
            model_settings=self._settings, communication_step_s=None,
            description_label=self._description_label, base_dir=self._base_dir, kind="fmu",
            solver_extra={"mode": p["mode"]}, metadata=metadata,
            overwrite=bool(p["log_overwrite"]) or p["log_path"] in created, follow_symlinks=False)
        created.add(p["log_path"])
        self._event(f"initialised: {self._description_label}, mode {p['mode']}, model "
                    f"{p['model']}, method {p['method']}", "info")

    def _guid(self):
        """The FMU's GUID: from modelDescription.xml where the host unpacked it next to
        resources/, else from the native layer's configuration (resources/gearbox_fmi2.cfg),
        which every built FMU carries; "" for the build-time instance."""
        try:
            import xml.etree.ElementTree as ET
            return ET.parse(self._resources.parent / "modelDescription.xml").getroot().get(
                "guid", "")
        except Exception:  # noqa: BLE001 - not unpacked next to resources/ by every host
            pass
        try:
            text = (self._resources / "gearbox_fmi2.cfg").read_text(encoding="utf-8")
        except OSError:
            return ""
        return next((line[5:].strip() for line in text.splitlines()
                     if line.startswith("guid=")), "")

    def _event(self, message, level):
        try:
            self._recorder.event(message, level)
        except Exception:  # noqa: BLE001 - logging must never break the simulation
            pass

    def _log_step(self, wall):
        st = self._stepper
        self._recorder.record(st.point.inputs, st, None, wall)

    def _close_log(self):
        recorder, self._recorder = self._recorder, None
        if recorder is not None:
            recorder.finish("ok" if not self._failures else "error",
                            {"failed_steps": self._failures})

    def terminate(self):
        try:
            self._close_log()
        except Exception as exc:  # noqa: BLE001
            self.log(f"finishing the log failed: {self._describe(exc)}", Fmi2Status.error)
        native = self._native
        if native is not None:
            lane, total = native.lane_steps, native.lane_steps + self._python_steps
            self.log(f"{lane} of {total} communication steps taken by the native step"
                     + ("" if native.enabled else " (GEARBOX_FMU_NATIVE_STEP=0)"))

    def __del__(self):
        try:
            self._close_log()
        except Exception:  # noqa: BLE001 - interpreter shutdown or a reset
            pass

    def to_xml(self, model_options=None):
        # pythonfmu writes no ModelStructure/InitialUnknowns, which fmpy validate requires
        root = super().to_xml(model_options if model_options is not None else {})
        # nor units: declare each SI unit once (UnitDefinitions comes right after CoSimulation
        # in the FMI 2.0 schema) and name it on each Real variable that has one
        units = sorted(set(self._units.values()))
        if units:
            definitions = Element("UnitDefinitions")
            for unit in units:
                SubElement(definitions, "Unit", attrib={"name": unit})
            position = list(root).index(root.find("CoSimulation")) + 1
            root.insert(position, definitions)
            for scalar in root.find("ModelVariables"):
                real = scalar.find("Real")
                unit = self._units.get(scalar.get("name"))
                if real is not None and unit:
                    real.set("unit", unit)
        structure = root.find("ModelStructure")
        initial_unknowns = SubElement(structure, "InitialUnknowns")
        for index, variable in enumerate(self.vars.values(), start=1):
            if variable.causality == Fmi2Causality.output:
                SubElement(initial_unknowns, "Unknown", attrib={"index": str(index)})
        return root
