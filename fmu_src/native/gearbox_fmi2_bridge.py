"""FMI 2.0 co-simulation semantics between the native layer (gearbox_fmi2.c) and a pythonfmu slave.

Shipped in every gearbox FMU's ``resources/`` and loaded by the native layer, one
:class:`Instance` per ``fmi2Instantiate``. It keeps the FMI 2.0 state machine, checks every
value reference, type, causality, variability and value before the slave sees it, turns every
Python exception into a status with a message, and serialises FMU states in a versioned,
checksummed envelope. The slave class is unchanged pythonfmu API: ``set_real``/``get_real``...,
``setup_experiment``, ``enter_initialization_mode``, ``exit_initialization_mode`` (returning
False means fmi2Error), ``do_step`` (False means fmi2Discard), ``terminate``, ``_get_fmu_state``,
``_set_fmu_state``, ``_fmu_state_to_bytes``, ``_fmu_state_from_bytes`` and its ``log_queue``. An
optional ``check_value(vr, value)`` returns a message to refuse a value at once.

The step lane: the bridge owns one :class:`LaneHeader` per instance (the native layer's
``Lane``) and hands it to a slave that has ``attach_lane(header)``; the slave arms it after its
own steps, the native layer then serves doStep, getReal and setReal of outputs and inputs in C
and, before any other call into Python, disarms it and calls :meth:`Instance.lane_sync` when it
served anything (see gearbox/fmi/native_step.py).

Protocol with the native layer: every method returns an int status (fmi2OK 0 ... fmi2Fatal 4)
with bit 0x100 set when messages are queued (the layer then calls :meth:`Instance.drain`);
getters and state calls return ``[status, values...]``. Nothing here raises.
"""
import ctypes
import hashlib
import importlib
import json
import math
import struct
import sys
import traceback

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
PENDING = 0x100
INSTANTIATED = "the instantiated state"
INITIALIZATION = "initialization mode"
STEPPING = "step mode"
TERMINATED = "the terminated state"
FAILED = "the error state"

STATE_MAGIC = b"GEARBOX-FMI2-STATE\x00"
STATE_VERSION = 1
_HEADER = struct.Struct("<IHIQ")     # version, GUID length, meta length, payload length
_DIGEST = 32                         # SHA-256 over everything before it

#: expected slave errors: their message is the whole story (no traceback in the log)
_USER_ERRORS = (ValueError, TypeError, LookupError, OSError)


class LaneHeader(ctypes.Structure):
    """The native layer's ``Lane`` (gearbox_fmi2.c): the same fields in the same order."""
    _fields_ = [("version", ctypes.c_int64), ("armed", ctypes.c_int64),
                ("dirty", ctypes.c_int64), ("stop", ctypes.c_double), ("data", ctypes.c_void_p),
                ("step", ctypes.c_void_p), ("get", ctypes.c_void_p), ("set", ctypes.c_void_p)]


LANE_VERSION = 1


def _a(word):
    return ("an " if word[0] in "AEIOUaeiou" else "a ") + word


class _Var:
    __slots__ = ("name", "kind", "causality", "variability")

    def __init__(self, var):
        self.name = var.name
        self.kind = type(var).__name__
        self.causality = var.causality.name if var.causality is not None else "local"
        self.variability = var.variability.name if var.variability is not None else "continuous"


class FmuState:
    """What fmi2GetFMUstate hands out: the bridge's mode and time, and the slave's state."""
    __slots__ = ("guid", "mode", "time", "start", "slave")

    def __init__(self, guid, mode, time, start, slave):
        self.guid, self.mode, self.time, self.start, self.slave = guid, mode, time, start, slave


class Instance:
    def __init__(self, resources, module, cls, name, guid, logging_on, visible):
        self.resources, self.name, self.guid = resources, name, guid
        self.logging_on = logging_on
        self.queue = []
        self.cls = getattr(importlib.import_module(module), cls)
        self._kwargs = {"instance_name": name, "resources": resources, "visible": visible}
        self.slave = None
        # the lane header lives as long as the instance (the native layer keeps its address)
        self.lane = LaneHeader(version=LANE_VERSION, stop=math.inf)
        self._create()

    # -- bookkeeping ---------------------------------------------------------------------------
    def _create(self):
        lane = self.lane
        lane.armed = lane.dirty = 0
        lane.data, lane.stop = None, math.inf
        self.slave, self._has_lane = None, False
        self.slave = self.cls(**self._kwargs)
        attach = getattr(self.slave, "attach_lane", None)
        self._has_lane = attach is not None
        if attach is not None:
            attach(lane)
        self.mode, self.why = INSTANTIATED, ""
        self.time = self.start = 0.0
        self.stop = None
        self.vars = {vr: _Var(v) for vr, v in self.slave.vars.items()}
        # kind -> the last list of value references that passed the checks (the native layer
        # passes the same list object while the references are the same, and never changes it)
        self._get_ok = {}
        self._set_ok = {}       # the same, for setters in step mode
        self._check_value = getattr(self.slave, "check_value", None)

    def _pull(self):
        """Move the slave's messages into the queue (keeps the order of all messages)."""
        slave = self.slave
        if slave is not None and slave.log_queue:
            for m in slave.log_queue:
                self.queue.append((int(m.status), str(m.category), str(m.msg)))
            slave.log_queue.clear()

    def _log(self, status, message, category=None):
        self._pull()
        self.queue.append((status, category or ("logStatusError" if status >= ERROR else
                                                "logStatusWarning" if status else "logAll"),
                           f"{message}"))
        return status

    def _done(self, status):
        if self.queue or (self.slave is not None and self.slave.log_queue):
            return status | PENDING
        return status

    def _fail(self, call, exc):
        if isinstance(exc, _USER_ERRORS):
            self._log(ERROR, f"{call}: {exc}")
        else:
            text = "".join(traceback.format_exception(exc)).strip()
            self._log(ERROR, f"{call}: internal error: {text}")
        return self._done(ERROR)

    def _refuse(self, call, message, status=ERROR):
        self._log(status, f"{call}: {message}")
        return self._done(status)

    def _mode_error(self, call, allowed):
        why = f" ({self.why})" if self.why else ""
        return self._refuse(call, f"not allowed in {self.mode}{why}; allowed in {allowed}")

    def pending(self):
        return self._done(OK)

    def lane_header(self):
        """Address of the lane header, or 0 when the slave takes no lane."""
        return ctypes.addressof(self.lane) if self._has_lane else 0

    def lane_sync(self):
        """Take what the lane served since it was armed: the slave's inputs, point and
        outputs, and the FMU's time."""
        try:
            self.lane.dirty = 0
            if self.slave is not None:
                t = self.slave.lane_sync()
                if t is not None:
                    self.time = t
            return self._done(OK)
        except BaseException as exc:  # noqa: BLE001
            self.mode, self.why = FAILED, "taking the state of the native step failed"
            return self._fail("fmi2DoStep", exc)

    def drain(self):
        self._pull()
        out, self.queue = self.queue, []
        if not self.logging_on:
            out = [m for m in out if m[0] >= WARNING]
        return out

    def set_debug_logging(self, on):
        self.logging_on = bool(on)
        return self._done(OK)

    # -- life cycle ----------------------------------------------------------------------------
    def setup_experiment(self, tolerance_defined, tolerance, start, stop_defined, stop):
        call = "fmi2SetupExperiment"
        try:
            if self.mode != INSTANTIATED:
                return self._mode_error(call, INSTANTIATED)
            if not math.isfinite(start):
                return self._refuse(call, f"startTime must be finite, got {start!r}")
            if stop_defined and not (math.isfinite(stop) and stop >= start):
                return self._refuse(call, f"stopTime must be finite and >= startTime "
                                          f"{start!r}, got {stop!r}")
            self.start = self.time = float(start)
            self.stop = float(stop) if stop_defined else None
            self.lane.stop = math.inf if self.stop is None else self.stop
            self.slave.setup_experiment(self.start, self.stop,
                                        float(tolerance) if tolerance_defined else None)
            return self._done(OK)
        except BaseException as exc:  # noqa: BLE001 - nothing leaves an FMI call
            return self._fail(call, exc)

    def enter_initialization_mode(self):
        call = "fmi2EnterInitializationMode"
        try:
            if self.mode != INSTANTIATED:
                return self._mode_error(call, INSTANTIATED)
            self.slave.enter_initialization_mode()
            self.mode = INITIALIZATION
            return self._done(OK)
        except BaseException as exc:  # noqa: BLE001
            return self._fail(call, exc)

    def exit_initialization_mode(self):
        call = "fmi2ExitInitializationMode"
        try:
            if self.mode != INITIALIZATION:
                return self._mode_error(call, INITIALIZATION)
            ok = self.slave.exit_initialization_mode()
            if ok is False:
                self.mode, self.why = FAILED, "fmi2ExitInitializationMode failed"
                return self._refuse(call, "the slave cannot be initialised (see the messages "
                                          "above); fix the parameters, then fmi2Reset")
            self.mode, self.time = STEPPING, self.start
            self._set_ok.clear()
            return self._done(OK)
        except BaseException as exc:  # noqa: BLE001
            self.mode, self.why = FAILED, "fmi2ExitInitializationMode failed"
            return self._fail(call, exc)

    def do_step(self, t, h):
        call = "fmi2DoStep"
        try:
            if self.mode != STEPPING:
                return self._mode_error(call, STEPPING + " (after fmi2ExitInitializationMode, "
                                        "before fmi2Terminate)")
            if not (math.isfinite(h) and h > 0.0):
                return self._refuse(call, f"communicationStepSize must be a finite number > 0 "
                                          f"[s], got {h!r}")
            if not math.isfinite(t) or abs(t - self.time) > 1e-9 * max(1.0, abs(self.time)):
                return self._refuse(call, f"currentCommunicationPoint {t!r} s is not the FMU's "
                                          f"time {self.time!r} s (the end of the last step; "
                                          f"restore a state to step from elsewhere)")
            if self.stop is not None and t + h > self.stop * (1 + 1e-12) + 1e-12:
                return self._refuse(call, f"the step to {t + h!r} s passes the stopTime "
                                          f"{self.stop!r} s of fmi2SetupExperiment")
            ok = self.slave.do_step(t, h)
            if ok is False:
                if not self.slave.log_queue:
                    self._log(DISCARD, f"{call}: the step from {t!r} s was not completed")
                return self._done(DISCARD)
            self.time = t + h
            # _done(OK) inlined (the per-step path): the slave exists here
            return PENDING if self.queue or self.slave.log_queue else OK
        except BaseException as exc:  # noqa: BLE001
            return self._fail(call, exc)

    def cancel_step(self):
        return self._refuse("fmi2CancelStep", "no asynchronous doStep is pending (doStep "
                                              "always completes before it returns)")

    def terminate(self):
        call = "fmi2Terminate"
        try:
            if self.mode not in (STEPPING, FAILED):
                return self._mode_error(call, STEPPING)
            if self.mode == STEPPING:
                self.slave.terminate()
            self.mode, self.why = TERMINATED, ""
            return self._done(OK)
        except BaseException as exc:  # noqa: BLE001
            self.mode = TERMINATED
            return self._fail(call, exc)

    def reset(self):
        try:
            self.slave = None   # its log closes as it is collected
            self._create()
            return self._done(OK)
        except BaseException as exc:  # noqa: BLE001
            self.mode, self.why = FAILED, "fmi2Reset could not re-create the slave"
            return self._fail("fmi2Reset", exc)

    def free(self):
        try:
            slave, self.slave = self.slave, None
            if slave is not None and hasattr(slave, "__del__"):
                slave.__del__()
            del slave
            for stream in (sys.stdout, sys.stderr):
                if stream is not None:
                    stream.flush()
            return self._done(OK)
        except BaseException as exc:  # noqa: BLE001
            return self._fail("fmi2FreeInstance", exc)

    def last_successful_time(self):
        return [self._done(OK), self.time]

    # -- get and set ---------------------------------------------------------------------------
    def _check_get(self, call, kind, vrs):
        if self.slave is None:
            return f"the instance has no slave ({self.why})"
        if self.mode == INSTANTIATED:
            return (f"not allowed in {self.mode}: values are available from "
                    f"fmi2EnterInitializationMode on")
        bad = []
        for vr in vrs:
            var = self.vars.get(vr)
            if var is None:
                bad.append(f"value reference {vr} is unknown")
            elif var.kind != kind:
                bad.append(f"value reference {vr} ({var.name}) is {_a(var.kind)} variable, "
                           f"not {kind}")
        return "; ".join(bad)

    def _get(self, call, kind, vrs, method):
        try:
            ok = self._get_ok.get(kind)
            if ok is not vrs and ok != vrs:
                problem = self._check_get(call, kind, vrs)
                if problem:
                    return [self._refuse(call, problem)]
                if self.mode != INSTANTIATED:
                    self._get_ok[kind] = vrs
            values = method(vrs)
            if len(values) != len(vrs):
                return [self._refuse(call, f"the slave returned {len(values)} values for "
                                           f"{len(vrs)} value references")]
            # _done(OK) inlined (the per-step path): the slave exists here
            return [PENDING if self.queue or self.slave.log_queue else OK, *values]
        except BaseException as exc:  # noqa: BLE001
            return [self._fail(call, exc)]

    def get_real(self, vrs):
        if self.slave is None:
            return [self._refuse("fmi2GetReal", f"the instance has no slave ({self.why})")]
        return self._get("fmi2GetReal", "Real", vrs, self.slave.get_real)

    def get_integer(self, vrs):
        if self.slave is None:
            return [self._refuse("fmi2GetInteger", f"the instance has no slave ({self.why})")]
        return self._get("fmi2GetInteger", "Integer", vrs,
                         lambda v: [int(x) for x in self.slave.get_integer(v)])

    def get_boolean(self, vrs):
        if self.slave is None:
            return [self._refuse("fmi2GetBoolean", f"the instance has no slave ({self.why})")]
        return self._get("fmi2GetBoolean", "Boolean", vrs,
                         lambda v: [1 if x else 0 for x in self.slave.get_boolean(v)])

    def get_string(self, vrs):
        if self.slave is None:
            return [self._refuse("fmi2GetString", f"the instance has no slave ({self.why})")]
        return self._get("fmi2GetString", "String", vrs,
                         lambda v: [str(x) for x in self.slave.get_string(v)])

    def _check_set(self, kind, vrs, values):
        if self.slave is None:
            return [f"the instance has no slave ({self.why})"]
        if self.mode in (TERMINATED, FAILED):
            why = f" ({self.why})" if self.why else ""
            return [f"not allowed in {self.mode}{why}"]
        stepping = self.mode == STEPPING
        bad = []
        for vr, value in zip(vrs, values):
            var = self.vars.get(vr)
            if var is None:
                bad.append(f"value reference {vr} is unknown")
            elif var.kind != kind:
                bad.append(f"value reference {vr} ({var.name}) is {_a(var.kind)} variable, "
                           f"not {kind}")
            elif var.causality not in ("input", "parameter"):
                bad.append(f"{var.name} is an {var.causality}; only inputs and parameters "
                           f"can be set")
            elif var.variability == "constant":
                bad.append(f"{var.name} is a constant")
            elif stepping and var.causality != "input" and var.variability != "tunable":
                bad.append(f"{var.name} is a {var.variability} parameter: it can be set only "
                           f"before fmi2ExitInitializationMode (the value {value!r} is refused)")
        return bad

    def _set(self, call, kind, vrs, values, method):
        try:
            if len(vrs) != len(values):
                return self._refuse(call, f"{len(vrs)} value references but {len(values)} values")
            ok = self._set_ok.get(kind)
            if self.mode != STEPPING or (ok is not vrs and ok != vrs):
                bad = self._check_set(kind, vrs, values)
                if bad:
                    return self._refuse(call, "; ".join(bad) + "; nothing was set")
                if self.mode == STEPPING:
                    self._set_ok[kind] = list(vrs) if type(vrs) is not list else vrs
            bad = []
            for vr, value in zip(vrs, values):
                if kind == "Real" and not math.isfinite(value):
                    bad.append(f"{self.vars[vr].name} = {value!r}: must be a finite number")
                elif self._check_value is not None:
                    problem = self._check_value(vr, value)
                    if problem:
                        bad.append(problem)
            if bad:
                return self._refuse(call, "; ".join(bad) + "; nothing was set")
            method(vrs, values)
            # _done(OK) inlined (the per-step path): the slave exists here
            return PENDING if self.queue or self.slave.log_queue else OK
        except BaseException as exc:  # noqa: BLE001
            return self._fail(call, exc)

    def set_real(self, vrs, values):
        if self.slave is None:
            return self._refuse("fmi2SetReal", f"the instance has no slave ({self.why})")
        return self._set("fmi2SetReal", "Real", vrs, values, self.slave.set_real)

    def set_integer(self, vrs, values):
        if self.slave is None:
            return self._refuse("fmi2SetInteger", f"the instance has no slave ({self.why})")
        return self._set("fmi2SetInteger", "Integer", vrs, values, self.slave.set_integer)

    def set_boolean(self, vrs, values):
        if self.slave is None:
            return self._refuse("fmi2SetBoolean", f"the instance has no slave ({self.why})")
        return self._set("fmi2SetBoolean", "Boolean", vrs, [bool(v) for v in values],
                         self.slave.set_boolean)

    def set_string(self, vrs, values):
        if self.slave is None:
            return self._refuse("fmi2SetString", f"the instance has no slave ({self.why})")
        return self._set("fmi2SetString", "String", vrs, values, self.slave.set_string)

    # -- FMU state -----------------------------------------------------------------------------
    def get_state(self):
        call = "fmi2GetFMUstate"
        try:
            if self.slave is None:
                return [self._refuse(call, f"the instance has no slave ({self.why})")]
            state = FmuState(self.guid, self.mode, self.time, self.start,
                             self.slave._get_fmu_state())
            return [self._done(OK), state]
        except BaseException as exc:  # noqa: BLE001
            return [self._fail(call, exc)]

    def set_state(self, state):
        call = "fmi2SetFMUstate"
        try:
            if self.slave is None:
                return self._refuse(call, f"the instance has no slave ({self.why})")
            if not isinstance(state, FmuState) or state.guid != self.guid:
                return self._refuse(call, "not a state of this FMU")
            if state.mode not in (INITIALIZATION, STEPPING, TERMINATED, INSTANTIATED):
                return self._refuse(call, f"the state was taken in {state.mode}, which cannot "
                                          f"be restored")
            before = self.slave._get_fmu_state()
            try:
                self.slave._set_fmu_state(state.slave)
            except BaseException:
                self.slave._set_fmu_state(before)   # all or nothing
                raise
            self.mode, self.why = state.mode, ""
            self.time, self.start = state.time, state.start
            self._get_ok.clear()
            self._set_ok.clear()
            return self._done(OK)
        except BaseException as exc:  # noqa: BLE001
            return self._fail(call, exc)

    def serialize(self, state):
        call = "fmi2SerializeFMUstate"
        try:
            if not isinstance(state, FmuState) or state.guid != self.guid:
                return [self._refuse(call, "not a state of this FMU")]
            payload = self.slave._fmu_state_to_bytes(state.slave)
            meta = json.dumps({"mode": state.mode, "time": state.time.hex(),
                               "start": state.start.hex()}).encode()
            guid = self.guid.encode()
            body = (STATE_MAGIC + _HEADER.pack(STATE_VERSION, len(guid), len(meta), len(payload))
                    + guid + meta + payload)
            return [self._done(OK), body + hashlib.sha256(body).digest()]
        except BaseException as exc:  # noqa: BLE001
            return [self._fail(call, exc)]

    def deserialize(self, data):
        call = "fmi2DeSerializeFMUstate"
        try:
            problem = self._check_serialized(data)
            if problem:
                return [self._refuse(call, f"rejected {len(data)} bytes: {problem}; no state "
                                           f"was created")]
            m = len(STATE_MAGIC)
            _, n_guid, n_meta, n_payload = _HEADER.unpack_from(data, m)
            at = m + _HEADER.size + n_guid
            meta = json.loads(data[at:at + n_meta])
            payload = data[at + n_meta:at + n_meta + n_payload]
            try:
                slave_state = self.slave._fmu_state_from_bytes(payload)
            except Exception as exc:  # noqa: BLE001
                return [self._refuse(call, f"the state's content cannot be read: {exc}")]
            state = FmuState(self.guid, meta["mode"], float.fromhex(meta["time"]),
                             float.fromhex(meta["start"]), slave_state)
            return [self._done(OK), state]
        except BaseException as exc:  # noqa: BLE001
            return [self._fail(call, exc)]

    def _check_serialized(self, data):
        m, h = len(STATE_MAGIC), _HEADER.size
        if len(data) < m + h + _DIGEST:
            return f"shorter than the {m + h + _DIGEST} bytes of an empty gearbox FMU state"
        if data[:m] != STATE_MAGIC:
            return "not a serialized gearbox FMU state (wrong magic bytes)"
        version, n_guid, n_meta, n_payload = _HEADER.unpack_from(data, m)
        if version != STATE_VERSION:
            return (f"state format version {version}, this FMU reads version {STATE_VERSION} "
                    f"only")
        size = m + h + n_guid + n_meta + n_payload + _DIGEST
        if size != len(data):
            return f"the header announces {size} bytes, got {len(data)} (truncated or extended)"
        if hashlib.sha256(data[:-_DIGEST]).digest() != data[-_DIGEST:]:
            return "SHA-256 checksum mismatch (the bytes were changed)"
        guid = data[m + h:m + h + n_guid].decode("utf-8", "replace")
        if guid != self.guid:
            return f"the state belongs to the FMU with GUID {guid}, not {self.guid}"
        return ""
