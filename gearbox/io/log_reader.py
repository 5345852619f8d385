"""Read the MCAP logs written by :mod:`gearbox.io.recorder`.

:func:`read_log` returns a whole run column by column: the chunks are located through the
summary and message indexes, decompressed once each, and the fixed-size float64 payloads of a
topic are decoded with one ``np.frombuffer`` view per run of consecutive messages (6-20x faster
than ``mcap``'s ``iter_messages``). The record-level helpers here (footer, summary, data-section
scan, chunk walk) also serve :mod:`gearbox.io.log_salvage`, which summarises a log finished or not
(:func:`log_info`, :func:`format_info`) and salvages a killed run (:func:`recover`); those
three are importable from this module too.

Every problem a user can meet (not an MCAP file, a foreign MCAP, a truncated run, a corrupted
chunk, a description that does not match its recorded hash) raises :class:`LogError` with a
message that says what to do; no traceback from the ``mcap`` package leaks out.
"""
from __future__ import annotations

import io
import json
import os
import struct
import zlib
from dataclasses import dataclass, field

import numpy as np
from mcap import records as _rec
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode

from ..core.errors import LogError
from .mcap_records import MAGIC, MESSAGE_PREFIX, _lz4, _zstd
from .recorder import (DESCRIPTION_ATTACHMENT, FIELDS_KEY, LAYOUT_FLOAT64, LAYOUT_KEY,
                       LOG_FORMAT, LOG_LEVELS, RUN_END_METADATA, RUN_METADATA, TOPIC_LOG,
                       sha256_hex)

_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4
_LEVEL_NAMES = {v: k for k, v in LOG_LEVELS.items()}
_RECOVER_HINT = "salvage the complete chunks with `gearbox log recover {path} FIXED.mcap`"


@dataclass(frozen=True)
class TopicData:
    """All messages of one numeric topic, in the order they were written.

    Attributes
    ----------
    times_ns : ndarray of int64, shape (n_messages,)
        Simulation time of each message [ns] (``log_time``).
    values : ndarray of float64, shape (n_messages, n_fields)
        Field values, bit-exact (NaN and ±inf included).
    field_names : tuple of str
        Original field names, e.g. ``("pinion.theta_z", ...)``.
    """

    times_ns: np.ndarray
    values: np.ndarray
    field_names: tuple

    def __len__(self) -> int:
        return len(self.times_ns)

    def column(self, name: str) -> np.ndarray:
        """Values of the field called ``name``, shape (n_messages,)."""
        try:
            return self.values[:, self.field_names.index(name)]
        except ValueError:
            raise LogError(f"no field {name!r}; fields are {list(self.field_names)}") from None


@dataclass(frozen=True)
class LogEvent:
    """One ``/sim/log`` event: time [ns], level name, source name and text."""

    time_ns: int
    level: str
    name: str
    message: str


@dataclass(frozen=True)
class RunLog:
    """A whole run read from a log.

    Attributes
    ----------
    path : str
    metadata : dict of str to dict of str to str
        Every metadata record by name (``"run"``, ``"run_end"``).
    attachments : dict of str to (media_type, bytes)
    description : str or None
        The transmission description, verbatim (its SHA-256 was checked).
    topics : dict of str to TopicData
    events : tuple of LogEvent
    status : str or None
        ``run_end`` status (``"ok"``, ``"error"``, ``"recovered"``, ...).
    """

    path: str
    metadata: dict
    attachments: dict
    description: str | None
    topics: dict
    events: tuple = field(default=())
    status: str | None = None

    @property
    def run(self) -> dict:
        """The ``run`` metadata record (version, kind, settings, hashes)."""
        return self.metadata[RUN_METADATA]


# -- low-level parsing ----------------------------------------------------------------------
def _parse(cls, body: bytes, what: str, path):
    try:
        if cls is _rec.Message:
            return _rec.Message.read(ReadDataStream(io.BytesIO(body)), len(body))
        return cls.read(ReadDataStream(io.BytesIO(body)))
    except Exception as exc:  # any parse failure of a damaged record
        raise LogError(f"{path}: corrupt {what} record ({exc})") from None


def _decompress(chunk, path, offset) -> bytes:
    try:
        if chunk.compression == "zstd":
            if _zstd is None:
                raise LogError(f"{path}: the log is zstd-compressed; install zstandard")
            data = _zstd.ZstdDecompressor().decompress(chunk.data,
                                                       max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            if _lz4 is None:
                raise LogError(f"{path}: the log is lz4-compressed; install lz4")
            data = _lz4.decompress(chunk.data)
        elif chunk.compression == "":
            data = chunk.data
        else:
            raise LogError(f"{path}: unknown chunk compression {chunk.compression!r}")
    except LogError:
        raise
    except Exception as exc:
        raise LogError(f"{path}: chunk at byte {offset} does not decompress ({exc})") from None
    if len(data) != chunk.uncompressed_size or (
            chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc):
        raise LogError(f"{path}: chunk at byte {offset} fails its CRC check (corrupted data)")
    return data


def _records(f, start: int, stop: int | None = None):
    """Yield ``(offset, opcode, body)`` of the records from ``start``; stop at ``stop`` or at the
    first incomplete record, then yield ``(offset, None, reason)``."""
    f.seek(start)
    offset = start
    while stop is None or offset < stop:
        head = f.read(9)
        if len(head) < 9:
            yield offset, None, "end of file" if not head else "truncated record header"
            return
        opcode, length = struct.unpack("<BQ", head)
        body = f.read(length) if length < (1 << 40) else b""
        if len(body) < length:
            yield offset, None, f"truncated record (opcode 0x{opcode:02x})"
            return
        yield offset, opcode, body
        offset += 9 + length


def _header_dtype(record_size: int, width: int | None = None) -> np.dtype:
    names = ["opcode", "length", "channel", "log_time", "cdr"]
    formats = ["u1", "<u8", "<u2", "<u8", "<u4"]
    offsets = [0, 1, 9, 15, 31]
    if width is not None:
        names, formats, offsets = names + ["values"], formats + [("<f8", (width,))], offsets + [35]
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": record_size})


def _runs(offsets: np.ndarray, record_size: int):
    """Split sorted record offsets into runs of back-to-back records of one size."""
    breaks = np.flatnonzero(np.diff(offsets) != record_size) + 1
    return np.split(offsets, breaks) if len(breaks) else [offsets]


def _decode_float_messages(buf: np.ndarray, offsets: np.ndarray, channel_id: int, width: int,
                           path) -> tuple[np.ndarray, np.ndarray]:
    """Times and values of fixed-size float64 messages at ``offsets`` of an uncompressed chunk."""
    record_size = MESSAGE_PREFIX + 4 + 8 * width
    offsets = np.sort(offsets.astype(np.int64))
    if len(offsets) and (offsets[0] < 0 or offsets[-1] + record_size > len(buf)):
        raise LogError(f"{path}: message index points outside its chunk")
    runs = _runs(offsets, record_size)
    dtype = _header_dtype(record_size, width)
    if len(runs) * 8 > len(offsets):  # interleaved messages: gather the records by index
        rows = buf[offsets[:, None] + np.arange(record_size)]
        views = [rows.reshape(-1).view(dtype)]
    else:
        views = [np.ndarray((len(r),), dtype, buffer=buf, offset=int(r[0])) for r in runs]
    for v in views:
        if not (np.all(v["opcode"] == Opcode.MESSAGE) and np.all(v["length"] == record_size - 9)
                and np.all(v["channel"] == channel_id) and np.all(v["cdr"] == 0x100)):
            raise LogError(f"{path}: a message of channel {channel_id} is not the fixed-size "
                           "little-endian float64 CDR record its schema promises (corrupt log)")
    return (np.concatenate([v["log_time"] for v in views]),
            np.concatenate([v["values"] for v in views]))


def _walk_chunk(data: bytes, widths: dict[int, int], path) -> dict:
    """Locate every message of an uncompressed chunk without a message index.

    Runs of same-channel fixed-size records are recognised with one vectorised check, so a
    chunk costs a handful of Python steps. Returns ``{channel: (log_times, offsets)}``.
    """
    buf = np.frombuffer(data, np.uint8)
    found: dict[int, tuple[list, list]] = {}
    p, n = 0, len(data)
    while p < n:
        if n - p < 9:
            raise LogError(f"{path}: chunk ends inside a record header (corrupt log)")
        opcode, length = struct.unpack_from("<BQ", data, p)
        if p + 9 + length > n:
            raise LogError(f"{path}: chunk ends inside a record (corrupt log)")
        if opcode == Opcode.MESSAGE and length >= MESSAGE_PREFIX - 9:
            channel_id, log_time = struct.unpack_from("<H", data, p + 9)[0], \
                struct.unpack_from("<Q", data, p + 15)[0]
            width = widths.get(channel_id)
            times, offsets = found.setdefault(channel_id, ([], []))
            if width is not None and length == MESSAGE_PREFIX - 9 + 4 + 8 * width:
                size = length + 9
                view = np.ndarray(((n - p) // size,), _header_dtype(size), buffer=buf, offset=p)
                ok = ((view["opcode"] == Opcode.MESSAGE) & (view["length"] == length)
                      & (view["channel"] == channel_id))
                k = len(ok) if ok.all() else int(np.argmin(ok))
                times.append(view["log_time"][:k].copy())
                offsets.append(p + size * np.arange(k, dtype=np.uint64))
                p += k * size
                continue
            times.append(np.array([log_time], np.uint64))
            offsets.append(np.array([p], np.uint64))
        p += 9 + length
    return {cid: (np.concatenate(t), np.concatenate(o)) for cid, (t, o) in found.items()}


# -- opening, summary, data-section scan ----------------------------------------------------
def _open(path):
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise LogError(f"cannot open log {os.fspath(path)!r}: {exc.strerror}") from None
    size = os.fstat(f.fileno()).st_size
    head = f.read(8)
    if head != MAGIC:
        f.close()
        if size == 0:
            raise LogError(f"{path} is empty (0 bytes): the run wrote nothing before it ended")
        raise LogError(f"{path} is not an MCAP file (it does not start with the MCAP magic bytes)")
    return f, size


def _footer(f, size):
    """The Footer record, or None when the file has no valid end (an interrupted run)."""
    if size < 8 + 9 + _FOOTER_SIZE + 8:
        return None
    f.seek(size - 8 - _FOOTER_SIZE)
    tail = f.read(_FOOTER_SIZE + 8)
    if tail[-8:] != MAGIC or tail[0] != Opcode.FOOTER or tail[1:9] != struct.pack("<Q", 20):
        return None
    start, offset_start, crc = struct.unpack_from("<QQI", tail, 9)
    return _rec.Footer(summary_start=start, summary_offset_start=offset_start, summary_crc=crc)


def _summary(f, size, footer, path) -> dict | None:
    if footer.summary_start == 0:
        return None
    footer_offset = size - 8 - _FOOTER_SIZE
    if not 8 < footer.summary_start <= footer_offset:
        raise LogError(f"{path}: the footer points outside the file (corrupt log)")
    f.seek(footer.summary_start)
    data = f.read(footer_offset - footer.summary_start)
    if footer.summary_crc:
        head = struct.pack("<BQQQ", Opcode.FOOTER, 20, footer.summary_start,
                           footer.summary_offset_start)
        if zlib.crc32(head, zlib.crc32(data)) != footer.summary_crc:
            raise LogError(f"{path}: the summary section fails its CRC check (corrupt log); "
                           + _RECOVER_HINT.format(path=path))
    found = {"schemas": {}, "channels": {}, "statistics": None, "chunks": [], "attachments": [],
             "metadata": []}
    kinds = {Opcode.SCHEMA: (_rec.Schema, "schemas"), Opcode.CHANNEL: (_rec.Channel, "channels"),
             Opcode.STATISTICS: (_rec.Statistics, "statistics"),
             Opcode.CHUNK_INDEX: (_rec.ChunkIndex, "chunks"),
             Opcode.ATTACHMENT_INDEX: (_rec.AttachmentIndex, "attachments"),
             Opcode.METADATA_INDEX: (_rec.MetadataIndex, "metadata")}
    for _, opcode, body in _records(io.BytesIO(data), 0):
        if opcode is None:
            break
        if opcode in kinds:
            cls, key = kinds[opcode]
            record = _parse(cls, body, cls.__name__, path)
            if key in ("schemas", "channels"):
                found[key][record.id] = record
            elif key == "statistics":
                found[key] = record
            else:
                found[key].append(record)
    return found


def _read_at(f, offset: int, length: int, cls, path):
    f.seek(offset)
    raw = f.read(length)
    if len(raw) < length or length < 9:
        raise LogError(f"{path}: an index points past the end of the file (corrupt log)")
    return _parse(cls, raw[9:], cls.__name__, path)


def _scan(f, path):
    """Walk the data section record by record, yielding ``(kind, offset, record, body)``; the
    last item is ``("end", offset, reason, None)``. Chunks are yielded undecoded."""
    kinds = {Opcode.SCHEMA: _rec.Schema, Opcode.CHANNEL: _rec.Channel,
             Opcode.METADATA: _rec.Metadata, Opcode.ATTACHMENT: _rec.Attachment,
             Opcode.CHUNK: _rec.Chunk, Opcode.HEADER: _rec.Header}
    for offset, opcode, body in _records(f, 8):
        if opcode is None:
            yield "end", offset, body, None
            return
        if opcode == Opcode.DATA_END:
            yield "end", offset, "end of data section", None
            return
        if opcode in kinds:
            yield kinds[opcode].__name__.lower(), offset, _parse(kinds[opcode], body,
                                                                 kinds[opcode].__name__, path), body


def _float_width(channel) -> int | None:
    """Number of float64 fields of a gearbox numeric channel, else None."""
    if channel.metadata.get(LAYOUT_KEY) != LAYOUT_FLOAT64 or channel.message_encoding != "cdr":
        return None
    try:
        return len(json.loads(channel.metadata[FIELDS_KEY]))
    except (KeyError, ValueError, TypeError):
        return None


def _check_gearbox(run: dict | None, path, library: str) -> None:
    if run is None or not str(run.get("format", "")).startswith("gearbox-mcap/"):
        raise LogError(f"{path} is an MCAP file but not a gearbox log: it has no {RUN_METADATA!r} "
                       f"metadata record of format {LOG_FORMAT!r} (written by {library!r})")
    if run["format"] != LOG_FORMAT:
        raise LogError(f"{path} has log format {run['format']!r}; this gearbox reads "
                       f"{LOG_FORMAT!r} (upgrade gearbox)")


def _library(f, path) -> str:
    for kind, _, record, _ in _scan(f, path):
        return record.library if kind == "header" else "?"
    return "?"


def _incomplete_error(f, path) -> LogError:
    try:
        library = _library(f, path)
    except LogError:
        library = "?"
    who = "gearbox" if library.startswith("gearbox/") else f"another program ({library})"
    return LogError(f"{path} is truncated or unfinished: it has no MCAP footer, so the run "
                    f"(written by {who}) was interrupted before finish(); "
                    + _RECOVER_HINT.format(path=path))


def _event(message, path) -> LogEvent:
    try:
        d = json.loads(message.data)
        return LogEvent(message.log_time, _LEVEL_NAMES.get(d.get("level"), "unknown"),
                        str(d.get("name", "")), str(d.get("message", "")))
    except (ValueError, AttributeError):
        raise LogError(f"{path}: a {TOPIC_LOG} message is not foxglove.Log JSON") from None


# -- public API -----------------------------------------------------------------------------
def read_log(path) -> RunLog:
    """Read a finished gearbox log completely.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    RunLog

    Raises
    ------
    LogError
        Not an MCAP file, a foreign MCAP, a truncated or unindexed file (salvage it with
        :func:`recover`), a corrupted chunk, or a description whose SHA-256 differs from the
        hash recorded in the ``run`` metadata.
    """
    f, size = _open(path)
    with f:
        footer = _footer(f, size)
        if footer is None:
            raise _incomplete_error(f, path)
        summary = _summary(f, size, footer, path)
        if summary is None or (summary["statistics"] and summary["statistics"].message_count
                               and not summary["chunks"]):
            raise LogError(f"{path} has no index (summary section); "
                           + _RECOVER_HINT.format(path=path))
        metadata = {}
        for index in summary["metadata"]:
            record = _read_at(f, index.offset, index.length, _rec.Metadata, path)
            metadata[record.name] = dict(record.metadata)
        _check_gearbox(metadata.get(RUN_METADATA), path, _library(f, path))
        run = metadata[RUN_METADATA]
        attachments = {}
        for index in summary["attachments"]:
            record = _read_at(f, index.offset, index.length, _rec.Attachment, path)
            attachments[record.name] = (record.media_type, bytes(record.data))
        description = None
        if "description_sha256" in run or DESCRIPTION_ATTACHMENT in attachments:
            if DESCRIPTION_ATTACHMENT not in attachments or "description_sha256" not in run:
                raise LogError(f"{path}: the description attachment and its recorded hash "
                               "must come together; one of them is missing")
            text = attachments[DESCRIPTION_ATTACHMENT][1]
            if sha256_hex(text) != run["description_sha256"]:
                raise LogError(f"{path}: the attached {DESCRIPTION_ATTACHMENT} does not match "
                               f"the SHA-256 recorded for the run ({run['description_sha256']}); "
                               "the log was altered after it was written")
            description = text.decode("utf-8")
        channels = summary["channels"]
        widths = {cid: w for cid, c in channels.items() if (w := _float_width(c)) is not None}
        log_ids = {cid for cid, c in channels.items()
                   if c.topic == TOPIC_LOG and c.message_encoding == "json"}
        parts = {cid: ([], []) for cid in widths}
        events = []
        for chunk_index in sorted(summary["chunks"], key=lambda c: c.chunk_start_offset):
            start = chunk_index.chunk_start_offset
            f.seek(start)
            raw = f.read(chunk_index.chunk_length + chunk_index.message_index_length)
            if len(raw) < chunk_index.chunk_length:
                raise LogError(f"{path}: a chunk index points past the end of the file")
            chunk = _parse(_rec.Chunk, raw[9:chunk_index.chunk_length], "Chunk", path)
            buf = np.frombuffer(_decompress(chunk, path, start), np.uint8)
            for cid, index_offset in chunk_index.message_index_offsets.items():
                rel = index_offset - start
                if cid not in widths and cid not in log_ids:
                    continue
                (nbytes,) = struct.unpack_from("<I", raw, rel + 11)
                pairs = np.frombuffer(raw, "<u8", nbytes // 8, rel + 15).reshape(-1, 2)
                if cid in widths:
                    times, values = _decode_float_messages(buf, pairs[:, 1], cid, widths[cid],
                                                           path)
                    parts[cid][0].append(times)
                    parts[cid][1].append(values)
                else:
                    for offset in np.sort(pairs[:, 1]).tolist():
                        (length,) = struct.unpack_from("<Q", buf, offset + 1)
                        message = _parse(_rec.Message, buf[offset + 9:offset + 9 + length]
                                         .tobytes(), "Message", path)
                        events.append(_event(message, path))
    topics = {}
    for cid, (times, values) in parts.items():
        names = tuple(json.loads(channels[cid].metadata[FIELDS_KEY]))
        t = np.concatenate(times).astype(np.int64) if times else np.empty(0, np.int64)
        v = np.concatenate(values) if values else np.empty((0, len(names)))
        t.flags.writeable = v.flags.writeable = False
        topics[channels[cid].topic] = TopicData(t, v, names)
    end = metadata.get(RUN_END_METADATA)
    return RunLog(path=os.fspath(path), metadata=metadata, attachments=attachments,
                  description=description, topics=topics, events=tuple(events),
                  status=None if end is None else end.get("status"))


_SALVAGE = ("log_info", "format_info", "recover")


def __getattr__(name):
    # log_info, format_info and recover live in gearbox.io.log_salvage (which imports this module,
    # so they are looked up on first use rather than imported here)
    if name in _SALVAGE:
        from . import log_salvage as logsalvage
        return getattr(logsalvage, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
