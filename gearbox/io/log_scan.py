"""The record layer of reading gearbox's MCAP logs: walk, parse and decompress records.

Shared by :mod:`gearbox.io.log_verify` (which checks a finished log record by record before
:mod:`gearbox.io.log_reader` reads it column by column) and :mod:`gearbox.io.log_salvage`
(which summarises any log and salvages a killed run): opening a log safely (regular files
only, no blocking on FIFOs), the footer and summary, the data-section scan with every record
length checked against the bytes that remain before anything is read, record parsing, chunk
decompression with CRC and size checks, attachment CRCs, and the walk and decoding of a
chunk's messages. Every problem raises :class:`LogError` naming the record and its byte offset.
"""
from __future__ import annotations

import io
import json
import os
import stat
import struct
import zlib

import numpy as np
from mcap import records as _rec
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode

from ..core.errors import LogError
from .mcap_records import LZ4, MAGIC, MESSAGE_PREFIX, ZSTD
from .recorder import FIELDS_KEY, LAYOUT_FLOAT64, LAYOUT_KEY, LOG_FORMAT, READ_FORMATS, RUN_METADATA

_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4
RECOVER_HINT = "salvage the complete chunks with `gearbox log recover {path} FIXED.mcap`"
# Opcodes the MCAP specification defines (0x00 and 0x10-0x7f are reserved; 0x80-0xff private).
_DEFINED_OPCODES = frozenset(range(0x01, 0x10))
# Largest uncompressed chunk accepted: the writer closes chunks at 1 MiB (a single message may
# make one larger); a length beyond this is a corrupted field, refused before allocating.
MAX_CHUNK_BYTES = 1 << 30


def parse_record(cls, body: bytes, what: str, path):
    try:
        if cls is _rec.Message:
            return _rec.Message.read(ReadDataStream(io.BytesIO(body)), len(body))
        return cls.read(ReadDataStream(io.BytesIO(body)))
    except Exception as exc:  # any parse failure of a damaged record
        raise LogError(f"{path}: corrupt {what} record ({exc})") from None


def decompress_chunk(chunk, path, offset, check_crc: bool = True) -> bytes:
    """Uncompressed bytes of a Chunk record, checked against its size and CRC-32."""
    where = f"{path}: Chunk record at byte {offset}"
    if not 0 <= chunk.uncompressed_size <= MAX_CHUNK_BYTES:
        raise LogError(f"{where} claims {chunk.uncompressed_size} uncompressed bytes (more than "
                       f"{MAX_CHUNK_BYTES}; corrupt log)")
    if chunk.uncompressed_crc == 0:
        raise LogError(f"{where} has no CRC (uncompressed_crc = 0); gearbox always writes one "
                       "(corrupt log)")
    try:
        if chunk.compression == "zstd":
            if ZSTD is None:
                raise LogError(f"{path}: the log is zstd-compressed; install zstandard")
            size = ZSTD.frame_content_size(chunk.data)
            if size != chunk.uncompressed_size:
                raise LogError(f"{where}: its zstd frame holds {size} bytes, the record says "
                               f"{chunk.uncompressed_size} (corrupt log)")
            data = ZSTD.ZstdDecompressor().decompress(chunk.data,
                                                       max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            if LZ4 is None:
                raise LogError(f"{path}: the log is lz4-compressed; install lz4")
            size = LZ4.get_frame_info(chunk.data).get("content_size")
            if size and size != chunk.uncompressed_size:
                raise LogError(f"{where}: its lz4 frame holds {size} bytes, the record says "
                               f"{chunk.uncompressed_size} (corrupt log)")
            data = LZ4.decompress(chunk.data)
        elif chunk.compression == "":
            data = chunk.data
        else:
            raise LogError(f"{where}: unknown chunk compression {chunk.compression[:40]!r}")
    except LogError:
        raise
    except Exception as exc:
        raise LogError(f"{where} does not decompress ({type(exc).__name__}; corrupt log)") \
            from None
    if len(data) != chunk.uncompressed_size or (check_crc and zlib.crc32(data)
                                                != chunk.uncompressed_crc):
        raise LogError(f"{where} fails its CRC check (corrupt data)")
    return data


def iter_records(f, start: int, stop: int | None = None, size: int | None = None):
    """Yield ``(offset, opcode, body)`` of the records from ``start``; stop at ``stop`` or at the
    first incomplete or invalid record, then yield ``(offset, None, reason)``.

    A record's length is checked against the bytes left (``size``: the file size) before its
    body is read, and an opcode the format does not define (a zero-filled region reads as
    opcode 0x00) ends the walk, so neither a corrupted length nor a long zero tail costs more
    than one record's worth of work."""
    if size is None:
        size = f.seek(0, os.SEEK_END)
    end = size if stop is None else min(stop, size)
    f.seek(start)
    offset = start
    while stop is None or offset < stop:
        head = f.read(9) if offset + 9 <= end else f.read(max(0, end - offset))
        if len(head) < 9:
            yield offset, None, "end of file" if not head else "truncated record header"
            return
        opcode, length = struct.unpack("<BQ", head)
        if opcode not in _DEFINED_OPCODES:
            what = "zero-filled bytes" if opcode == 0 and length == 0 else \
                f"an invalid record opcode 0x{opcode:02x}"
            yield offset, None, f"{what} at byte {offset} (corrupt or never written)"
            return
        if length > end - offset - 9:
            yield offset, None, (f"truncated record (opcode 0x{opcode:02x} at byte {offset} "
                                 f"claims {length} bytes, {max(0, end - offset - 9)} remain)")
            return
        body = f.read(length)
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


def decode_float_messages(buf: np.ndarray, offsets: np.ndarray, channel_id: int, width: int,
                          path, presorted: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Times and values of fixed-size float64 messages at ``offsets`` of an uncompressed chunk
    (``presorted``: ``offsets`` are int64 and sorted already)."""
    record_size = MESSAGE_PREFIX + 4 + 8 * width
    if not presorted:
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


def walk_chunk(data: bytes, widths: dict[int, int], path) -> dict:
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
def open_log(path):
    """Open a log for reading: regular files only (a FIFO, device or directory is refused
    without blocking: the open itself is non-blocking)."""
    name = os.fspath(path)
    try:
        fd = os.open(name, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise LogError(f"cannot open log {name!r}: {exc.strerror}") from None
    except (TypeError, ValueError) as exc:
        raise LogError(f"cannot open log {name!r}: {exc}") from None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        kind = ("a FIFO" if stat.S_ISFIFO(info.st_mode) else "a directory"
                if stat.S_ISDIR(info.st_mode) else "a device" if stat.S_ISCHR(info.st_mode)
                or stat.S_ISBLK(info.st_mode) else "a socket" if stat.S_ISSOCK(info.st_mode)
                else "not a regular file")
        raise LogError(f"{name} is {kind}, not a regular file; a log must be a regular file")
    f = os.fdopen(fd, "rb")
    size = info.st_size
    head = f.read(8)
    if head != MAGIC:
        f.close()
        if size == 0:
            raise LogError(f"{path} is empty (0 bytes): the run wrote nothing before it ended")
        raise LogError(f"{path} is not an MCAP file (it does not start with the MCAP magic bytes)")
    return f, size


def read_footer(f, size):
    """The Footer record, or None when the file has no valid end (an interrupted run)."""
    if size < 8 + 9 + _FOOTER_SIZE + 8:
        return None
    f.seek(size - 8 - _FOOTER_SIZE)
    tail = f.read(_FOOTER_SIZE + 8)
    if tail[-8:] != MAGIC or tail[0] != Opcode.FOOTER or tail[1:9] != struct.pack("<Q", 20):
        return None
    start, offset_start, crc = struct.unpack_from("<QQI", tail, 9)
    return _rec.Footer(summary_start=start, summary_offset_start=offset_start, summary_crc=crc)


def read_summary(f, size, footer, path) -> dict | None:
    """The summary section's records, checked: CRC, every record complete and of a summary
    kind, summary offsets pointing at their groups. None when the file has no summary."""
    if footer.summary_start == 0:
        return None
    footer_offset = size - 8 - _FOOTER_SIZE
    if not 8 < footer.summary_start <= footer_offset:
        raise LogError(f"{path}: the footer points outside the file (corrupt log)")
    if footer.summary_offset_start and not (footer.summary_start <= footer.summary_offset_start
                                            <= footer_offset):
        raise LogError(f"{path}: the footer's summary offset section is outside the summary "
                       "(corrupt log)")
    f.seek(footer.summary_start)
    data = f.read(footer_offset - footer.summary_start)
    if footer.summary_crc:
        head = struct.pack("<BQQQ", Opcode.FOOTER, 20, footer.summary_start,
                           footer.summary_offset_start)
        if zlib.crc32(head, zlib.crc32(data)) != footer.summary_crc:
            raise LogError(f"{path}: the summary section fails its CRC check (corrupt log); "
                           + RECOVER_HINT.format(path=path))
    found = {"schemas": {}, "channels": {}, "statistics": None, "chunks": [], "attachments": [],
             "metadata": [], "summary_crc": footer.summary_crc, "offsets": []}
    kinds = {Opcode.SCHEMA: (_rec.Schema, "schemas"), Opcode.CHANNEL: (_rec.Channel, "channels"),
             Opcode.STATISTICS: (_rec.Statistics, "statistics"),
             Opcode.CHUNK_INDEX: (_rec.ChunkIndex, "chunks"),
             Opcode.ATTACHMENT_INDEX: (_rec.AttachmentIndex, "attachments"),
             Opcode.METADATA_INDEX: (_rec.MetadataIndex, "metadata"),
             Opcode.SUMMARY_OFFSET: (_rec.SummaryOffset, "offsets")}
    starts = {}
    for rel, opcode, body in iter_records(io.BytesIO(data), 0, size=len(data)):
        at = footer.summary_start + rel
        if opcode is None:
            if rel != len(data):
                raise LogError(f"{path}: summary section at byte {at}: {body} (corrupt log)")
            break
        if opcode not in kinds:
            raise LogError(f"{path}: a record of opcode 0x{opcode:02x} at byte {at} does not "
                           "belong in the summary section (corrupt log)")
        starts.setdefault(at, opcode)
        cls, key = kinds[opcode]
        record = parse_record(cls, body, f"{cls.__name__} (byte {at})", path)
        if key in ("schemas", "channels"):
            if record.id in found[key]:
                raise LogError(f"{path}: {cls.__name__} id {record.id} appears twice in the "
                               f"summary (byte {at}; corrupt log)")
            found[key][record.id] = record
        elif key == "statistics":
            if found[key] is not None:
                raise LogError(f"{path}: two Statistics records in the summary (corrupt log)")
            found[key] = record
        else:
            found[key].append(record)
    for o in found["offsets"]:
        if (o.group_length and starts.get(o.group_start) != o.group_opcode) or not (
                footer.summary_start <= o.group_start and o.group_start + o.group_length
                <= footer_offset):
            raise LogError(f"{path}: a summary offset record points at byte {o.group_start}, "
                           f"where no group of opcode 0x{o.group_opcode:02x} starts (corrupt log)")
    return found


def read_record_at(f, offset: int, length: int, cls, path, size=None):
    if size is None:
        size = f.seek(0, os.SEEK_END)
    if not (8 <= offset and 9 <= length and offset + length <= size):
        raise LogError(f"{path}: an index points past the end of the file (corrupt log)")
    f.seek(offset)
    raw = f.read(length)
    if len(raw) < length:
        raise LogError(f"{path}: an index points past the end of the file (corrupt log)")
    opcode = {_rec.Metadata: Opcode.METADATA, _rec.Attachment: Opcode.ATTACHMENT}.get(cls)
    if opcode is not None and (raw[0] != opcode or struct.unpack_from("<Q", raw, 1)[0]
                               != length - 9):
        raise LogError(f"{path}: the {cls.__name__} index points at byte {offset}, where no "
                       f"{cls.__name__} record of {length} bytes is (corrupt log)")
    return parse_record(cls, raw[9:], cls.__name__, path)


def scan_data_section(f, path):
    """Walk the data section record by record, yielding ``(kind, offset, record, body)``; the
    last item is ``("end", offset, reason, None)``. Chunks are yielded undecoded; an attachment
    whose CRC fails is yielded as ``("bad_attachment", offset, reason, body)``."""
    kinds = {Opcode.SCHEMA: _rec.Schema, Opcode.CHANNEL: _rec.Channel,
             Opcode.METADATA: _rec.Metadata, Opcode.ATTACHMENT: _rec.Attachment,
             Opcode.CHUNK: _rec.Chunk, Opcode.HEADER: _rec.Header}
    crc = zlib.crc32(MAGIC)
    for offset, opcode, body in iter_records(f, 8):
        if opcode is None:
            yield "end", offset, body, None
            return
        if opcode == Opcode.DATA_END:
            written = struct.unpack_from("<I", body, 0)[0] if len(body) >= 4 else 0
            yield "end", offset, "end of data section" + (
                "" if not written else " (its CRC verified)" if written == crc else
                " (its CRC FAILS: a schema, channel, metadata or header record was altered)"), \
                None
            return
        crc = zlib.crc32(body, zlib.crc32(struct.pack("<BQ", opcode, len(body)), crc))
        if opcode == Opcode.ATTACHMENT:
            problem = attachment_crc_problem(body, required=False)
            if problem:
                yield "bad_attachment", offset, problem, body
                continue
        if opcode in kinds:
            try:
                record = parse_record(kinds[opcode], body, kinds[opcode].__name__, path)
            except LogError as exc:
                yield "end", offset, f"{exc} at byte {offset}", None
                return
            yield kinds[opcode].__name__.lower(), offset, record, body


def attachment_crc_problem(body: bytes, required: bool) -> str:
    """Why an Attachment record's body fails its CRC-32 ('' when it passes)."""
    if len(body) < 4:
        return "too short for its CRC"
    (crc,) = struct.unpack_from("<I", body, len(body) - 4)
    if crc == 0:
        return "has no CRC (0)" if required else ""
    if zlib.crc32(memoryview(body)[:-4]) != crc:
        return "fails its CRC check"
    return ""


def float_width(channel) -> int | None:
    """Number of float64 fields of a gearbox numeric channel, else None."""
    if channel.metadata.get(LAYOUT_KEY) != LAYOUT_FLOAT64 or channel.message_encoding != "cdr":
        return None
    try:
        return len(json.loads(channel.metadata[FIELDS_KEY]))
    except (KeyError, ValueError, TypeError):
        return None


def check_gearbox(run: dict | None, path, library: str) -> None:
    if run is None or not str(run.get("format", "")).startswith("gearbox-mcap/"):
        raise LogError(f"{path} is an MCAP file but not a gearbox log: it has no {RUN_METADATA!r} "
                       f"metadata record of format {LOG_FORMAT!r} (written by {library[:80]!r})")
    if run["format"] not in READ_FORMATS:
        raise LogError(f"{path} has log format {run['format'][:40]!r}; this gearbox reads "
                       f"{', '.join(map(repr, READ_FORMATS))} (upgrade gearbox)")
