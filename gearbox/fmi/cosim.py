"""Co-simulation of coupled FMUs under two independent masters: libcosim and fmpy.

The gearbox FMU must behave the same under any FMI 2.0 co-simulation master. This module runs a
system of FMUs (instances, connections output -> input, parameters) under

- libcosim, the Open Simulation Platform's C++ master, through ``libcosimpy`` (PyPI), and
- fmpy's ``FMU2Slave``, stepped in lockstep by :func:`run_with_fmpy`, which reproduces
  libcosim's fixed-step algorithm call for call,

so that the two results can be compared to machine precision.

Coupling scheme (libcosim ``fixed_step_algorithm``, reproduced by :func:`run_with_fmpy`)
------------------------------------------------------------------------------------------
Time is integer nanoseconds, t_k = k * h_ns; an FMU sees ``t_k = (k h_ns) / 1e9`` and the step
size ``t_{k+1} - t_k`` computed in double, as libcosim's ``to_double_duration`` does.

1. Instantiate every FMU, set the parameters (in the instantiated state), then for each FMU
   ``fmi2SetupExperiment(start=0, no stop time)``, ``fmi2EnterInitializationMode`` and read.
2. N times (N = number of instances): every FMU sets its pending inputs and is read; then all
   connections copy output -> pending input (this propagates initial values along chains).
3. Every FMU sets its pending inputs, ``fmi2ExitInitializationMode``, is read; transfer.
   The values read now are the samples at t_0.
4. Each step (Jacobi): every FMU sets its pending inputs, ``fmi2DoStep(t_k, dt_k)``, is read;
   then all connections transfer. An input therefore holds the upstream output at t_k during
   the step [t_k, t_k+1]: each connection adds one step of delay to direct-feedthrough paths.

Both runners start a fresh, isolated Python process by default (``isolate=True``) that runs
:mod:`gearbox.fmi.cosim_worker` and writes its arrays to an ``.npz`` file: a crash of a native
master or FMU then fails one call with :class:`CosimulationError`, not the caller's process,
and every run starts with fresh ``sys.modules`` (pythonfmu FMUs share the host interpreter).

This module imports neither pythonfmu nor libcosimpy at import time.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..core.errors import GearboxError, Problem, SpecError
from .source_files import SOURCES

__all__ = ["CosimulationError", "build_python_fmu", "build_signal_source_fmu",
           "run_with_second_master", "run_with_fmpy", "SIGNAL_SOURCE_SCRIPT"]

#: The slave script of the signal source FMU (in the source tree, next to the gearbox FMU's).
SIGNAL_SOURCE_SCRIPT = SOURCES / "signal_source.py"
#: Module name the signal source is built under; unique because FMUs share ``sys.modules``.
SIGNAL_SOURCE_MODULE = "gearbox_signal_source"

_NANOSECONDS_PER_SECOND = 1_000_000_000
_TYPES = ("Real", "Integer", "Boolean", "String")


class CosimulationError(GearboxError, RuntimeError):
    """A master or an FMU failed while building, initializing or stepping a co-simulation."""


# --------------------------------------------------------------------------------------------
# Building pythonfmu FMUs
# --------------------------------------------------------------------------------------------

def build_python_fmu(script, dest_dir, module_name: str | None = None,
                     project_files=(), timeout: float = 120.0) -> Path:
    """Build a pythonfmu co-simulation FMU from a slave script, in a separate process.

    The build imports the script and inserts its folder into ``sys.path``; doing it in a child
    process keeps the caller's ``sys.modules`` clean, so an FMU later loaded in the caller runs
    the code it was built from.

    Parameters
    ----------
    script : path-like
        Python file defining exactly one ``pythonfmu.Fmi2Slave`` subclass.
    dest_dir : path-like
        Folder that receives ``<ClassName>.fmu`` (created if missing).
    module_name : str, optional
        Module name inside the FMU (default: the script's stem). Give it a unique name.
    project_files : sequence of path-like
        Extra files or folders copied into the FMU's ``resources/``.
    timeout : float
        Seconds before the build is abandoned.

    Returns
    -------
    Path
        The built FMU, with ``canGetAndSetFMUstate``, ``canSerializeFMUstate`` and
        ``needsExecutionTool=false``.
    """
    script = Path(script).resolve()
    dest_dir = Path(dest_dir).resolve()
    module_name = module_name or script.stem
    problems = []
    if not script.is_file():
        problems.append(Problem("script", "must be an existing file", str(script)))
    if not module_name.isidentifier():
        problems.append(Problem("module_name", "must be a Python identifier", module_name))
    if problems:
        raise SpecError(problems)
    dest_dir.mkdir(parents=True, exist_ok=True)
    code = ("import sys\nfrom pythonfmu import FmuBuilder\n"
            "path = FmuBuilder.build_FMU(sys.argv[1], dest=sys.argv[2], project_files=sys.argv[3:],"
            " canGetAndSetFMUstate=True, canSerializeFMUstate=True, needsExecutionTool=False)\n"
            "print(path)\n")
    with tempfile.TemporaryDirectory(prefix="gearbox_fmu_build_") as work:
        staged = Path(work) / f"{module_name}.py"
        shutil.copy2(script, staged)
        completed = _run_child([sys.executable, "-c", code, str(staged), str(dest_dir),
                                *[str(Path(p).resolve()) for p in project_files]],
                               cwd=work, timeout=timeout, what=f"building {script.name}")
    lines = completed.stdout.strip().splitlines()
    fmu = Path(lines[-1]) if lines else Path()
    if not fmu.is_absolute():
        fmu = dest_dir / fmu.name
    if not fmu.is_file():
        raise CosimulationError(f"building {script.name} printed no FMU path:\n{completed.stdout}")
    from .native import install_native_layer
    return install_native_layer(fmu)


def build_signal_source_fmu(dest_dir) -> Path:
    """Build the signal source FMU (``fmu_src/signal_source.py``) into ``dest_dir``.

    Returns
    -------
    Path
        ``dest_dir/GearboxSignalSource.fmu``: parameters ``speed_*``/``torque_*`` choose a
        constant, ramp, step or sine; outputs ``speed`` [Hz], ``angle`` [rev], ``torque`` [N m].
    """
    if not SIGNAL_SOURCE_SCRIPT.is_file():
        raise GearboxError(f"signal source script not found at {SIGNAL_SOURCE_SCRIPT}: the "
                           "installation is incomplete (reinstall gearbox)")
    return build_python_fmu(SIGNAL_SOURCE_SCRIPT, dest_dir, module_name=SIGNAL_SOURCE_MODULE)


# --------------------------------------------------------------------------------------------
# Public runners
# --------------------------------------------------------------------------------------------

def run_with_second_master(fmus, connections, parameters, outputs, step_size, stop_time, *,
                           isolate: bool = True, timeout: float = 600.0) -> dict:
    """Run coupled FMUs under libcosim (``libcosimpy``) with its fixed-step algorithm.

    Parameters
    ----------
    fmus : dict[str, path-like]
        Instance name -> FMU file. One FMU file may back several instances.
    connections : sequence of (str, str, str, str)
        ``(source_instance, source_output, target_instance, target_input)``; types must match.
    parameters : dict[(str, str), float | int | bool | str]
        ``(instance, variable)`` -> value, set before initialization.
    outputs : sequence of (str, str)
        ``(instance, variable)`` pairs to record at every communication point.
    step_size : float
        Communication step h; must be a whole number of nanoseconds. [s]
    stop_time : float
        End time; must be a whole number of steps. [s]
    isolate : bool
        Run the master in a fresh Python process (default) so a native crash raises
        :class:`CosimulationError` here instead of killing the caller.
    timeout : float
        Seconds of wall clock before an isolated run is killed.

    Returns
    -------
    dict[str, numpy.ndarray]
        ``"time"`` -> (n_steps + 1,) communication points [s], and ``"instance.variable"`` ->
        (n_steps + 1,) recorded values (float64; Integer variables converted; Real and Integer
        variables only).

    Raises
    ------
    SpecError
        Unknown instance or variable, wrong causality or type, double-driven input, step size
        or stop time not representable.
    CosimulationError
        The master or an FMU failed, or the isolated process crashed.
    """
    request = _prepare(fmus, connections, parameters, outputs, step_size, stop_time)
    return _dispatch("libcosim", request, isolate, timeout)


def run_with_fmpy(fmus, connections, parameters, outputs, step_size, stop_time, *,
                  isolate: bool = True, timeout: float = 600.0) -> dict:
    """Run coupled FMUs through fmpy ``FMU2Slave`` instances with libcosim's coupling scheme.

    Same arguments, checks and result as :func:`run_with_second_master`; the call sequence is
    the one in this module's docstring, so for deterministic FMUs both results agree to the
    last bit.
    """
    request = _prepare(fmus, connections, parameters, outputs, step_size, stop_time)
    return _dispatch("fmpy", request, isolate, timeout)


# --------------------------------------------------------------------------------------------
# Validation, shared by both runners
# --------------------------------------------------------------------------------------------

def _prepare(fmus, connections, parameters, outputs, step_size, stop_time) -> dict:
    """Check the system description and resolve names to value references (a JSON-able dict)."""
    from fmpy import read_model_description

    problems = []
    variables = {}  # instance -> {name: (value_reference, type, causality)}
    paths = {}
    if not isinstance(fmus, dict) or not fmus:
        raise SpecError(Problem("fmus", "must be a non-empty dict instance -> FMU path", fmus))
    descriptions = {}
    for instance, path in fmus.items():
        where = f"fmus[{instance!r}]"
        if not isinstance(instance, str) or not instance or not instance.isascii() \
                or any(c in instance for c in " .\t\n"):
            problems.append(Problem(where, "instance name must be non-empty ASCII without "
                                    "spaces or dots", instance))
            continue
        path = Path(path).resolve()
        if not path.is_file():
            problems.append(Problem(where, "must be an existing .fmu file", str(path)))
            continue
        if not str(path).isascii():
            # pythonfmu FMUs crashed at instantiation when unpacked under non-ASCII paths.
            problems.append(Problem(where, "path must be ASCII", str(path)))
            continue
        if str(path) not in descriptions:
            try:
                descriptions[str(path)] = read_model_description(str(path))
            except Exception as exc:  # noqa: BLE001 - any unreadable FMU is a user error
                problems.append(Problem(where, f"unreadable FMU ({exc})", str(path)))
                continue
        description = descriptions[str(path)]
        if description.fmiVersion != "2.0" or description.coSimulation is None:
            problems.append(Problem(where, "must be an FMI 2.0 co-simulation FMU", str(path)))
            continue
        paths[instance] = str(path)
        variables[instance] = {v.name: (v.valueReference, v.type, v.causality)
                               for v in description.modelVariables if v.type in _TYPES}

    def lookup(where, instance, name):
        if instance not in variables:
            if instance not in fmus:
                problems.append(Problem(where, "unknown instance", instance))
            return None
        if name not in variables[instance]:
            problems.append(Problem(where, f"no variable of instance {instance!r} is named so",
                                    name))
            return None
        return variables[instance][name]

    resolved_connections, driven = [], {}
    for i, connection in enumerate(connections):
        where = f"connections[{i}]"
        if len(connection) != 4:
            problems.append(Problem(where, "must be (src_instance, src_var, dst_instance, "
                                    "dst_var)", connection))
            continue
        source_instance, source_name, target_instance, target_name = connection
        source = lookup(where + ".source", source_instance, source_name)
        target = lookup(where + ".target", target_instance, target_name)
        if source is not None and source[2] != "output":
            problems.append(Problem(where + ".source", "must be an output", source_name))
        if target is not None and target[2] != "input":
            problems.append(Problem(where + ".target", "must be an input", target_name))
        if source is None or target is None:
            continue
        if source[1] != target[1]:
            problems.append(Problem(where, "source and target types must match",
                                    f"{source[1]} -> {target[1]}"))
        key = (target_instance, target_name)
        if key in driven:
            problems.append(Problem(where + ".target", f"input already driven by "
                                    f"connections[{driven[key]}]", ".".join(key)))
        driven[key] = i
        resolved_connections.append([source_instance, source[0], target_instance, target[0],
                                     target[1]])

    resolved_parameters = []
    for key, value in dict(parameters or {}).items():
        where = f"parameters[{key!r}]"
        if not (isinstance(key, tuple) and len(key) == 2):
            problems.append(Problem(where, "key must be (instance, variable)", key))
            continue
        found = lookup(where, *key)
        if found is None:
            continue
        vr, kind, causality = found
        if causality not in ("parameter", "input"):
            problems.append(Problem(where, "must be a parameter or an input", causality))
            continue
        checked = _check_value(kind, value)
        if checked is None:
            problems.append(Problem(where, f"must be of type {kind}", value))
            continue
        resolved_parameters.append([key[0], vr, kind, checked])

    resolved_outputs = []
    for i, item in enumerate(outputs):
        where = f"outputs[{i}]"
        if len(item) != 2:
            problems.append(Problem(where, "must be (instance, variable)", item))
            continue
        found = lookup(where, *item)
        if found is None:
            continue
        if found[1] not in ("Real", "Integer"):
            # libcosim's time-series observer records Real and Integer variables only.
            problems.append(Problem(where, "only Real and Integer variables can be recorded",
                                    ".".join(item)))
            continue
        resolved_outputs.append([item[0], found[0], found[1], f"{item[0]}.{item[1]}"])
    if len({o[3] for o in resolved_outputs}) != len(resolved_outputs):
        problems.append(Problem("outputs", "must not repeat a variable", list(outputs)))

    step_ns = n_steps = None
    if not (isinstance(step_size, (int, float)) and math.isfinite(step_size) and step_size > 0):
        problems.append(Problem("step_size", "must be a finite number > 0 [s]", step_size))
    else:
        step_ns = round(step_size * _NANOSECONDS_PER_SECOND)
        # libcosim counts time in integer nanoseconds; a step it cannot represent would be
        # silently rounded there and not here.
        if step_ns < 1 or abs(step_ns - step_size * _NANOSECONDS_PER_SECOND) > 1e-6 * step_ns:
            problems.append(Problem("step_size", "must be a whole number of nanoseconds [s]",
                                    step_size))
        elif not (isinstance(stop_time, (int, float)) and math.isfinite(stop_time)
                  and stop_time >= step_size):
            problems.append(Problem("stop_time", "must be a finite number >= step_size [s]",
                                    stop_time))
        else:
            n_steps = round(stop_time / step_size)
            if abs(n_steps * step_size - stop_time) > 1e-9 * stop_time:
                problems.append(Problem("stop_time", "must be a whole number of steps [s]",
                                        stop_time))
    if problems:
        raise SpecError(problems)
    return {"fmus": paths, "connections": resolved_connections,
            "parameters": resolved_parameters, "outputs": resolved_outputs,
            "step_ns": step_ns, "n_steps": n_steps}


def _check_value(kind, value):
    """The value converted for JSON and FMI, or None if it does not fit the variable type."""
    if kind == "Real" and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if kind == "Integer" and isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return int(value) if -2**31 <= int(value) < 2**31 else None
    if kind == "Boolean" and isinstance(value, (bool, np.bool_)):
        return bool(value)
    if kind == "String" and isinstance(value, str):
        return value
    return None


# --------------------------------------------------------------------------------------------
# Process isolation
# --------------------------------------------------------------------------------------------

def _dispatch(master: str, request: dict, isolate: bool, timeout: float) -> dict:
    from . import cosim_worker as _cosim_worker

    if not isolate:
        try:
            return _cosim_worker.WORKERS[master](request)
        except _cosim_worker.WorkerError as exc:
            raise CosimulationError(str(exc)) from exc
    with tempfile.TemporaryDirectory(prefix=f"gearbox_cosim_{master}_") as work:
        request_file, result_file = Path(work) / "request.json", Path(work) / "result.npz"
        request_file.write_text(json.dumps(request))
        # -I: no PYTHONPATH, no script folder on sys.path, and the worker does not import the
        # gearbox package, so an FMU imports its own copy of it. libcosim unpacks FMUs under
        # $TMPDIR and leaves them behind when a run fails: point it into the folder removed here.
        _run_child([sys.executable, "-I", _cosim_worker.__file__, master, str(request_file),
                    str(result_file)], cwd=work, timeout=timeout, what=f"{master} run",
                   extra_env={"TMPDIR": work})
        with np.load(result_file) as data:
            return {key: data[key] for key in data.files}


def _run_child(command, cwd, timeout, what, extra_env=None) -> subprocess.CompletedProcess:
    env = {**os.environ, **(extra_env or {})}
    try:
        completed = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True,
                                   timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        raise CosimulationError(f"{what} exceeded {timeout} s") from exc
    if completed.returncode != 0:
        code = completed.returncode
        cause = (f"killed by signal {signal.Signals(-code).name}" if code < 0
                 else f"exit status {code}")
        tail = "\n".join((completed.stdout + completed.stderr).strip().splitlines()[-30:])
        raise CosimulationError(f"{what} failed ({cause}):\n{tail}")
    return completed
