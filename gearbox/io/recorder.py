"""Record a run (FMU co-simulation, time integration, steady state, speed map) to an MCAP log.

A log holds, in this order: a ``run`` metadata record (package version, kind of run, model and
solver settings, SHA-256 of the transmission description and of the FMU), the description
attached verbatim, one channel per topic, the data in chunks, a ``run_end`` metadata record and
an indexed summary. Numeric topics use an ``omgidl`` schema of named ``double`` fields and CDR
payloads (4-byte little-endian encapsulation header ``00 01 00 00`` followed by the doubles), so
Foxglove plots ``/gear/state.pinion_theta_z`` directly and every payload of a topic has the same
size, which lets :mod:`gearbox.io.log_reader` decode a whole chunk at once with ``np.frombuffer``.
``log_time = publish_time =`` simulation time in integer nanoseconds, derived by the caller from
its step counter (never from a float sum of time steps).

Why not ``mcap.writer.Writer`` for the messages: it costs about 3.7 µs per message in Python,
more than a 24-DOF Runge-Kutta step, so logging three topics per step would more than double
the run time. :mod:`gearbox.io.mcap_records` writes the same MCAP records (serialised by
``mcap.records``); this module buffers rows per channel and hands them over in batches, which
are encoded with their message index and chunk by numpy. The files are plain MCAP: ``mcap.reader`` and Foxglove read them.

Crash safety: the header, run metadata and description are written and flushed before the
first message; the file is unbuffered at the Python level and every write hands a whole record
to the operating system; the open chunk and the row buffers are flushed at least once per
``flush_interval_s`` of wall time: checked on every write with ``time.monotonic``, and by a
flush thread that does not depend on the next write (it wakes every quarter interval and
flushes, under the recorder's lock, whatever has waited half an interval), so a writer that
stalls between two writes still has its data on disk in time. A process killed with SIGKILL
therefore loses at most the data of the last interval (``benchmarks/bench_crash_loss.py``);
``gearbox.io.log_salvage.recover`` rewrites the complete chunks into a finished, indexed file.

This module only writes; it must not import the model or solver modules.
"""
from __future__ import annotations

import datetime
import hashlib
import json
import os
import re
import threading
import time
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from ..core.errors import LogError, Problem, SpecError
from ..core.version import numeric_platform
from .mcap_records import (CDR_HEADER, MAX_TIME_NS, MESSAGE_PREFIX, McapFile, idl_schema,
                           sanitize_field_names, schema_name_for)

_monotonic = time.monotonic  # bound once: write() is on the hot path

__all__ = ["Recorder", "Channel", "CDR_HEADER", "TOPIC_INPUTS", "TOPIC_STATE", "TOPIC_OUTPUTS",
           "TOPIC_SOLVER_STATS", "TOPIC_LOG", "TOPIC_SPEED_MAP_POINTS",
           "TOPIC_SPEED_MAP_ORDER_TRACKS", "TOPIC_STEADY_STATE_HARMONICS", "sanitize_field_names",
           "sha256_hex"]

TOPIC_INPUTS = "/gear/inputs"
TOPIC_STATE = "/gear/state"
TOPIC_OUTPUTS = "/gear/outputs"
TOPIC_SOLVER_STATS = "/solver/stats"
TOPIC_LOG = "/sim/log"
TOPIC_SPEED_MAP_POINTS = "/speed_map/points"
TOPIC_SPEED_MAP_ORDER_TRACKS = "/speed_map/order_tracks"
TOPIC_STEADY_STATE_HARMONICS = "/steady_state/harmonics"

RUN_METADATA = "run"
RUN_END_METADATA = "run_end"
DESCRIPTION_ATTACHMENT = "description.toml"
DESCRIPTION_MEDIA_TYPE = "application/toml"
LOG_FORMAT = "gearbox-mcap/2"
# Formats this gearbox reads: /1 wrote no data-section CRC and put steady-state and speed-map
# points at log time = harmonic order / point index (docs/logging.md).
READ_FORMATS = ("gearbox-mcap/1", "gearbox-mcap/2")
# Channel metadata keys: the original field names (JSON list) and the payload layout.
FIELDS_KEY = "gearbox.fields"
LAYOUT_KEY = "gearbox.layout"
LAYOUT_FLOAT64 = "cdr-le-float64"

LOG_LEVELS = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
FOXGLOVE_LOG_SCHEMA = json.dumps({
    "title": "foxglove.Log", "description": "A log message", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "title": "time", "description": "Timestamp of log message",
                      "properties": {"sec": {"type": "integer", "minimum": 0},
                                     "nsec": {"type": "integer", "minimum": 0,
                                              "maximum": 999999999}}},
        "level": {"title": "foxglove.LogLevel", "description": "Log level",
                  "oneOf": [{"title": k.upper(), "const": v} for k, v in LOG_LEVELS.items()]},
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"}},
}, separators=(",", ":")).encode()

_RESERVED_RUN_KEYS = ("format", "gearbox_version", "kind", "description_sha256", "fmu_sha256",
                      "fmu_name", "started_utc", "compression", "numeric_platform")
def sha256_hex(data: bytes) -> str:
    """SHA-256 of ``data`` as 64 lower-case hex digits."""
    return hashlib.sha256(data).hexdigest()


def _metadata_text(value) -> str:
    """Metadata values must be strings in MCAP; numbers keep an exact round-trip text."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return value


def _validate_metadata(prefix: str, metadata, problems: list) -> dict[str, str]:
    if metadata is None:
        return {}
    if not isinstance(metadata, Mapping):
        problems.append(Problem(prefix, "must be a mapping of str to str, number or bool",
                                type(metadata).__name__))
        return {}
    out = {}
    for key, value in metadata.items():
        if not isinstance(key, str) or not key:
            problems.append(Problem(prefix, "keys must be non-empty strings", key))
        elif not isinstance(value, (str, bool, int, float, np.bool_, np.integer, np.floating)):
            problems.append(Problem(f"{prefix}.{key}", "must be str, number or bool",
                                    type(value).__name__))
        else:
            out[key] = _metadata_text(value)
    return out


class Channel:
    """One numeric topic of a :class:`Recorder`: rows of named float64 fields.

    Rows are buffered (``buffer_rows`` at a time) and encoded in batches; the buffer is also
    emptied by every flush, so buffering never delays data by more than ``flush_interval_s``.
    Obtain channels from :meth:`Recorder.add_channel`.
    """

    def __init__(self, recorder: "Recorder", channel_id: int, topic: str, field_names,
                 idl_names, buffer_rows: int):
        self._recorder = recorder
        self._lock = recorder._lock
        self.id = channel_id
        self.topic = topic
        self.field_names = tuple(field_names)
        self.idl_names = tuple(idl_names)
        self.width = len(self.field_names)
        self._times = np.empty(buffer_rows, np.int64)
        self._rows = np.empty((buffer_rows, self.width), np.float64)
        self._capacity = buffer_rows
        self._count = 0
        self._sequence = 0

    def __repr__(self) -> str:
        return f"Channel({self.topic!r}, {self.width} fields)"

    def _bad_time(self, time_ns):
        if isinstance(time_ns, (int, np.integer)) and not isinstance(time_ns, (bool, np.bool_)):
            return LogError(f"{self.topic}: time must be 0 <= time_ns <= 2**63-1 nanoseconds, "
                            f"got {int(time_ns)}")
        return LogError(f"{self.topic}: time must be an integer number of nanoseconds derived "
                        f"from the step counter, got {time_ns!r} ({type(time_ns).__name__})")

    def write(self, time_ns: int, values) -> None:
        """Log one message.

        Parameters
        ----------
        time_ns : int
            Simulation time [ns], ``log_time = publish_time``; an integer computed from the
            step counter (e.g. ``step * dt_ns``), 0 <= time_ns < 2**63.
        values : array_like, shape (n_fields,)
            Field values, converted to float64; NaN and ±inf are stored as they are.
        """
        if type(time_ns) is not int:
            if not isinstance(time_ns, np.integer) or isinstance(time_ns, np.bool_):
                raise self._bad_time(time_ns)
            time_ns = int(time_ns)
        if not 0 <= time_ns <= MAX_TIME_NS:
            raise self._bad_time(time_ns)
        try:
            n = len(values)
        except TypeError:
            raise LogError(f"{self.topic}: values must be a sequence of {self.width} numbers, "
                           f"got {type(values).__name__}") from None
        if n != self.width:
            raise LogError(f"{self.topic}: expected {self.width} values "
                           f"({', '.join(self.field_names[:4])}{', ...' if self.width > 4 else ''}),"
                           f" got {n}")
        with self._lock:
            i = self._count
            try:
                self._rows[i] = values
            except (TypeError, ValueError) as exc:
                raise LogError(f"{self.topic}: values must be real numbers ({exc})") from None
            except IndexError:
                raise self._recorder._closed_error() from None
            self._times[i] = time_ns
            self._count = i + 1
            if i + 1 == self._capacity:
                self._drain()
            if _monotonic() >= self._recorder._next_flush:
                self._recorder._flush_locked()

    def write_many(self, times_ns, values) -> None:
        """Log many messages at once (the fast path for batched loops).

        Parameters
        ----------
        times_ns : array_like of int, shape (n,)
            Simulation times [ns] of the messages, each 0 <= t < 2**63.
        values : array_like, shape (n, n_fields)
            One row of field values per message.
        """
        times = np.asarray(times_ns)
        if times.ndim != 1 or (times.size and times.dtype.kind not in "iu"):
            raise LogError(f"{self.topic}: times_ns must be a 1-D integer array of nanoseconds, "
                           f"got shape {times.shape} dtype {times.dtype}")
        try:
            rows = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise LogError(f"{self.topic}: values must be real numbers ({exc})") from None
        if rows.shape != (len(times), self.width):
            raise LogError(f"{self.topic}: values must have shape ({len(times)}, {self.width}), "
                           f"got {rows.shape}")
        if not times.size:
            return
        if times.min() < 0 or (times.dtype.kind == "u" and times.max() > MAX_TIME_NS):
            raise LogError(f"{self.topic}: times must be 0 <= time_ns <= 2**63-1, got "
                           f"min {times.min()} max {times.max()}")
        with self._lock:
            recorder = self._recorder
            recorder._check_open()
            self._drain()
            file = recorder._file
            step = max(1, file.chunk_size // (MESSAGE_PREFIX + 4 + 8 * self.width))
            for start in range(0, len(times), step):
                stop = min(start + step, len(times))
                file.add_float_messages(self.id, self._sequence, times[start:stop],
                                        rows[start:stop])
                self._sequence += stop - start
                if file.chunk_full:
                    file.finalize_chunk()
            if time.monotonic() >= recorder._next_flush:
                recorder._flush_locked()

    def _drain(self) -> None:
        """Encode the buffered rows into the open chunk (caller holds the lock)."""
        n = self._count
        if n:
            file = self._recorder._file
            file.add_float_messages(self.id, self._sequence, self._times[:n], self._rows[:n])
            self._sequence += n
            self._count = 0
            if file.chunk_full:
                file.finalize_chunk()


class Recorder:
    """Write one run to an MCAP log; use as a context manager.

    Parameters
    ----------
    path : str or os.PathLike
        Output file (overwritten).
    kind : str
        Kind of run, e.g. ``"fmu_cosimulation"``, ``"time_integration"``,
        ``"harmonic_balance"``, ``"speed_map"``.
    metadata : mapping of str to str, number or bool
        Model and solver settings recorded in the ``run`` metadata record (numbers are stored
        as exact round-trip text, booleans as ``true``/``false``).
    description_toml : str, optional
        Transmission description, attached verbatim as ``description.toml``; its SHA-256 is
        recorded and checked on reading.
    attachments : mapping of str to (media_type, bytes), optional
        Further files to attach (e.g. an excitation table).
    fmu_path : str or os.PathLike, optional
        FMU whose SHA-256 and file name are recorded.
    flush_interval_s : float
        Upper bound [s] of wall time between flushes: the data a crash can lose.
    fsync : bool
        Also ``os.fsync`` at every flush (survives power loss, costs a disk sync).
    compression : {"zstd", "lz4", "none"}
        Chunk compression; falls back to ``"none"`` when the library is missing.
    chunk_size : int
        Uncompressed chunk size [bytes] at which a chunk is closed.
    buffer_rows : int
        Rows buffered per channel before they are encoded.
    flush_thread : bool
        Run the flush thread that keeps the crash-loss bound when the writer stalls.
    overwrite : bool
        Replace an existing file at ``path`` (default). False: refuse to (``O_EXCL``).
    follow_symlinks : bool
        False: refuse a symbolic link at ``path`` instead of writing where it points
        (``O_NOFOLLOW``); an existing file is replaced only when it is a regular file.
    """

    def __init__(self, path, *, kind: str, metadata: Mapping | None = None,
                 description_toml: str | None = None, attachments: Mapping | None = None,
                 fmu_path=None, flush_interval_s: float = 1.0, fsync: bool = False,
                 compression: str = "zstd", chunk_size: int = 1 << 20, buffer_rows: int = 512,
                 flush_thread: bool = True, overwrite: bool = True,
                 follow_symlinks: bool = True):
        from ..core.version import VERSION

        problems: list = []
        if not isinstance(kind, str) or not kind:
            problems.append(Problem("kind", "must be a non-empty string", kind))
        run = _validate_metadata("metadata", metadata, problems)
        for key in set(run) & set(_RESERVED_RUN_KEYS):
            problems.append(Problem(f"metadata.{key}", "is reserved for the recorder", run[key]))
        if description_toml is not None and not isinstance(description_toml, str):
            problems.append(Problem("description_toml", "must be a str",
                                    type(description_toml).__name__))
        files = dict(attachments or {})
        for name, item in files.items():
            if not isinstance(name, str) or not name or name == DESCRIPTION_ATTACHMENT:
                problems.append(Problem("attachments", "names must be non-empty strings other "
                                        f"than {DESCRIPTION_ATTACHMENT!r}", name))
            elif (not isinstance(item, tuple) or len(item) != 2 or not isinstance(item[0], str)
                  or not isinstance(item[1], (bytes, bytearray, memoryview))):
                problems.append(Problem(f"attachments.{name}", "must be (media_type, bytes)",
                                        type(item).__name__))
        if not (isinstance(flush_interval_s, (int, float)) and 0 < flush_interval_s < 1e6):
            problems.append(Problem("flush_interval_s", "must be a positive number of seconds",
                                    flush_interval_s))
        if compression not in ("zstd", "lz4", "none"):
            problems.append(Problem("compression", "must be 'zstd', 'lz4' or 'none'", compression))
        if not isinstance(chunk_size, int) or chunk_size < 1024:
            problems.append(Problem("chunk_size", "must be an int >= 1024 bytes", chunk_size))
        if not isinstance(buffer_rows, int) or buffer_rows < 1:
            problems.append(Problem("buffer_rows", "must be an int >= 1", buffer_rows))
        fmu_bytes = None
        if fmu_path is not None:
            try:
                with open(fmu_path, "rb") as f:
                    fmu_bytes = f.read()
            except OSError as exc:
                problems.append(Problem("fmu_path", f"must be a readable file ({exc.strerror})",
                                        str(fmu_path)))
        if problems:
            raise SpecError(problems)

        self.path = os.fspath(path)
        self.flush_interval_s = float(flush_interval_s)
        self.buffer_rows = buffer_rows
        self._fsync = bool(fsync)
        self._lock = threading.Lock()
        self._channels: dict[str, object] = {}
        self._log_channel = None
        self._log_sequence = 0
        self._finished = False
        self._wall_start = time.monotonic()
        try:
            import mcap
            library = f"gearbox/{VERSION} mcap-python/{getattr(mcap, '__version__', '?')}"
            self._file = McapFile(self.path, compression=compression, chunk_size=chunk_size,
                                  library=library, overwrite=overwrite,
                                  follow_symlinks=follow_symlinks)
        except OSError as exc:
            import errno
            if exc.errno == errno.EEXIST:
                raise LogError(f"cannot create log {self.path!r}: the file exists and this run "
                               "did not create it; refusing to overwrite it (ask for it: "
                               "overwrite=True, the FMU's log_overwrite parameter)") from None
            if exc.errno == errno.ELOOP or (not follow_symlinks and os.path.islink(self.path)):
                raise LogError(f"cannot create log {self.path!r}: it is a symbolic link, which "
                               "the log does not follow") from None
            raise LogError(f"cannot create log {self.path!r}: {exc.strerror}") from None
        header = {"format": LOG_FORMAT, "gearbox_version": VERSION, "kind": kind,
                  "started_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(),
                  "compression": self._file.compression,
                  "numeric_platform": json.dumps(numeric_platform(), sort_keys=True)}
        text = None if description_toml is None else description_toml.encode("utf-8")
        if text is not None:
            header["description_sha256"] = sha256_hex(text)
        if fmu_bytes is not None:
            header["fmu_sha256"] = sha256_hex(fmu_bytes)
            header["fmu_name"] = os.path.basename(os.fspath(fmu_path))
        self.run_metadata = MappingProxyType({**header, **run})
        self._file.add_metadata(RUN_METADATA, dict(self.run_metadata))
        created = time.time_ns()
        if text is not None:
            self._file.add_attachment(DESCRIPTION_ATTACHMENT, DESCRIPTION_MEDIA_TYPE, text,
                                      created)
        for name, (media_type, data) in files.items():
            self._file.add_attachment(name, media_type, bytes(data), created)
        self._flush_locked()  # a crash before the first chunk still leaves a readable run
        self._flush_hooks: list = []
        self._stop = threading.Event()
        self._flusher = None
        if flush_thread:
            self._flusher = threading.Thread(target=self._flush_loop, daemon=True,
                                             name="gearbox-log-flush")
            self._flusher.start()

    def add_flush_hook(self, hook) -> None:
        """``hook()`` is called by the flush thread before each timed flush, without the
        recorder's lock held, to hand over rows kept outside the recorder (it may write)."""
        self._flush_hooks.append(hook)

    def _flush_loop(self) -> None:
        """The flush deadline that does not wait for the next write: every quarter interval,
        flush what has waited at least half an interval since the last flush."""
        tick, due = self.flush_interval_s / 4, self.flush_interval_s / 2
        try:
            while not self._stop.wait(tick):
                if time.monotonic() < self._next_flush - self.flush_interval_s + due:
                    continue
                for hook in self._flush_hooks:
                    hook()
                with self._lock:
                    if self._finished:
                        return
                    file = self._file
                    if file._chunk_bytes or any(c._count for c in self._channels.values()):
                        self._flush_locked()
        except Exception:  # noqa: BLE001 - a closed or failing log: the writer reports it
            return

    # -- channels ---------------------------------------------------------------------------
    def add_channel(self, topic: str, field_names) -> Channel:
        """Register a numeric topic of named float64 fields and return its :class:`Channel`.

        ``topic`` follows Foxglove conventions (``/gear/state``); ``field_names`` are the
        DOF/signal names (``pinion.theta_z``), sanitised to IDL identifiers in the schema and
        kept verbatim in the channel metadata.
        """
        problems = []
        if not isinstance(topic, str) or not re.fullmatch(r"/[A-Za-z0-9_./-]*[A-Za-z0-9_]", topic):
            problems.append(Problem("topic", "must start with '/' and contain only letters, "
                                    "digits, '_', '.', '/' or '-'", topic))
        elif topic in self._channels or topic == TOPIC_LOG:
            problems.append(Problem("topic", "is already registered", topic))
        names = list(field_names) if not isinstance(field_names, str) else None
        if not names or not all(isinstance(n, str) and n for n in names):
            problems.append(Problem(f"{topic}.field_names",
                                    "must be a non-empty list of non-empty strings", field_names))
        elif len(set(names)) != len(names):
            problems.append(Problem(f"{topic}.field_names", "must be distinct",
                                    sorted({n for n in names if names.count(n) > 1})))
        if problems:
            raise SpecError(problems)
        idl_names = sanitize_field_names(names)
        struct_name = schema_name_for(topic)
        with self._lock:
            self._check_open()
            schema_id = self._file.register_schema(
                struct_name, "omgidl", idl_schema(struct_name, idl_names).encode())
            channel_id = self._file.register_channel(
                topic, "cdr", schema_id,
                {FIELDS_KEY: json.dumps(names, ensure_ascii=False), LAYOUT_KEY: LAYOUT_FLOAT64})
            channel = Channel(self, channel_id, topic, names, idl_names, self.buffer_rows)
            self._channels[topic] = channel
        return channel

    def channel(self, topic: str) -> Channel:
        """The channel registered for ``topic``."""
        try:
            return self._channels[topic]
        except KeyError:
            raise LogError(f"no channel registered for topic {topic!r}; known: "
                           f"{sorted(self._channels)}") from None

    def log(self, time_ns: int, message: str, *, level: str = "info", name: str = "gearbox",
            file: str = "", line: int = 0) -> None:
        """Log an event on ``/sim/log`` as a ``foxglove.Log`` JSON message.

        ``level`` is one of ``debug``, ``info``, ``warning``, ``error``, ``fatal``.
        """
        if type(time_ns) is not int and not isinstance(time_ns, np.integer) \
                or not 0 <= time_ns <= MAX_TIME_NS:
            raise LogError(f"{TOPIC_LOG}: time must be an integer 0 <= time_ns <= 2**63-1, "
                           f"got {time_ns!r}")
        if level not in LOG_LEVELS:
            raise LogError(f"{TOPIC_LOG}: level must be one of {list(LOG_LEVELS)}, got {level!r}")
        time_ns = int(time_ns)
        payload = json.dumps({"timestamp": {"sec": time_ns // 10**9, "nsec": time_ns % 10**9},
                              "level": LOG_LEVELS[level], "message": str(message),
                              "name": str(name), "file": str(file), "line": int(line)},
                             ensure_ascii=False).encode()
        with self._lock:
            self._check_open()
            if self._log_channel is None:
                schema_id = self._file.register_schema("foxglove.Log", "jsonschema",
                                                       FOXGLOVE_LOG_SCHEMA)
                self._log_channel = self._file.register_channel(TOPIC_LOG, "json", schema_id, {})
            self._file.add_message(self._log_channel, self._log_sequence, time_ns, payload)
            self._log_sequence += 1
            if self._file.chunk_full or time.monotonic() >= self._next_flush:
                self._flush_locked()

    # -- flushing and finishing ---------------------------------------------------------------
    def _closed_error(self) -> LogError:
        return LogError(f"log {self.path!r} is finished; no more writes")

    def _check_open(self) -> None:
        if self._finished:
            raise self._closed_error()

    def _flush_locked(self) -> None:
        for channel in self._channels.values():
            channel._drain()
        self._file.finalize_chunk()
        if self._fsync:
            self._file.fsync()
        self._next_flush = time.monotonic() + self.flush_interval_s

    def flush(self) -> None:
        """Write every buffered row and the open chunk to the file now."""
        with self._lock:
            self._check_open()
            self._flush_locked()

    def finish(self, status: str = "ok", extra: Mapping | None = None) -> None:
        """Write the ``run_end`` record and the indexed summary, and close the file.

        Parameters
        ----------
        status : str
            ``"ok"``, ``"error"``, ``"diverged"``, ... (``"recovered"`` is used by salvage).
        extra : mapping of str to str, number or bool, optional
            Further end-of-run facts (e.g. the number of steps or an error message).
        """
        problems = []
        if not isinstance(status, str) or not status:
            problems.append(Problem("status", "must be a non-empty string", status))
        end = _validate_metadata("extra", extra, problems)
        if problems:
            raise SpecError(problems)
        self._stop_flusher()
        with self._lock:
            self._check_open()
            self._finished = True
            try:
                for channel in self._channels.values():
                    channel._drain()
                    channel._rows = channel._rows[:0]  # later writes raise IndexError -> closed
                record = {"status": status,
                          "message_count": str(self._file.message_count),
                          "end_time_ns": str(self._file.end_time),
                          "wall_time_s": repr(round(time.monotonic() - self._wall_start, 6)),
                          **{k: v for k, v in end.items() if k != "status"}}
                self._file.add_metadata(RUN_END_METADATA, record)
                self._file.finish()
            except BaseException:
                self._file.abandon()
                raise

    def _stop_flusher(self) -> None:
        self._stop.set()
        if self._flusher is not None and self._flusher is not threading.current_thread():
            self._flusher.join()

    @property
    def finished(self) -> bool:
        return self._finished

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._finished:
            return
        if exc_type is None:
            self.finish("ok")
        else:
            self.finish("error", {"error": f"{exc_type.__name__}: {exc}"[:2000]})
