"""Byte-level MCAP output for :mod:`gearbox.io.recorder` and the salvage of :mod:`gearbox.io.log_salvage`.

Writes the records of the MCAP format (serialised by ``mcap.records``) to an unbuffered file, and
builds chunks of fixed-size float64 CDR messages with numpy: about 50 ns per message instead of
the ~3.7 µs of ``mcap.writer.Writer.add_message``. Every write hands whole records to the
operating system, so a killed process leaves a file whose complete chunks can be salvaged.
Also holds the naming rules shared by writer and reader (IDL identifiers of fields).
"""
from __future__ import annotations

import errno
import functools
import os
import re
import stat
import struct
import zlib

import numpy as np
from mcap import records as _rec
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode

try:  # zstandard is optional; without it chunks are stored uncompressed
    import zstandard as ZSTD
except ImportError:  # pragma: no cover - depends on the environment
    ZSTD = None
try:
    import lz4.frame as LZ4
except ImportError:  # pragma: no cover
    LZ4 = None

CDR_HEADER = b"\x00\x01\x00\x00"  # CDR, little endian, no options
MAGIC = b"\x89MCAP0\r\n"
MAX_TIME_NS = 2**63 - 1
# Bytes of a Message record before its payload: opcode, length, channel id, sequence, 2 times.
MESSAGE_PREFIX = 1 + 8 + 2 + 4 + 8 + 8

# OMG IDL 4 keywords (case-insensitive); a field may not be named like one.
_IDL_KEYWORDS = frozenset("""abstract any alias attribute bitfield bitmask bitset boolean case char
component connector const consumes context custom default double emits enum eventtype exception
factory false finder fixed float getraises home import in inout interface local long manages map
mirrorport module multiple native object octet oneway out primarykey private port porttype
provides public publishes raises readonly setraises sequence short string struct supports switch
true truncatable typedef typeid typename typeprefix unsigned union uses valuebase valuetype void
wchar wstring int8 uint8 int16 int32 int64 uint16 uint32 uint64""".split())



def sanitize_field_names(field_names) -> list[str]:
    """Map field names to distinct OMG IDL identifiers, e.g. ``pinion.theta_z -> pinion_theta_z``.

    Characters outside ``[A-Za-z0-9_]`` become ``_``; runs of ``_`` collapse and leading or
    trailing ones go (IDL reserves a leading ``_``); a name that starts with a digit, is empty
    or is an IDL keyword gets the prefix ``f_``; names that collide (IDL compares identifiers
    without case) get ``_2``, ``_3``, ... The original names are kept in the channel metadata.
    """
    out, seen = [], set()
    for name in field_names:
        ident = re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9_]", "_", str(name))).strip("_")
        if not ident or ident[0].isdigit() or ident.lower() in _IDL_KEYWORDS:
            ident = "f_" + ident
        candidate, k = ident, 2
        while candidate.lower() in seen:
            candidate, k = f"{ident}_{k}", k + 1
        seen.add(candidate.lower())
        out.append(candidate)
    return out


def idl_schema(struct_name: str, idl_names) -> str:
    """OMG IDL text of a struct of ``double`` fields (the ``omgidl`` schema of a topic)."""
    body = "".join(f"  double {n};\n" for n in idl_names)
    return f"struct {struct_name} {{\n{body}}};\n"


def schema_name_for(topic: str) -> str:
    """IDL struct name of a topic: ``/gear/state -> gear_state``."""
    return sanitize_field_names([topic])[0]


@functools.lru_cache(maxsize=None)
def _message_dtype(width: int) -> np.dtype:
    """numpy record of one Message of ``width`` float64 fields in a CDR payload (packed)."""
    return np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"),
                     ("sequence", "<u4"), ("log_time", "<u8"), ("publish_time", "<u8"),
                     ("cdr", "<u4"), ("values", "<f8", (width,))])


_MESSAGE_OPCODE = int(Opcode.MESSAGE)   # a plain int: numpy converts an enum member slowly
_COUNTER = np.arange(1024, dtype=np.uint64)
_COUNTER.flags.writeable = False


def _counter(n: int) -> np.ndarray:
    """0, 1, ..., n-1 as uint64 (read-only; a view of one array grown as needed)."""
    global _COUNTER
    if n > len(_COUNTER):
        grown = np.arange(max(n, 2 * len(_COUNTER)), dtype=np.uint64)
        grown.flags.writeable = False
        _COUNTER = grown
    return _COUNTER[:n]


def open_output(path, *, overwrite: bool = True, follow_symlinks: bool = True):
    """An unbuffered binary file for writing a log at ``path``.

    ``overwrite=False``: the file must not exist (``O_CREAT | O_EXCL``, which also refuses a
    symbolic link, even a dangling one). ``follow_symlinks=False``: a symbolic link at
    ``path`` is refused (``O_NOFOLLOW``), and an existing file is replaced only when it is a
    regular file (checked on the opened descriptor, before truncating it; opened without
    blocking, so a FIFO is refused rather than waited on). Raises OSError.
    """
    if overwrite and follow_symlinks:
        return open(path, "wb", buffering=0)
    flags = os.O_WRONLY | os.O_CREAT | getattr(os, "O_CLOEXEC", 0)
    if not overwrite:
        flags |= os.O_EXCL
    if not follow_symlinks:
        flags |= getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    fd = os.open(path, flags, 0o666)
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise OSError(errno.EINVAL, "not a regular file")
        if not follow_symlinks and hasattr(os, "O_NONBLOCK"):
            os.set_blocking(fd, True)
        os.ftruncate(fd, 0)
    except BaseException:
        os.close(fd)
        raise
    return os.fdopen(fd, "wb", buffering=0)


def _record_bytes(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class McapFile:
    """Low-level MCAP writer: records straight to an unbuffered file, chunks built with numpy.

    Not thread-safe and not for direct use; :class:`Recorder` (and the salvage pass of
    :mod:`gearbox.io.log_salvage`) serialise calls. Schema and Channel records go to the data section
    as soon as they are registered, so a salvage pass knows every channel.
    """

    def __init__(self, path, *, compression: str, chunk_size: int, library: str,
                 overwrite: bool = True, follow_symlinks: bool = True):
        if compression == "zstd" and ZSTD is None:
            compression = "none"  # documented fallback: zstandard is an optional dependency
        if compression == "lz4" and LZ4 is None:
            compression = "none"
        self.compression = compression
        # Level -3 (zstd's fast mode): float signals barely compress; on a transient log of
        # configuration 1 it takes 0.55 x the time of level 1 for an 11 % larger file, and
        # level 3 takes 1.4 x (benchmarks/bench_logging.py).
        self.ZSTD = ZSTD.ZstdCompressor(level=-3) if compression == "zstd" else None
        self.chunk_size = int(chunk_size)
        self._file = open_output(path, overwrite=overwrite, follow_symlinks=follow_symlinks)
        self.offset = 0
        self.data_crc = 0          # CRC-32 of every byte written so far (the data section's)
        self._schemas: list = []
        self._channels: dict[int, object] = {}
        self._chunk_indexes: list = []
        self._attachment_indexes: list = []
        self._metadata_indexes: list = []
        self.message_counts: dict[int, int] = {}
        self.message_count = 0
        self.start_time = None
        self.end_time = 0
        self._reset_chunk()
        self._write(MAGIC + _record_bytes(_rec.Header(profile="", library=library)))

    # -- raw output -------------------------------------------------------------------------
    def _write(self, data) -> None:
        view = memoryview(data).cast("B")
        self.offset += view.nbytes
        self.data_crc = zlib.crc32(view, self.data_crc)
        while view.nbytes:
            n = self._file.write(view)
            view = view[n:]

    def _write_parts(self, parts: list) -> None:
        """Write buffers in order with one system call where the OS has ``writev``."""
        if not hasattr(os, "writev"):
            self._write(b"".join(parts))
            return
        total, crc = 0, self.data_crc
        for p in parts:
            total += memoryview(p).nbytes
            crc = zlib.crc32(p, crc)
        n = os.writev(self._file.fileno(), parts)
        if n == total:
            self.offset += total
            self.data_crc = crc
            return
        self.offset += n   # a partial write (signal, full disk): write the rest in order
        for part in parts:
            view = memoryview(part).cast("B")
            if n >= view.nbytes:
                self.data_crc = zlib.crc32(view, self.data_crc)
                n -= view.nbytes
                continue
            self.data_crc = zlib.crc32(view[:n], self.data_crc)
            self._write(view[n:])
            n = 0

    def fsync(self) -> None:
        os.fsync(self._file.fileno())

    # -- data section records ---------------------------------------------------------------
    def register_schema(self, name: str, encoding: str, data: bytes, schema_id=None) -> int:
        schema_id = len(self._schemas) + 1 if schema_id is None else schema_id
        schema = _rec.Schema(id=schema_id, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._write(_record_bytes(schema))
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str], channel_id=None) -> int:
        channel_id = len(self._channels) + 1 if channel_id is None else channel_id
        channel = _rec.Channel(id=channel_id, topic=topic, schema_id=schema_id,
                               message_encoding=message_encoding, metadata=metadata)
        self._channels[channel.id] = channel
        self.message_counts[channel.id] = 0
        self._write(_record_bytes(channel))
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self.finalize_chunk()
        record = _record_bytes(_rec.Metadata(name=name, metadata=data))
        self._metadata_indexes.append(_rec.MetadataIndex(offset=self.offset, length=len(record),
                                                         name=name))
        self._write(record)

    def add_attachment(self, name: str, media_type: str, data: bytes, create_time: int) -> None:
        self.finalize_chunk()
        record = _record_bytes(_rec.Attachment(create_time=create_time, log_time=0, name=name,
                                               media_type=media_type, data=data))
        self._attachment_indexes.append(_rec.AttachmentIndex(
            offset=self.offset, length=len(record), create_time=create_time, log_time=0,
            data_size=len(data), name=name, media_type=media_type))
        self._write(record)

    # -- chunks -----------------------------------------------------------------------------
    def _reset_chunk(self) -> None:
        # The open chunk's uncompressed records are built in place in one buffer kept for the
        # whole file: a fresh megabyte per chunk (joined parts) costs more in page faults than
        # the copy itself.
        if not hasattr(self, "_buffer"):
            self._buffer = np.empty(2 * self.chunk_size + 4096, np.uint8)
        self._chunk_bytes = 0
        self._index_parts: dict[int, list] = {}  # channel -> [(times, offsets), ...]
        self._chunk_start = MAX_TIME_NS
        self._chunk_end = 0

    def _note_messages(self, channel_id: int, times: np.ndarray, offsets: np.ndarray) -> None:
        n = len(times)
        self._index_parts.setdefault(channel_id, []).append((times, offsets))
        self.message_counts[channel_id] += n
        self.message_count += n
        t0, t1 = int(times.min()), int(times.max())
        self._chunk_start = min(self._chunk_start, t0)
        self._chunk_end = max(self._chunk_end, t1)
        self.start_time = t0 if self.start_time is None else min(self.start_time, t0)
        self.end_time = max(self.end_time, t1)

    def _take(self, nbytes: int) -> np.ndarray:
        """The next ``nbytes`` of the open chunk's buffer (grown when needed)."""
        start, stop = self._chunk_bytes, self._chunk_bytes + nbytes
        if stop > len(self._buffer):
            grown = np.empty(max(2 * len(self._buffer), stop), np.uint8)
            grown[:start] = self._buffer[:start]
            self._buffer = grown
        self._chunk_bytes = stop
        return self._buffer[start:stop]

    def add_float_messages(self, channel_id: int, sequence0: int, times: np.ndarray,
                           values: np.ndarray) -> None:
        """Append ``len(times)`` fixed-size CDR float64 messages to the open chunk."""
        n, width = values.shape
        dtype = _message_dtype(width)
        # counters 0..n-1 from one cached array (an arange per call and topic costs more than
        # the copy of the values on blocks of a few hundred messages)
        counter = _counter(n)
        offsets = counter * dtype.itemsize
        offsets += self._chunk_bytes
        records = self._take(n * dtype.itemsize).view(dtype)
        records["opcode"] = _MESSAGE_OPCODE
        records["length"] = dtype.itemsize - 9
        records["channel"] = channel_id
        first = sequence0 & 0xFFFFFFFF
        if first + n <= 0x100000000:     # no wrap of the 32-bit sequence inside the block
            records["sequence"] = counter + first
        else:
            records["sequence"] = (counter + first) & 0xFFFFFFFF
        records["log_time"] = times
        records["publish_time"] = times
        records["cdr"] = 0x100  # bytes 00 01 00 00
        records["values"] = values
        self._note_messages(channel_id, np.asarray(times, dtype=np.uint64), offsets)

    def add_message(self, channel_id: int, sequence: int, time_ns: int, data: bytes) -> None:
        """Append one message of any payload to the open chunk."""
        record = struct.pack("<BQHIQQ", Opcode.MESSAGE, MESSAGE_PREFIX - 9 + len(data),
                             channel_id, sequence & 0xFFFFFFFF, time_ns, time_ns) + data
        self._note_messages(channel_id, np.array([time_ns], np.uint64),
                            np.array([self._chunk_bytes], np.uint64))
        self._take(len(record))[:] = np.frombuffer(record, np.uint8)

    @property
    def chunk_full(self) -> bool:
        return self._chunk_bytes >= self.chunk_size

    def finalize_chunk(self) -> None:
        """Write the open chunk and its message indexes in one write; no-op when empty."""
        if not self._chunk_bytes:
            return
        data = memoryview(self._buffer[:self._chunk_bytes])
        if self.compression == "zstd":
            packed, name = self.ZSTD.compress(data), "zstd"
        elif self.compression == "lz4":
            packed, name = LZ4.compress(data), "lz4"
        else:
            packed, name = data, ""      # written before the buffer is reused
        # The Chunk record is packed here rather than by mcap.records: its serialiser copies
        # the compressed payload twice more; the payload is copied once, into the final write.
        name_bytes = name.encode()
        head = struct.pack(f"<BQQQQII{len(name_bytes)}sQ", Opcode.CHUNK,
                           8 + 8 + 8 + 4 + 4 + len(name_bytes) + 8 + len(packed),
                           self._chunk_start, self._chunk_end, len(data), zlib.crc32(data),
                           len(name_bytes), name_bytes, len(packed))
        self._write_chunk([head, packed], self._chunk_start, self._chunk_end, name,
                          len(packed), len(data), self._index_parts)
        self._reset_chunk()

    def _write_chunk(self, chunk: list, start: int, end: int, compression: str,
                     compressed_size: int, uncompressed_size: int, index_parts: dict) -> None:
        """Write a Chunk record (``chunk``: its bytes, in parts), then one Message Index record
        per channel, in one write."""
        chunk_offset = self.offset
        chunk_length = sum(len(part) for part in chunk)
        index_offsets, index_records, position = {}, [], chunk_offset + chunk_length
        for channel_id, parts in index_parts.items():
            pairs = np.empty((sum(len(t) for t, _ in parts), 2), "<u8")
            pairs[:, 0] = np.concatenate([t for t, _ in parts])
            pairs[:, 1] = np.concatenate([o for _, o in parts])
            head = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + pairs.nbytes, channel_id,
                               pairs.nbytes)
            index_offsets[channel_id] = position
            position += len(head) + pairs.nbytes
            index_records += (head, pairs)
        self._chunk_indexes.append(_rec.ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
            chunk_length=chunk_length, message_index_offsets=index_offsets,
            message_index_length=position - chunk_offset - chunk_length, compression=compression,
            compressed_size=compressed_size, uncompressed_size=uncompressed_size))
        self._write_parts([*chunk, *index_records])

    def add_raw_chunk(self, record: bytes, chunk, index: dict) -> None:
        """Copy a complete Chunk record verbatim (salvage); ``index`` maps channel id to
        ``(log_times, offsets)`` of its messages inside the uncompressed chunk."""
        self.finalize_chunk()
        for channel_id, (times, _) in index.items():
            self.message_counts[channel_id] = self.message_counts.get(channel_id, 0) + len(times)
            self.message_count += len(times)
            if len(times):
                t0, t1 = int(times.min()), int(times.max())
                self.start_time = t0 if self.start_time is None else min(self.start_time, t0)
                self.end_time = max(self.end_time, t1)
        self._write_chunk([record], chunk.message_start_time, chunk.message_end_time,
                          chunk.compression, len(chunk.data), chunk.uncompressed_size,
                          {cid: [pair] for cid, pair in index.items()})

    # -- end of file ------------------------------------------------------------------------
    def finish(self) -> None:
        """Close the data section, write the indexed summary and the footer, close the file."""
        self.finalize_chunk()
        # the data section's CRC covers every byte before the DataEnd record, magic included
        self._write(_record_bytes(_rec.DataEnd(data_section_crc=self.data_crc)))
        summary_start = self.offset
        groups = [(Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, list(self._channels.values())),
                  (Opcode.STATISTICS, [_rec.Statistics(
                      message_count=self.message_count, schema_count=len(self._schemas),
                      channel_count=len(self._channels),
                      attachment_count=len(self._attachment_indexes),
                      metadata_count=len(self._metadata_indexes),
                      chunk_count=len(self._chunk_indexes),
                      message_start_time=self.start_time or 0, message_end_time=self.end_time,
                      channel_message_counts=dict(self.message_counts))]),
                  (Opcode.CHUNK_INDEX, self._chunk_indexes),
                  (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
                  (Opcode.METADATA_INDEX, self._metadata_indexes)]
        summary, offsets, position = [], [], summary_start
        for opcode, group in groups:
            data = b"".join(_record_bytes(r) for r in group)
            if data:
                offsets.append(_rec.SummaryOffset(group_opcode=opcode, group_start=position,
                                                  group_length=len(data)))
                summary.append(data)
                position += len(data)
        summary_offset_start = position
        summary.extend(_record_bytes(o) for o in offsets)
        summary_data = b"".join(summary)
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary_data))
        self._write(summary_data + footer_head + struct.pack("<I", crc) + MAGIC)
        self._file.close()

    def abandon(self) -> None:
        """Close the file without a summary (it stays salvageable)."""
        self._file.close()
