"""Summarise any gearbox log, finished or not, and salvage the complete chunks of a killed run.

:func:`log_info` (``gearbox log info``) works on finished logs through their summary and on
unfinished ones by scanning the data section record by record; :func:`recover` (``gearbox log
recover``) streams an interrupted log, checks every chunk's CRC, and rewrites the complete
chunks into a finished, indexed file with ``status="recovered"``. The record-level reading
is :mod:`gearbox.io.log_reader`'s; the writing is :mod:`gearbox.io.mcap_records`'s.
"""
from __future__ import annotations

import json
import os
import struct

import numpy as np
from mcap.opcode import Opcode

from ..core.errors import LogError
from .log_scan import (check_gearbox, decompress_chunk, float_width, open_log, read_footer,
                       scan_data_section, walk_chunk)
from .log_verify import verify_log
from .mcap_records import McapFile
from .recorder import (FIELDS_KEY, RUN_END_METADATA, RUN_METADATA, TOPIC_SPEED_MAP_ORDER_TRACKS,
                       TOPIC_SPEED_MAP_POINTS)

__all__ = ["log_info", "format_info", "recover"]


def _scan_contents(f, path, on_chunk=None) -> dict:
    """Everything a data-section scan finds; ``on_chunk(found, body, chunk, index)`` is called
    for each complete chunk that passes its CRC check, with the findings up to that chunk."""
    found = {"library": "?", "schemas": {}, "channels": {}, "metadata": {}, "attachments": {},
             "counts": {}, "spans": {}, "chunks": 0, "valid_bytes": 8, "stopped_because": "",
             "repairs": []}
    for kind, offset, record, body in scan_data_section(f, path):
        if kind == "end":
            found["valid_bytes"], found["stopped_because"] = offset, record
            break
        if kind == "bad_attachment":
            found["repairs"].append(f"attachment record at byte {offset} {record}: dropped")
            found["valid_bytes"] = offset + 9 + len(body)
            continue
        if kind == "header":
            found["library"] = record.library
        elif kind in ("schema", "channel"):
            found[kind + "s"][record.id] = record
        elif kind == "metadata":
            found["metadata"][record.name] = dict(record.metadata)
        elif kind == "attachment":
            found["attachments"][record.name] = record
        elif kind == "chunk":
            try:
                data = decompress_chunk(record, path, offset)
            except LogError as exc:
                found["valid_bytes"], found["stopped_because"] = offset, str(exc)
                break
            widths = {cid: w for cid, c in found["channels"].items()
                      if (w := float_width(c)) is not None}
            try:
                index = walk_chunk(data, widths, path)
            except LogError as exc:
                found["valid_bytes"], found["stopped_because"] = offset, \
                    f"chunk at byte {offset}: {str(exc).removeprefix(f'{path}: ')}"
                break
            unknown = sorted(set(index) - set(found["channels"]))
            if unknown:
                found["valid_bytes"], found["stopped_because"] = offset, (
                    f"chunk at byte {offset} holds messages of channel {unknown[0]}, which no "
                    "Channel record before it registers (corrupt log)")
                break
            for cid, (times, _) in index.items():
                found["counts"][cid] = found["counts"].get(cid, 0) + len(times)
                t0, t1 = found["spans"].get(cid, (times.min(), times.max()))
                found["spans"][cid] = (min(t0, times.min()), max(t1, times.max()))
            found["chunks"] += 1
            if on_chunk is not None:
                on_chunk(found, body, record, index)
        found["valid_bytes"] = offset + 9 + len(body)
    return found


def log_info(path) -> dict:
    """Summarise a log, finished or not.

    Returns
    -------
    dict
        ``path``, ``size_bytes``, ``complete`` (has footer), ``indexed`` (has a summary),
        ``library``, ``gearbox`` (has run metadata), ``status`` (run-end status or None),
        ``metadata`` (dict of dicts), ``attachments`` ({name: {media_type, size_bytes}}),
        ``chunks``, ``topics`` ({topic: {messages, fields, schema, encoding, start_ns,
        end_ns}}), ``order_tracks`` (a speed map's tracked orders and the largest track of
        each output, :func:`_order_tracks`; None for other logs and older maps) and, for an
        unfinished file, ``salvageable_bytes`` and ``stopped_because``.
    """
    f, size = open_log(path)
    with f:
        footer = read_footer(f, size)
        info = {"path": os.fspath(path), "size_bytes": size, "complete": footer is not None,
                "indexed": bool(footer is not None and footer.summary_start), "verified": False,
                "problems": []}
        walk = None
        if info["indexed"]:
            try:
                summary, walk = verify_log(f, size, path)
            except LogError as exc:
                info["problems"].append(str(exc))
        if walk is not None:
            info["verified"] = True
            if not walk["data_end"].data_section_crc:
                info["problems"].append("no data-section CRC was written (logs of format "
                                        "gearbox-mcap/1); every other check passed")
            metadata = {r.name: dict(r.metadata) for _, _, r in walk["metadata"]}
            attachments = {r.name: {"media_type": r.media_type, "size_bytes": len(r.data)}
                           for _, _, r in walk["attachments"]}
            counts, spans = walk["counts"], {}
            for cid, (times, _) in walk["parts"].items():
                if times:
                    spans[cid] = (min(int(t.min()) for t in times if len(t)),
                                  max(int(t.max()) for t in times if len(t)))
            channels, schemas = walk["channels"], walk["schemas"]
            library = walk["header"].library if walk["header"] is not None else "?"
            info.update(library=library, chunks=len(walk["chunks"]))
        else:
            found = _scan_contents(f, path)
            metadata, counts, spans = found["metadata"], found["counts"], found["spans"]
            channels, schemas = found["channels"], found["schemas"]
            attachments = {n: {"media_type": a.media_type, "size_bytes": len(a.data)}
                           for n, a in found["attachments"].items()}
            info["problems"] += found["repairs"]
            info.update(library=found["library"], chunks=found["chunks"],
                        salvageable_bytes=found["valid_bytes"],
                        stopped_because=found["stopped_because"])
    topics = {}
    for cid, channel in sorted(channels.items()):
        schema = schemas.get(channel.schema_id)
        try:
            fields = json.loads(channel.metadata[FIELDS_KEY]) if FIELDS_KEY in \
                channel.metadata else None
        except ValueError:
            fields = None
        span = spans.get(cid)
        topics[channel.topic] = {"messages": int(counts.get(cid, 0)), "fields": fields,
                                 "schema": schema.name if schema else "",
                                 "encoding": channel.message_encoding,
                                 "start_ns": None if span is None else int(span[0]),
                                 "end_ns": None if span is None else int(span[1])}
    end = metadata.get(RUN_END_METADATA)
    info.update(gearbox=str(metadata.get(RUN_METADATA, {}).get("format", "")).startswith(
        "gearbox-mcap/"), status=None if end is None else end.get("status"), metadata=metadata,
        attachments=attachments, topics=topics)
    values = {}
    if walk is not None:                 # verified: the data are at hand
        for cid, (_, parts) in walk["parts"].items():
            topic = channels[cid].topic if cid in channels else None
            if topic in (TOPIC_SPEED_MAP_POINTS, TOPIC_SPEED_MAP_ORDER_TRACKS) and parts:
                values[topic] = np.concatenate(parts)
    info["order_tracks"] = _order_tracks(metadata.get(RUN_METADATA, {}), topics, values)
    return info


def _order_tracks(run: dict, topics: dict, values: dict):
    """What a speed-map log's order tracks are (None for other logs and for logs without
    tracks): ``topic``, ``messages``, ``outputs``, ``units``, ``period_revs``, ``orders``
    ([{label, base_order, per_reference_rev}]) and, for a verified log, ``largest``
    ({output: {order, rms, speed_hz}}: the largest order track of each output over the
    speeds not flagged parametrically unstable)."""
    if run.get("kind") != "speed_map" or TOPIC_SPEED_MAP_ORDER_TRACKS not in topics:
        return None
    try:
        solver = json.loads(run.get("solver_settings", "{}"))
        tracked = [(str(lab), int(k)) for lab, k in solver["tracked_orders"]]
        outputs = [str(d) for d in solver["dofs"]]
        units = {str(k): str(v) for k, v in dict(solver.get("units", {})).items()}
        period = int(solver.get("period_revs", 1))
    except (ValueError, TypeError, KeyError, AttributeError, RecursionError):
        return {"topic": TOPIC_SPEED_MAP_ORDER_TRACKS, "problem": "the solver settings do not "
                "name the tracked orders (tracked_orders, dofs)"}
    out = {"topic": TOPIC_SPEED_MAP_ORDER_TRACKS,
           "messages": topics[TOPIC_SPEED_MAP_ORDER_TRACKS]["messages"], "outputs": outputs,
           "units": units, "period_revs": period,
           "orders": [{"label": lab, "base_order": k, "per_reference_rev": k / max(period, 1)}
                      for lab, k in tracked]}
    tracks, points = values.get(TOPIC_SPEED_MAP_ORDER_TRACKS), values.get(TOPIC_SPEED_MAP_POINTS)
    if tracks is None or not tracked or tracks.shape[1] != 2 + len(outputs) * len(tracked):
        return out
    speeds = tracks[:, 1]
    ok = np.ones(len(tracks), dtype=bool)
    fields = topics.get(TOPIC_SPEED_MAP_POINTS, {}).get("fields") or []
    if points is not None and "stable" in fields and len(points) == len(tracks):
        ok = points[:, fields.index("stable")] != 0.0
    cube = tracks[:, 2:].reshape(len(tracks), len(outputs), len(tracked))
    largest = {}
    for i, name in enumerate(outputs):
        block = np.where(ok[:, None] & np.isfinite(cube[:, i]), cube[:, i], -np.inf)
        if block.size and np.max(block) > -np.inf:
            j, k = np.unravel_index(int(np.argmax(block)), block.shape)
            largest[name] = {"order": tracked[k][0], "rms": float(block[j, k]),
                             "speed_hz": float(speeds[j])}
    out["largest"] = largest
    return out


def format_info(info: dict) -> str:
    """Human-readable text of a :func:`log_info` summary (for ``gearbox log info``)."""
    state = ("finished, indexed" if info["complete"] and info["indexed"] else
             "finished, not indexed" if info["complete"] else "UNFINISHED (no footer)")
    lines = [f"{info['path']}  ({info['size_bytes']:,} bytes, {state})",
             f"  written by: {info['library']}",
             f"  status: {info['status'] or 'none (no run_end record: the run did not finish)'}"]
    if not info["gearbox"]:
        lines.append("  not a gearbox log (no 'run' metadata record)")
    for name, record in info["metadata"].items():
        lines.append(f"  metadata {name!r}:")
        lines.extend(f"    {k} = {v}" for k, v in record.items())
    for name, a in info["attachments"].items():
        lines.append(f"  attachment {name!r}: {a['media_type']}, {a['size_bytes']:,} bytes")
    lines.append(f"  {info['chunks']} chunk(s); topics:")
    for topic, t in info["topics"].items():
        span = "" if t["start_ns"] is None else \
            f", t = {t['start_ns'] * 1e-9:.9g} .. {t['end_ns'] * 1e-9:.9g} s"
        width = "" if t["fields"] is None else f", {len(t['fields'])} fields"
        lines.append(f"    {topic}: {t['messages']:,} messages{width}{span} [{t['schema']}]")
    tracks = info.get("order_tracks")
    if tracks is not None:
        lines.extend(_format_order_tracks(tracks))
    if info["verified"]:
        lines.append("  verified: every CRC (chunks, attachments, data section, summary), record "
                     "length, message index and count checked")
    for problem in info["problems"]:
        lines.append(f"  PROBLEM: {problem}")
    if "salvageable_bytes" in info:
        lines.append(f"  salvageable: {info['salvageable_bytes']:,} bytes "
                     f"(scan stopped: {info['stopped_because']}); repair: `gearbox log recover "
                     f"{info['path']} FIXED.mcap` keeps every complete chunk that passes its CRC "
                     "check up to there")
    return "\n".join(lines)


def _format_order_tracks(t: dict) -> list:
    if "problem" in t:
        return [f"  order tracks ({t['topic']}): {t['problem']}"]
    lines = [f"  order tracks ({t['topic']}, {t['messages']:,} speeds): {len(t['outputs'])} "
             f"output(s) x {len(t['orders'])} orders, r.m.s. of each order [output unit]",
             "    orders per reference-gear revolution: " + ", ".join(
                 f"{o['label']} {o['per_reference_rev']:.6g}" for o in t["orders"])]
    for name, big in t.get("largest", {}).items():
        unit = t["units"].get(name, "")
        lines.append(f"    {name}: largest {big['order']} {big['rms']:.4g} {unit} at "
                     f"{big['speed_hz']:.5g} Hz ({60 * big['speed_hz']:.5g} rpm)")
    return lines


def recover(src, dst) -> dict:
    """Salvage an interrupted log: rewrite its complete chunks into a finished, indexed file.

    Streams the data section of ``src`` record by record, checks every chunk's CRC, stops at the
    first incomplete or corrupted record, and writes ``dst`` with the same schemas, channels,
    metadata and attachments (chunks copied byte for byte, message indexes rebuilt) plus a
    ``run_end`` record with ``status="recovered"``. ``dst`` appears only when complete.

    Returns
    -------
    dict
        ``chunks``, ``messages``, ``messages_per_topic``, ``end_time_ns`` (last message time,
        None if none), ``bytes_total``, ``bytes_salvaged``, ``stopped_because``,
        ``original_status`` (run-end status found in ``src``, usually None), ``repairs``
        (what was dropped, e.g. an attachment that fails its CRC check).
    """
    src, dst = os.fspath(src), os.fspath(dst)
    if os.path.abspath(src) == os.path.abspath(dst):
        raise LogError("recover needs a new destination file; it never overwrites the source")
    f, size = open_log(src)
    partial = dst + ".partial"
    with f:
        notes = []
        footer = read_footer(f, size)
        if footer is None:
            notes.append("the source has no valid footer (interrupted, or its end damaged); "
                         "the summary and index were rebuilt from the data section")
        elif footer.summary_start:
            try:                    # a finished log: say what its full verification found
                verify_log(f, size, src)
            except LogError as exc:
                notes.append("the source fails verification (" + str(exc).split(
                    " (corrupt log)")[0].removeprefix(f"{src}: ") + "); salvaged every "
                    "complete record up to the first chunk that fails its CRC check (metadata, "
                    "schemas and channels carry no CRC of their own: check them)")
        head = next(scan_data_section(f, src))
        library = head[2].library if head[0] == "header" else "?"
        out = McapFile(partial, compression="none", chunk_size=1 << 20,
                       library=f"{library} (recovered by gearbox)")
        done = {"schemas": set(), "channels": set(), "metadata": set(), "attachments": set()}

        def copy_records(found):
            """Write what the scan found so far and has not been written (before its chunk)."""
            if RUN_METADATA not in found["metadata"]:
                if library.startswith("gearbox/") and not found["stopped_because"].startswith(
                        "end of data section"):
                    raise LogError(f"{src}: nothing to salvage, the file ends "
                                   f"({found['stopped_because']}) before its run metadata")
                raise LogError(f"{src} is not a gearbox log: no {RUN_METADATA!r} metadata "
                               f"record precedes its data (written by {library!r})")
            for sid, s in found["schemas"].items():
                if sid not in done["schemas"]:
                    out.register_schema(s.name, s.encoding, s.data, schema_id=sid)
                    done["schemas"].add(sid)
            for cid, c in found["channels"].items():
                if cid not in done["channels"]:
                    out.register_channel(c.topic, c.message_encoding, c.schema_id,
                                         dict(c.metadata), channel_id=cid)
                    done["channels"].add(cid)
            for name, record in found["metadata"].items():
                if name not in done["metadata"] and name != RUN_END_METADATA:
                    if name == RUN_METADATA:
                        check_gearbox(record, src, library)
                    out.add_metadata(name, record)
                    done["metadata"].add(name)
            for name, a in found["attachments"].items():
                if name not in done["attachments"]:
                    out.add_attachment(name, a.media_type, a.data, a.create_time)
                    done["attachments"].add(name)

        def on_chunk(found, body, chunk, index):
            copy_records(found)
            out.add_raw_chunk(struct.pack("<BQ", Opcode.CHUNK, len(body)) + body, chunk, index)

        try:
            found = _scan_contents(f, src, on_chunk)
            found["repairs"][:0] = notes
            if "CRC FAILS" in found["stopped_because"]:
                found["repairs"].append("the data section's CRC fails: a schema, channel, "
                                        "metadata or header record was altered; check them")
            copy_records(found)
            original = found["metadata"].get(RUN_END_METADATA, {}).get("status")
            end_time = out.end_time if out.message_count else None
            out.add_metadata(RUN_END_METADATA, {
                "status": "recovered", "recovered_from": os.path.basename(src),
                "original_status": original or "", "message_count": str(out.message_count),
                "end_time_ns": "" if end_time is None else str(end_time),
                "stopped_because": found["stopped_because"],
                "repairs": "; ".join(found["repairs"])})
            counts = {found["channels"][cid].topic: n for cid, n in out.message_counts.items()}
            out.finish()
        except BaseException:
            out.abandon()
            os.unlink(partial)
            raise
    os.replace(partial, dst)
    return {"chunks": found["chunks"], "messages": sum(counts.values()),
            "messages_per_topic": counts, "end_time_ns": end_time, "bytes_total": size,
            "bytes_salvaged": found["valid_bytes"], "stopped_because": found["stopped_because"],
            "original_status": original, "repairs": found["repairs"]}
