"""Verification of a finished gearbox MCAP log: every record read and checked, then indexed.

:func:`verify_log` (used by :mod:`gearbox.io.log_reader` before it reads a log column by column)
walks the data section of a log that has a footer and a summary completely, on the record layer
of :mod:`gearbox.io.log_scan`: every record complete and of a data-section kind, each chunk
decompressed and its CRC checked (on a second thread, while the walk decodes), each message
index checked against the messages it points at; then the summary's indexes and statistics are
cross-checked against what the data section holds, and the data-section CRC against its
DataEnd record. Every problem raises :class:`LogError` naming the record and its byte offset;
the ``/sim/log`` events found on the way are returned as :class:`LogEvent`.
"""
from __future__ import annotations

import json
import queue
import struct
import threading
import zlib
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
from mcap import records as _rec
from mcap.opcode import Opcode

from ..core.errors import LogError
from .log_scan import (RECOVER_HINT, attachment_crc_problem, check_gearbox, decode_float_messages,
                       decompress_chunk, float_width, iter_records, parse_record, read_footer,
                       read_record_at, read_summary, scan_data_section)
from .mcap_records import MAGIC, MESSAGE_PREFIX
from .recorder import LOG_LEVELS, RUN_METADATA, TOPIC_LOG

__all__ = ["LogEvent", "verify_log"]

_LEVEL_NAMES = {v: k for k, v in LOG_LEVELS.items()}


@dataclass(frozen=True)
class LogEvent:
    """One ``/sim/log`` event: time [ns], level name, source name and text."""

    time_ns: int
    level: str
    name: str
    message: str


def _library(f, path) -> str:
    for kind, _, record, _ in scan_data_section(f, path):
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
                    + RECOVER_HINT.format(path=path))


def _event(message, path) -> LogEvent:
    try:
        d = json.loads(message.data)
        return LogEvent(message.log_time, _LEVEL_NAMES.get(d.get("level"), "unknown"),
                        str(d.get("name", "")), str(d.get("message", "")))
    except (ValueError, AttributeError):
        raise LogError(f"{path}: a {TOPIC_LOG} message is not foxglove.Log JSON") from None


class _Crcs:
    """CRC-32 work on a second thread (``zlib.crc32`` releases the GIL on large buffers): the
    data section's running CRC and each chunk's check, while the reader decodes."""

    def __init__(self, initial: int):
        self.value, self.failure = initial, None
        self._queue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while (item := self._queue.get()) is not None:
            if item[0] == "data":
                for buf in item[1]:
                    self.value = zlib.crc32(buf, self.value)
            elif self.failure is None and zlib.crc32(item[2]) != item[3]:
                self.failure = item[1]

    def data(self, *bufs) -> None:
        self._queue.put(("data", bufs))

    def check(self, failure: str, data, expected: int) -> None:
        self._queue.put(("check", failure, data, expected))

    def finish(self) -> int:
        self._queue.put(None)
        self._thread.join()
        return self.value


def _chunk_record(body: bytes, where: str):
    """The fields of a Chunk record, its compressed records as a view of ``body`` (no copy)."""
    try:
        start, end, size, crc, n = struct.unpack_from("<QQQII", body, 0)
        name = bytes(body[32:32 + n]).decode("utf-8")
        if len(name) != n:
            raise ValueError
        (length,) = struct.unpack_from("<Q", body, 32 + n)
        if 40 + n + length != len(body):
            raise ValueError
    except (struct.error, ValueError, UnicodeDecodeError):
        raise LogError(f"{where}: its fields do not fit the record (corrupt log)") from None
    return SimpleNamespace(message_start_time=start, message_end_time=end, uncompressed_size=size,
                           uncompressed_crc=crc, compression=name,
                           data=memoryview(body)[40 + n:])


def _walk_data_section(f, path, stop: int) -> dict:
    """Read the data section of a finished log completely, checking each record as it goes.

    Every record must be complete and of a data-section kind; each chunk decompresses to its
    recorded size and CRC; each Message Index record follows its chunk, has consistent length
    fields, lists times inside the chunk's range that equal the log times of the messages it
    points at, and the indexes of a chunk together cover every byte of it exactly once (no
    message unindexed, none counted twice); the chunk's time range is its messages' range.
    The data-section CRC is accumulated on the way (checked by the caller)."""
    out = {"header": None, "schemas": {}, "channels": {}, "metadata": [], "attachments": [],
           "chunks": [], "data_end": None, "data_end_offset": None, "events": [], "parts": {},
           "counts": {}, "start": None, "end": None, "crc": None, "attachment_problems": []}
    crcs = _Crcs(zlib.crc32(MAGIC))
    try:
        _walk_records(f, path, stop, out, crcs)
    except BaseException as exc:
        crcs.finish()
        if crcs.failure and isinstance(exc, LogError):   # a chunk that fails its CRC: say
            raise LogError(crcs.failure) from None        # so rather than what broke after
        raise
    out["crc"] = crcs.finish()
    if crcs.failure:
        raise LogError(crcs.failure)
    return out


def _walk_records(f, path, stop: int, out: dict, crcs: _Crcs) -> None:
    """The record-by-record part of :func:`_walk_data_section` (fills ``out``)."""
    widths: dict[int, int] = {}
    log_ids: set = set()
    hint = RECOVER_HINT.format(path=path)
    current = None

    def fail(offset, what, rule):
        raise LogError(f"{path}: {what} record at byte {offset}: {rule} (corrupt log); {hint}")

    def finish_chunk(c):
        offs = np.concatenate(c["offsets"]) if c["offsets"] else np.empty(0, np.int64)
        sizes = np.concatenate(c["sizes"]) if c["sizes"] else np.empty(0, np.int64)
        n = len(c["buf"])
        if len(offs):
            order = np.argsort(offs, kind="stable")
            o, z = offs[order], sizes[order]
            ok = o[0] == 0 and o[-1] + z[-1] == n and np.array_equal(o[1:], o[:-1] + z[:-1])
        else:
            ok = n == 0
        if not ok:
            fail(c["offset"], "Chunk", f"its message indexes list {len(offs)} message(s) that do "
                 f"not cover its {n} bytes exactly once (a message unindexed, indexed twice, "
                 "or an index entry that points between records)")
        if len(offs) and (c["tmin"] != c["chunk"].message_start_time
                          or c["tmax"] != c["chunk"].message_end_time):
            fail(c["offset"], "Chunk", f"its time range [{c['chunk'].message_start_time}, "
                 f"{c['chunk'].message_end_time}] ns is not its messages' [{c['tmin']}, "
                 f"{c['tmax']}] ns")
        for cid, k in c["counts"].items():
            out["counts"][cid] = out["counts"].get(cid, 0) + k
        if len(offs):
            out["start"] = c["tmin"] if out["start"] is None else min(out["start"], c["tmin"])
            out["end"] = c["tmax"] if out["end"] is None else max(out["end"], c["tmax"])
        del c["buf"], c["offsets"], c["sizes"]
        out["chunks"].append(c)

    for offset, opcode, body in iter_records(f, 8, stop=stop, size=stop):
        if opcode is None:
            raise LogError(f"{path}: data section: {body} (corrupt log); {hint}")
        if opcode != Opcode.MESSAGE_INDEX and current is not None:
            finish_chunk(current)
            current = None
        if opcode == Opcode.DATA_END:
            out["data_end"] = parse_record(_rec.DataEnd, body, f"DataEnd (byte {offset})", path)
            out["data_end_offset"] = offset
            if offset + 9 + len(body) != stop:
                fail(offset, "DataEnd", f"{stop - offset - 9 - len(body)} byte(s) lie between it "
                     "and the summary section")
            break
        crcs.data(struct.pack("<BQ", opcode, len(body)), body)
        if opcode == Opcode.HEADER:
            if offset != 8:
                fail(offset, "Header", "a second Header record")
            out["header"] = parse_record(_rec.Header, body, "Header", path)
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            cls = _rec.Schema if opcode == Opcode.SCHEMA else _rec.Channel
            record = parse_record(cls, body, f"{cls.__name__} (byte {offset})", path)
            group = out["schemas" if opcode == Opcode.SCHEMA else "channels"]
            if group.get(record.id, record) != record:
                fail(offset, cls.__name__, f"id {record.id} is registered twice, differently")
            group[record.id] = record
            if opcode == Opcode.CHANNEL:
                width = float_width(record)
                if width is not None:
                    widths[record.id] = width
                    out["parts"].setdefault(record.id, ([], []))
                elif record.topic == TOPIC_LOG and record.message_encoding == "json":
                    log_ids.add(record.id)
        elif opcode == Opcode.METADATA:
            record = parse_record(_rec.Metadata, body, f"Metadata (byte {offset})", path)
            out["metadata"].append((offset, 9 + len(body), record))
        elif opcode == Opcode.ATTACHMENT:
            problem = attachment_crc_problem(body, required=False)
            if problem:
                fail(offset, "Attachment", problem)
            (crc,) = struct.unpack_from("<I", body, len(body) - 4)
            record = parse_record(_rec.Attachment, body, f"Attachment (byte {offset})", path)
            if crc == 0:
                out["attachment_problems"].append((offset, record.name))
            out["attachments"].append((offset, 9 + len(body), record))
        elif opcode == Opcode.CHUNK:
            where = f"{path}: Chunk record at byte {offset}"
            chunk = _chunk_record(body, where)
            data = decompress_chunk(chunk, path, offset, check_crc=False)
            crcs.check(f"{where} fails its CRC check (corrupt data); {hint}", data,
                       chunk.uncompressed_crc)
            buf = np.frombuffer(data, np.uint8)
            current = {"offset": offset, "length": 9 + len(body), "chunk": chunk, "buf": buf,
                       "indexes": {}, "index_bytes": 0, "offsets": [], "sizes": [],
                       "counts": {}, "tmin": None, "tmax": None}
        elif opcode == Opcode.MESSAGE_INDEX:
            if current is None:
                fail(offset, "MessageIndex", "it does not follow a chunk")
            if len(body) < 6:
                fail(offset, "MessageIndex", "shorter than its fixed fields")
            cid, nbytes = struct.unpack_from("<HI", body, 0)
            if nbytes != len(body) - 6 or nbytes % 16:
                fail(offset, "MessageIndex", f"its entries take {nbytes} bytes, the record "
                     f"{len(body) - 6} (each entry is 16)")
            if cid in current["indexes"]:
                fail(offset, "MessageIndex", f"a second index of channel {cid} for one chunk")
            if cid not in out["channels"]:
                fail(offset, "MessageIndex", f"channel {cid} is not registered before it")
            current["indexes"][cid] = offset
            current["index_bytes"] += 9 + len(body)
            pairs = np.frombuffer(body, "<u8", nbytes // 8, 6).reshape(-1, 2)
            if not len(pairs):
                continue
            chunk = current["chunk"]
            times, offs = pairs[:, 0], pairs[:, 1]
            t0, t1 = int(times.min()), int(times.max())
            if t0 < chunk.message_start_time or t1 > chunk.message_end_time:
                fail(offset, "MessageIndex", f"it lists times [{t0}, {t1}] ns outside its "
                     f"chunk's range [{chunk.message_start_time}, {chunk.message_end_time}] ns")
            if int(offs.max()) >= len(current["buf"]):
                fail(offset, "MessageIndex", "an entry points outside its chunk")
            order = np.argsort(offs, kind="stable")
            offs, times = offs[order].astype(np.int64), times[order]
            buf = current["buf"]
            if cid in widths:
                try:
                    got, values = decode_float_messages(buf, offs, cid, widths[cid], path,
                                                        presorted=True)
                except LogError as exc:
                    fail(offset, "MessageIndex", str(exc).removeprefix(f"{path}: "))
                if not np.array_equal(got, times):
                    fail(offset, "MessageIndex", "its log times differ from those of the "
                         "messages it points at")
                out["parts"][cid][0].append(got)
                out["parts"][cid][1].append(values)
                sizes = np.full(len(offs), MESSAGE_PREFIX + 4 + 8 * widths[cid], np.int64)
            elif cid in log_ids:
                sizes = np.empty(len(offs), np.int64)
                for i, (o, t) in enumerate(zip(offs.tolist(), times.tolist())):
                    if o + 9 > len(buf):
                        fail(offset, "MessageIndex", "an entry points past its chunk's end")
                    op, length = struct.unpack_from("<BQ", buf, o)
                    if op != Opcode.MESSAGE or length > len(buf) - o - 9 \
                            or length < MESSAGE_PREFIX - 9:
                        fail(offset, "MessageIndex", f"entry at chunk byte {o} is not a "
                             "complete Message record")
                    message = parse_record(_rec.Message, buf[o + 9:o + 9 + length].tobytes(),
                                           "Message", path)
                    if message.channel_id != cid or message.log_time != t:
                        fail(offset, "MessageIndex", f"entry at chunk byte {o} points at a "
                             "message of another channel or time")
                    out["events"].append(_event(message, path))
                    sizes[i] = 9 + length
            else:
                fail(offset, "MessageIndex", f"channel {cid} has a layout this gearbox does not "
                     "read")
            current["offsets"].append(offs)
            current["sizes"].append(sizes)
            current["counts"][cid] = current["counts"].get(cid, 0) + len(offs)
            current["tmin"] = t0 if current["tmin"] is None else min(current["tmin"], t0)
            current["tmax"] = t1 if current["tmax"] is None else max(current["tmax"], t1)
        else:
            fail(offset, f"opcode 0x{opcode:02x}", "this kind of record does not belong in a "
                 "gearbox log's data section")
    if out["data_end"] is None:
        raise LogError(f"{path}: the data section has no DataEnd record before the summary "
                       f"(corrupt log); {hint}")


def _cross_check(summary: dict, walk: dict, path) -> None:
    """The summary's indexes and statistics against what the data section holds."""
    hint = RECOVER_HINT.format(path=path)

    def fail(rule):
        raise LogError(f"{path}: {rule} (corrupt log); {hint}")

    chunks = sorted(summary["chunks"], key=lambda c: c.chunk_start_offset)
    if len(chunks) != len(walk["chunks"]):
        fail(f"the summary indexes {len(chunks)} chunk(s), the data section holds "
             f"{len(walk['chunks'])}")
    for ci, c in zip(chunks, walk["chunks"]):
        chunk = c["chunk"]
        expected = {"chunk_start_offset": c["offset"], "chunk_length": c["length"],
                    "message_index_offsets": c["indexes"],
                    "message_index_length": c["index_bytes"], "compression": chunk.compression,
                    "compressed_size": len(chunk.data),
                    "uncompressed_size": chunk.uncompressed_size,
                    "message_start_time": chunk.message_start_time,
                    "message_end_time": chunk.message_end_time}
        for key, value in expected.items():
            if getattr(ci, key) != value:
                fail(f"ChunkIndex record of the chunk at byte {c['offset']}: its {key} "
                     "disagrees with the chunk")
    for key, cls in (("attachments", "AttachmentIndex"), ("metadata", "MetadataIndex")):
        index = sorted(summary[key], key=lambda r: r.offset)
        found = walk[key]
        if len(index) != len(found):
            fail(f"the summary has {len(index)} {cls} record(s), the data section "
                 f"{len(found)} {key} record(s)")
        for ix, (offset, length, record) in zip(index, found):
            same = ix.offset == offset and ix.length == length and ix.name == record.name
            if same and key == "attachments":
                same = (ix.media_type == record.media_type and ix.data_size == len(record.data)
                        and ix.create_time == record.create_time
                        and ix.log_time == record.log_time)
            if not same:
                fail(f"{cls} record for the record at byte {offset} disagrees with it")
    for key in ("schemas", "channels"):
        for rid in set(summary[key]) | set(walk[key]):
            if summary[key].get(rid) != walk[key].get(rid):
                fail(f"{key[:-1]} {rid} differs between the summary and the data section")
    stats = summary["statistics"]
    if stats is None:
        fail("the summary has no Statistics record")
    counts = {cid: walk["counts"].get(cid, 0) for cid in walk["channels"]}
    total = sum(counts.values())
    expected = {"message_count": total, "schema_count": len(walk["schemas"]),
                "channel_count": len(walk["channels"]),
                "attachment_count": len(walk["attachments"]),
                "metadata_count": len(walk["metadata"]), "chunk_count": len(walk["chunks"])}
    if total:
        expected.update(message_start_time=walk["start"], message_end_time=walk["end"])
    for key, value in expected.items():
        if getattr(stats, key) != value:
            fail(f"Statistics record: {key} is {getattr(stats, key)}, the data section has "
                 f"{value}")
    for cid in set(counts) | set(stats.channel_message_counts):
        if stats.channel_message_counts.get(cid, 0) != counts.get(cid, 0):
            fail(f"Statistics record: channel {cid} has {stats.channel_message_counts.get(cid, 0)}"
                 f" message(s), the chunks {counts.get(cid, 0)}")


def verify_log(f, size, path):
    """``(summary, walk)`` of a finished log, every check of :func:`_walk_data_section`,
    :func:`_cross_check` and the data-section CRC passed."""
    footer = read_footer(f, size)
    if footer is None:
        raise _incomplete_error(f, path)
    summary = read_summary(f, size, footer, path)
    if summary is None:
        raise LogError(f"{path} has no index (summary section); "
                       + RECOVER_HINT.format(path=path))
    run = None                    # a foreign MCAP is named as such before the strict checks
    for index in summary["metadata"]:
        if index.name == RUN_METADATA:
            record = read_record_at(f, index.offset, index.length, _rec.Metadata, path, size)
            run = dict(record.metadata)
            break
    check_gearbox(run, path, _library(f, path))
    walk = _walk_data_section(f, path, footer.summary_start)
    crc = walk["data_end"].data_section_crc
    if crc and crc != walk["crc"]:
        raise LogError(f"{path}: the data section fails its CRC check (DataEnd record at byte "
                       f"{walk['data_end_offset']}; corrupt log); "
                       + RECOVER_HINT.format(path=path))
    _cross_check(summary, walk, path)
    return summary, walk
