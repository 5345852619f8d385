"""Read the MCAP logs written by :mod:`gearbox.io.recorder`.

:func:`read_log` returns a whole run column by column: the chunks are located through the
summary and message indexes, decompressed once each, and the fixed-size float64 payloads of a
topic are decoded with one ``np.frombuffer`` view per run of consecutive messages (6-20x faster
than ``mcap``'s ``iter_messages``). The record layer (opening, footer, summary, data-section
scan, chunk walk) is :mod:`gearbox.io.log_scan` and the check of a whole finished log
:mod:`gearbox.io.log_verify`, both shared with :mod:`gearbox.io.log_salvage`, which summarises a
log finished or not (``log_info``, ``format_info``) and salvages a killed run (``recover``).

Every problem a user can meet (not a regular file, not an MCAP file, a foreign MCAP, a
truncated run, any record that fails a check, a description that does not match its recorded
hash) raises :class:`LogError` with a message that names the record and its byte offset and
says what to do; no traceback from the ``mcap`` package leaks out. What :func:`read_log`
verifies is listed in its docstring and in docs/logging.md.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import LogError
from .log_scan import RECOVER_HINT, check_gearbox, open_log
from .log_verify import verify_log
from .recorder import DESCRIPTION_ATTACHMENT, FIELDS_KEY, RUN_END_METADATA, RUN_METADATA, sha256_hex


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


def read_log(path) -> RunLog:
    """Read a finished gearbox log completely, verifying everything the format allows.

    Checked (a failure raises :class:`LogError` naming the record and its byte offset): the
    summary CRC, every chunk's CRC and size, every attachment's CRC, the data-section CRC
    (format ``gearbox-mcap/2``; format /1 did not write it), every record length against the
    bytes that remain, the message indexes against their chunks (complete, times equal to the
    messages' and inside the chunk's range), the summary's chunk, attachment and metadata
    indexes and Statistics counts against the data section, the ``run_end`` record's message
    count, and the attached description against its recorded SHA-256.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    RunLog

    Raises
    ------
    LogError
        Not a regular file, not an MCAP file, a foreign MCAP, a truncated or unindexed file
        (salvage it with :func:`recover`), any failed check above.
    """
    f, size = open_log(path)
    with f:
        summary, walk = verify_log(f, size, path)
        metadata = {}
        for _, _, record in walk["metadata"]:
            if record.name in metadata:
                raise LogError(f"{path}: two metadata records named {record.name[:40]!r}")
            metadata[record.name] = dict(record.metadata)
        library = walk["header"].library if walk["header"] is not None else "?"
        check_gearbox(metadata.get(RUN_METADATA), path, library)
    run = metadata[RUN_METADATA]
    hint = RECOVER_HINT.format(path=path)
    if run["format"] != "gearbox-mcap/1":           # /1 wrote neither of these CRCs as required
        if not walk["data_end"].data_section_crc or not summary["summary_crc"]:
            raise LogError(f"{path}: a {run['format']} log without its data-section or summary "
                           f"CRC (corrupt log); {hint}")
        if walk["attachment_problems"]:
            offset, name = walk["attachment_problems"][0]
            raise LogError(f"{path}: Attachment record at byte {offset} ({name[:60]!r}) has no "
                           f"CRC (corrupt log); {hint}")
    attachments = {}
    for offset, _, record in walk["attachments"]:
        if record.name in attachments:
            raise LogError(f"{path}: two attachments named {record.name[:60]!r} (byte {offset})")
        attachments[record.name] = (record.media_type, bytes(record.data))
    end = metadata.get(RUN_END_METADATA)
    total = sum(walk["counts"].values())
    if end is not None and "message_count" in end and end["message_count"] != str(total):
        raise LogError(f"{path}: the run_end record says {end['message_count'][:20]!r} messages, "
                       f"the log holds {total} (corrupt log)")
    description = None
    if "description_sha256" in run or DESCRIPTION_ATTACHMENT in attachments:
        if DESCRIPTION_ATTACHMENT not in attachments or "description_sha256" not in run:
            raise LogError(f"{path}: the description attachment and its recorded hash "
                           "must come together; one of them is missing")
        text = attachments[DESCRIPTION_ATTACHMENT][1]
        if sha256_hex(text) != run["description_sha256"]:
            raise LogError(f"{path}: the attached {DESCRIPTION_ATTACHMENT} does not match "
                           f"the SHA-256 recorded for the run ({run['description_sha256'][:64]}); "
                           "the log was altered after it was written")
        try:
            description = text.decode("utf-8")
        except UnicodeDecodeError:
            raise LogError(f"{path}: the attached {DESCRIPTION_ATTACHMENT} is not UTF-8 "
                           "text") from None
    channels = walk["channels"]
    topics = {}
    for cid, (times, values) in walk["parts"].items():
        names = tuple(json.loads(channels[cid].metadata[FIELDS_KEY]))
        t = np.concatenate(times).astype(np.int64) if times else np.empty(0, np.int64)
        v = np.concatenate(values) if values else np.empty((0, len(names)))
        t.flags.writeable = v.flags.writeable = False
        if channels[cid].topic in topics:
            raise LogError(f"{path}: two channels of topic {channels[cid].topic[:60]!r}")
        topics[channels[cid].topic] = TopicData(t, v, names)
    return RunLog(path=os.fspath(path), metadata=metadata, attachments=attachments,
                  description=description, topics=topics, events=tuple(walk["events"]),
                  status=None if end is None else end.get("status"))
