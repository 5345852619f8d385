"""Workers of :mod:`gearbox.fmi.cosim`: run one co-simulation under libcosim or fmpy.

Run as a script in an isolated interpreter (``python -I _cosim_worker.py MASTER REQUEST RESULT``)
it reads the resolved request (JSON), runs it and writes the arrays to an ``.npz`` file. It is
self-contained on purpose: it imports neither the ``gearbox`` package nor pythonfmu, so a
pythonfmu FMU that ships its own copy of ``gearbox`` in ``resources/`` imports that copy (all
pythonfmu FMUs share the host's ``sys.modules``, and a module imported by the host would win).
``-I`` also keeps the script's folder off ``sys.path``, so the package's modules cannot shadow
an FMU's imports. The coupling scheme is described in :mod:`gearbox.fmi.cosim`.
"""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np

_NANOSECONDS_PER_SECOND = 1_000_000_000


class WorkerError(RuntimeError):
    """A master or an FMU failed; the message is what the caller should see."""


def time_points(step_ns: int, n_steps: int) -> np.ndarray:
    # libcosim: to_double_time_point = double(count of ns) / 1e9
    return np.array([(k * step_ns) / _NANOSECONDS_PER_SECOND for k in range(n_steps + 1)])



def libcosim_worker(request: dict) -> dict:
    """Run the request under libcosim's fixed-step algorithm and read a time-series observer."""
    import ctypes

    from libcosimpy import _internal
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    def fail(what):
        raise WorkerError(f"libcosim: {what}: {_internal.get_last_error_message()}")

    log_output_level(CosimLogLevel.WARNING)
    step_ns, n_steps = request["step_ns"], request["n_steps"]
    execution = CosimExecution.from_step_size(step_size=step_ns)
    slaves, index = [], {}
    for instance, path in request["fmus"].items():
        slave = CosimLocalSlave(fmu_path=path, instance_name=instance)
        slaves.append(slave)  # keep the wrapper alive as long as the execution
        index[instance] = execution.add_local_slave(local_slave=slave)
        if index[instance] < 0:
            fail(f"loading {path} as {instance!r}")
    setters = {"Real": execution.real_initial_value, "Integer": execution.integer_initial_value,
               "Boolean": execution.boolean_initial_value,
               "String": execution.string_initial_value}
    for instance, vr, kind, value in request["parameters"]:
        if not setters[kind](index[instance], vr, value):
            fail(f"setting {instance}[{vr}] = {value!r}")
    connect = {"Real": execution.connect_real_variables,
               "Integer": execution.connect_integer_variables,
               "Boolean": execution.connect_boolean_variables,
               "String": execution.connect_string_variables}
    for source, source_vr, target, target_vr, kind in request["connections"]:
        if connect[kind](index[source], source_vr, index[target], target_vr) != 0:
            fail(f"connecting {source}[{source_vr}] -> {target}[{target_vr}]")
    # The default time-series observer keeps only the last 10 000 samples in some libcosim
    # versions; size the buffer for the whole run.
    observer = CosimObserver.create_time_series(buffer_size=n_steps + 1)
    if not execution.add_observer(observer=observer):
        fail("adding the observer")
    kinds = {"Real": CosimVariableType.REAL, "Integer": CosimVariableType.INTEGER}
    for instance, vr, kind, _ in request["outputs"]:
        if not observer.start_time_series(index[instance], vr, kinds[kind]):
            fail(f"observing {instance}[{vr}]")
    if not execution.step(step_count=n_steps):
        fail(f"stepping (status {execution.status()})")
    if execution.status().current_time != n_steps * step_ns:
        raise WorkerError(f"libcosim stopped at {execution.status().current_time} ns, "
                          f"expected {n_steps * step_ns} ns")

    # libcosimpy 0.0.6 trims its sample arrays by counting step numbers equal to 0, which
    # drops one real sample whenever step 0 is included; read the C API directly instead.
    library = _internal.libcosimc()
    result = {"time": time_points(step_ns, n_steps)}
    count = n_steps + 1
    for instance, vr, kind, key in request["outputs"]:
        ctype = ctypes.c_double if kind == "Real" else ctypes.c_int
        function = "cosim_observer_slave_get_real_samples" if kind == "Real" else \
            "cosim_observer_slave_get_integer_samples"
        samples = (ctype * count)()
        steps = (ctypes.c_int64 * count)()
        times = (ctypes.c_int64 * count)()
        read = library[function]  # a fresh function pointer: libcosimpy's keeps its argtypes
        read.restype = ctypes.c_int64
        read.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64,
                         ctypes.c_size_t, ctypes.POINTER(ctype), ctypes.POINTER(ctypes.c_int64),
                         ctypes.POINTER(ctypes.c_int64)]
        got = read(ctypes.cast(observer.ptr(), ctypes.c_void_p), index[instance], vr, 0, count,
                   samples, steps, times)
        if got != count or list(steps) != list(range(count)):
            raise WorkerError(f"libcosim observer returned {got} samples of {key}, "
                              f"expected steps 0..{n_steps}")
        if list(times) != [k * step_ns for k in range(count)]:
            raise WorkerError(f"libcosim observer time points of {key} are not k*h")
        result[key] = np.array(samples[:], dtype=float)
    del observer, execution, slaves
    return result


def fmpy_worker(request: dict) -> dict:
    """Step fmpy FMU2Slave instances in libcosim's order (see :mod:`gearbox.fmi.cosim`)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    step_ns, n_steps = request["step_ns"], request["n_steps"]
    unzipped, slaves = {}, {}
    getters = {"Real": "getReal", "Integer": "getInteger", "Boolean": "getBoolean",
               "String": "getString"}
    setters = {"Real": "setReal", "Integer": "setInteger", "Boolean": "setBoolean",
               "String": "setString"}
    # Variables read after every call (connection sources and recorded outputs), per instance
    # and type, and the latest values read: libcosim's "get cache".
    exposed = {instance: {} for instance in request["fmus"]}
    for source, vr, _, _, kind in request["connections"]:
        exposed[source].setdefault(kind, []).append(vr)
    for instance, vr, kind, _ in request["outputs"]:
        exposed[instance].setdefault(kind, []).append(vr)
    exposed = {i: {k: sorted(set(v)) for k, v in kinds.items()} for i, kinds in exposed.items()}
    cache = {instance: {} for instance in request["fmus"]}
    pending = {instance: {} for instance in request["fmus"]}  # kind -> {vr: value}

    def call(instance, method, *args):
        try:
            return getattr(slaves[instance], method)(*args)
        except Exception as exc:  # fmpy raises FMICallException for discard/error/fatal
            raise WorkerError(f"fmpy: {instance}.{method}{args}: {exc}") from exc

    def set_pending(instance):
        for kind, values in pending[instance].items():
            if values:
                call(instance, setters[kind], list(values), list(values.values()))
        pending[instance] = {}

    def get_exposed(instance):
        for kind, vrs in exposed[instance].items():
            cache[instance].update(zip(vrs, call(instance, getters[kind], vrs)))

    def transfer():
        for source, source_vr, target, target_vr, kind in request["connections"]:
            pending[target].setdefault(kind, {})[target_vr] = cache[source][source_vr]

    recorded = {key: np.empty(n_steps + 1) for *_, key in request["outputs"]}

    def record(k):
        for instance, vr, _, key in request["outputs"]:
            recorded[key][k] = float(cache[instance][vr])

    try:
        for instance, path in request["fmus"].items():
            if path not in unzipped:
                unzipped[path] = (extract(path), read_model_description(path))
            directory, description = unzipped[path]
            slaves[instance] = FMU2Slave(guid=description.guid, unzipDirectory=directory,
                                         modelIdentifier=description.coSimulation.modelIdentifier,
                                         instanceName=instance)
            call(instance, "instantiate", False, None, True)
        for instance, vr, kind, value in request["parameters"]:
            call(instance, setters[kind], [vr], [value])
        for instance in slaves:
            call(instance, "setupExperiment", None, 0.0)
            call(instance, "enterInitializationMode")
            get_exposed(instance)
        for _ in range(len(slaves)):
            for instance in slaves:
                set_pending(instance)
                get_exposed(instance)
            transfer()
        for instance in slaves:
            set_pending(instance)
            call(instance, "exitInitializationMode")
            get_exposed(instance)
        transfer()
        record(0)
        times = time_points(step_ns, n_steps)
        for k in range(n_steps):
            t, dt = times[k], times[k + 1] - times[k]  # libcosim's to_double_duration
            for instance in slaves:
                set_pending(instance)
                call(instance, "doStep", float(t), float(dt))
                get_exposed(instance)
            transfer()
            record(k + 1)
        for instance in slaves:
            call(instance, "terminate")
    finally:
        for instance, slave in slaves.items():
            try:
                slave.freeInstance()
            except Exception:  # noqa: BLE001 - best effort cleanup after a failure
                pass
        for directory, _ in unzipped.values():
            shutil.rmtree(directory, ignore_errors=True)
    return {"time": time_points(step_ns, n_steps), **recorded}


WORKERS = {"libcosim": libcosim_worker, "fmpy": fmpy_worker}


def main(argv) -> int:
    """Entry point of the isolated process: ``python -I _cosim_worker.py MASTER REQUEST RESULT``."""
    master, request_file, result_file = argv
    try:
        result = WORKERS[master](json.loads(Path(request_file).read_text()))
    except WorkerError as exc:
        sys.stdout.flush()
        print(exc, file=sys.stderr)  # the parent shows it; a traceback would bury it
        return 3
    np.savez(result_file, **result)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
