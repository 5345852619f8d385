"""Corrupted and crafted run logs, shared by tests/test_log_verification.py (a few hundred,
fast) and benchmarks/fuzz_logs.py (over a thousand, each command in a child with a timeout).

Corrupted logs start from good logs written here and change bytes: a bit flip in every kind
of record (each field group of chunks and message indexes apart, the high byte of record
lengths), zeroed ranges, truncations, a zero-filled 8 GiB sparse tail. Crafted logs are
well-formed (every CRC right) but say what a hostile or broken writer could: description
``file`` paths such as /etc/passwd or /dev/zero, logged settings out of range or of the wrong
type, bad stepper-state JSON, topics shorter than the run_end record says.
"""
from __future__ import annotations

import json
import math
import os
import struct

import numpy as np

from gearbox.io.description_file import embedded_text, parse_text
from gearbox.io.log_reader import read_log
from gearbox.io.recorder import Recorder
from gearbox.io.runlog import STATE_ATTACHMENT, log_speed_map, log_steady_state, simulate
from gearbox.model.settings import ModelSettings, build
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.speed_map import speed_map_of_system

TEXT = embedded_text("config1")
SETTINGS = ModelSettings(case="I")
MAGIC = b"\x89MCAP0\r\n"
#: written into the environment of every command of a crafted case; must never be printed
SECRET = "gearbox-fuzz-secret-7f3a9c"
_RESERVED = ("format", "gearbox_version", "kind", "description_sha256", "fmu_sha256",
             "fmu_name", "started_utc", "compression", "numeric_platform")


def write_bases(folder) -> dict:
    """Good logs of every kind: ``{name: path}``; the transient ones in several chunks."""
    os.makedirs(folder, exist_ok=True)
    paths = {k: os.path.join(folder, f"base_{k}.mcap") for k in
             ("transient", "transient_none", "steady_state", "speed_map")}
    simulate(paths["transient"], TEXT, speed_hz=30.0, duration_s=0.003, step_s=1e-4,
             model_settings=SETTINGS, description_label="embedded:config1", chunk_size=4096,
             buffer_rows=8)
    simulate(paths["transient_none"], TEXT, speed_hz=30.0, duration_s=0.002, step_s=1e-4,
             model_settings=SETTINGS, compression="none", chunk_size=2048, buffer_rows=4)
    system = build(parse_text(TEXT), SETTINGS)
    H = hb.HarmonicSet.paper(1, 1, 27 * 34, [34, 27])
    log_steady_state(paths["steady_state"], hb.solve(system, 33.0, H), description_text=TEXT,
                     model_settings=SETTINGS)
    # with the description: the map tracks the mesh and shaft orders (/speed_map/order_tracks)
    log_speed_map(paths["speed_map"], speed_map_of_system(system, [28.0, 45.0], H, ["pinion.y"],
                                                          tx=parse_text(TEXT)),
                  description_text=TEXT, model_settings=SETTINGS)
    return paths


# -- record map of a file ---------------------------------------------------------------------
_NAMES = {0x01: "Header", 0x02: "Footer", 0x03: "Schema", 0x04: "Channel", 0x05: "Message",
          0x06: "Chunk", 0x07: "MessageIndex", 0x08: "ChunkIndex", 0x09: "Attachment",
          0x0A: "AttachmentIndex", 0x0B: "Statistics", 0x0C: "Metadata", 0x0D: "MetadataIndex",
          0x0E: "SummaryOffset", 0x0F: "DataEnd"}


def regions(data: bytes) -> list:
    """``(label, start, stop)`` byte ranges of a finished log: every record (length field apart),
    chunk fields and payload apart, message-index fields and entries apart, both magics."""
    out = [("Magic (start)", 0, 8)]
    footer = len(data) - 8 - 29
    (summary_start,) = struct.unpack_from("<Q", data, footer + 9)
    p, where = 8, "data"
    while p < footer:
        if p == summary_start:
            where = "summary"
        opcode, length = struct.unpack_from("<BQ", data, p)
        name = _NAMES.get(opcode, f"0x{opcode:02x}")
        label = f"{name} ({where})" if name in ("Schema", "Channel") else name
        out.append((f"{label} length", p + 1, p + 9))
        body = p + 9
        if opcode == 0x06:
            n = struct.unpack_from("<I", data, body + 28)[0]
            out.append(("Chunk fields", body, body + 40 + n))
            out.append(("Chunk payload", body + 40 + n, body + length))
        elif opcode == 0x07:
            out.append(("MessageIndex fields", body, body + 6))
            if length > 6:
                out.append(("MessageIndex entries", body + 6, body + length))
        elif length:
            out.append((label, body, body + length))
        p = body + length
    out.append(("Footer", footer, footer + 29))
    out.append(("Magic (end)", len(data) - 8, len(data)))
    return out


def corruptions(data: bytes, rng, flips_per_region: int = 3, zeroed: int = 10,
                truncations: int = 10):
    """``(label, bytes)`` corrupted versions of a finished log's bytes."""
    out = []
    for label, a, b in regions(data):
        if b <= a:
            continue
        for _ in range(flips_per_region):
            i = int(rng.integers(a, b))
            bad = bytearray(data)
            bad[i] ^= 1 << int(rng.integers(8))
            out.append((f"bit flip: {label}", bytes(bad)))
        if label.endswith(" length"):              # the high byte of a record length
            bad = bytearray(data)
            bad[b - 1] ^= 0x10
            out.append((f"high length byte: {label}", bytes(bad)))
    for _ in range(zeroed):
        i = int(rng.integers(0, len(data) - 1))
        bad = data[:i] + bytes(min(64, len(data) - i)) + data[i + 64:]
        if bad != data:                             # (zeros over zeros change nothing)
            out.append(("zeroed 64 bytes", bad))
    for _ in range(truncations):
        out.append(("truncated", data[:int(rng.integers(0, len(data)))]))
    return out


def zero_tail(path_in, path_out, keep: float = 1.0, size: int = 8 << 30) -> None:
    """A copy of a log (its first ``keep`` fraction) followed by zeros up to ``size`` bytes,
    sparse on disk."""
    data = open(path_in, "rb").read()
    with open(path_out, "wb") as f:
        f.write(data[:int(len(data) * keep)])
        f.truncate(size)


# -- crafted logs -------------------------------------------------------------------------------
def rewrite(src, dst, *, run=None, description=None, attachments=None, topics=None,
            end=None, drop_attachments=()):
    """Write ``dst`` as a well-formed gearbox log with the contents of ``src``, changed: ``run``
    updates the run metadata, ``topics`` maps topic -> (times, values) or a function of the
    TopicData, ``end`` updates the run_end record. Every CRC and hash is right."""
    log = read_log(src)
    meta = {k: v for k, v in log.run.items() if k not in _RESERVED}
    meta.update(run or {})
    files = {k: v for k, v in log.attachments.items()
             if k != "description.toml" and k not in drop_attachments}
    files.update(attachments or {})
    text = log.description if description is None else description
    with Recorder(dst, kind=log.run["kind"], metadata=meta, description_toml=text,
                  attachments=files) as rec:
        for topic, data in log.topics.items():
            change = (topics or {}).get(topic)
            times, values = data.times_ns, data.values
            if callable(change):
                times, values = change(data)
            elif change is not None:
                times, values = change
            rec.add_channel(topic, list(data.field_names)).write_many(
                np.asarray(times, np.int64), np.asarray(values, float))
        for e in log.events:
            rec.log(e.time_ns, e.message, level=e.level, name=e.name)
        record = {k: v for k, v in log.metadata.get("run_end", {}).items()
                  if k not in ("status", "message_count", "wall_time_s", "end_time_ns")}
        record.update(end or {})
        rec.finish(log.status or "ok", record)


def _column(name, value, rows=slice(1, None)):
    def change(data):
        v = np.array(data.values)
        v[rows, data.field_names.index(name)] = value
        return data.times_ns, v
    return change


def _settings(run_key, update):
    def change(log):
        d = json.loads(log.run[run_key])
        if callable(update):
            return {run_key: update(d)}
        d.update(update)
        return {run_key: json.dumps(d)}
    return change


def crafted(bases: dict, folder) -> list:
    """``(label, path)`` of crafted logs (each must be refused by replay with a clear message
    that quotes no file contents)."""
    os.makedirs(folder, exist_ok=True)
    tr, ss, sm = bases["transient"], bases["steady_state"], bases["speed_map"]
    table = '\n[meshes.excitation]\nmodel = "table"\nfile = "{}"\nmax_mesh_order = 3\n'
    cases = []
    for name in ("/etc/passwd", "/proc/self/environ", "/dev/zero", "../../../../etc/passwd",
                 "ste.csv", "sub/../../x.csv", "C:\\\\x.csv"):
        for base, kind in ((tr, "transient"), (ss, "steady_state")):
            cases.append((f"description file = {name!r} ({kind})", base,
                          {"description": TEXT + table.format(name)}))

    def solver(update):
        return lambda log: _settings("solver_settings", update)(log)
    tr_cases = [
        ("ste_mode 7", {"topics": {"/gear/inputs": _column("ste_mode", 7.0)}}),
        ("ste_mode NaN", {"topics": {"/gear/inputs": _column("ste_mode", math.nan)}}),
        ("speed 1e300", {"topics": {"/gear/inputs": _column("speed_hz", 1e300)}}),
        ("speed NaN", {"topics": {"/gear/inputs": _column("speed_hz", math.nan)}}),
        ("speed -inf", {"topics": {"/gear/inputs": _column("speed_hz", -math.inf)}}),
        ("speed 9e4 (work mismatch)", {"topics": {"/gear/inputs": _column("speed_hz", 9e4)}}),
        ("end speed 1e300", {"topics": {"/gear/inputs": _column("speed_hz_end", 1e300)}}),
        ("torque inf", {"topics": {"/gear/inputs": _column("pinion.torque", math.inf)}}),
        ("time NaN", {"topics": {"/gear/inputs": _column("t", math.nan)}}),
        ("time 1e300", {"topics": {"/gear/inputs": _column("t", 1e300, slice(-1, None))}}),
        ("outputs shortened", {"topics": {"/gear/outputs": lambda d: (d.times_ns[:-3],
                                                                      d.values[:-3])}}),
        ("state shortened", {"topics": {"/gear/state": lambda d: (d.times_ns[:-1],
                                                                  d.values[:-1])}}),
        ("every topic shortened", {"topics": {t: (lambda d: (d.times_ns[:-2], d.values[:-2]))
                                              for t in ("/gear/inputs", "/gear/outputs",
                                                        "/gear/state", "/solver/stats")}}),
        ("points 1e9 in run_end", {"end": {"points": "1000000000"}}),
        ("points not a number", {"end": {"points": "many"}}),
        ("stepper state not JSON", {"attachments": {STATE_ATTACHMENT: (
            "application/octet-stream", b"GEARBOX-STEPPER\x00\x05\x00\x00\x00{{{{{")}}),
        ("stepper state JSON list", {"state_json": []}),
        ("stepper state JSON wrong types", {"state_json": {"n_dof": "x", "n_torque": None}}),
        ("stepper state truncated", {"state_cut": 40}),
        ("stepper state missing", {"drop_attachments": (STATE_ATTACHMENT,)}),
        ("stepper state of another point", {"state_shift": True}),
    ]
    for label, kw in tr_cases:
        cases.append((label, tr, kw))
    for label, upd in [("solver settings a list", lambda d: []),
                       ("solver settings a number", lambda d: 3),
                       ("solver settings a string", lambda d: "x"),
                       ("options a list", {"options": [1, 2]}),
                       ("options unknown key", {"options": {"warp": 9}}),
                       ("method unknown", {"method": "magic"}),
                       ("method a number", {"method": 5}),
                       ("max_step NaN", {"options": {"max_step": "NaN"}}),
                       ("max_step 1e-300", {"options": {"max_step": 1e-300}}),
                       ("mode steady", {"mode": "steady_state"})]:
        cases.append((f"transient {label}", tr, {"run_fn": _settings(
            "solver_settings", (lambda u: (lambda d: json.dumps(u(d))) if callable(u) else u)(
                upd))}))
    for label, update in [("model_settings a list", lambda d: json.dumps([1])),
                          ("model_settings NaN damping", lambda d: json.dumps(
                              {**d, "damping": float("nan")})),
                          ("model_settings unknown key", lambda d: json.dumps({**d, "x": 1})),
                          ("model_settings deep JSON", lambda d: "[" * 100000 + "]" * 100000)]:
        cases.append((label, tr, {"run_fn": _settings("model_settings", update)}))
    for label, upd in [("speed 1e300", {"speed_hz": 1e300}), ("speed NaN", {"speed_hz": "NaN"}),
                       ("speed a string", {"speed_hz": "fast"}),
                       ("harmonics empty", {"harmonics": []}),
                       ("harmonics NaN", {"harmonics": [0, "NaN"]}),
                       ("harmonics 1e6 orders", {"harmonics": list(range(10**6))}),
                       ("harmonics a dict", {"harmonics": {"a": 1}}),
                       ("function unknown", {"function": "guess"}),
                       ("function a list", {"function": [1]})]:
        cases.append((f"steady state {label}", ss, {"run_fn": _settings("solver_settings", upd)}))
    cases.append(("steady state harmonics shortened", ss, {"topics": {
        "/steady_state/harmonics": lambda d: (d.times_ns[:-1], d.values[:-1])}}))
    for label, upd in [("harmonic_sets empty", {"harmonic_sets": []}),
                       ("harmonic_sets [[]]", {"harmonic_sets": [[]]}),
                       ("harmonic_sets NaN", {"harmonic_sets": [[0, "NaN"]]}),
                       ("harmonic_sets a number", {"harmonic_sets": 3}),
                       ("dofs unknown", {"dofs": ["nothing.y"]}),
                       ("dofs a string", {"dofs": "pinion.y"}),
                       ("model unknown", {"model": "XYZ"}),
                       ("stability a list", {"stability": [1]}),
                       ("stability bad key", {"stability": {"warp": 1}})]:
        cases.append((f"speed map {label}", sm, {"run_fn": _settings("solver_settings", upd)}))
    for label, col, value in [("harmonic_set 99", "harmonic_set", 99.0),
                              ("harmonic_set NaN", "harmonic_set", math.nan),
                              ("harmonic_set -1", "harmonic_set", -1.0),
                              ("speed 1e300", "speed_hz", 1e300),
                              ("speed NaN", "speed_hz", math.nan),
                              ("speed 0", "speed_hz", 0.0),
                              ("point index wrong", "point", 7.0)]:
        cases.append((f"speed map {label}", sm, {"topics": {
            "/speed_map/points": _column(col, value, slice(0, 1))}}))
    cases.append(("speed map points shortened", sm, {"topics": {
        "/speed_map/points": lambda d: (d.times_ns[:1], d.values[:1])}}))
    cases.append(("speed map fields renamed", sm, {"rename": ("pinion.y.rms", "gear.y.rms")}))
    for label, upd in [("tracked_orders a string", {"tracked_orders": "1x mesh"}),
                       ("tracked_orders order 0", {"tracked_orders": [["1x mesh", 0]]}),
                       ("tracked_orders order a float", {"tracked_orders": [["1x mesh", 27.5]]}),
                       ("tracked_orders label a number", {"tracked_orders": [[1, 27]]}),
                       ("tracked_orders 1e6 orders", {"tracked_orders": [[f"k{i}", i + 1]
                                                                         for i in range(10**6)]}),
                       ("tracked_orders empty with the topic", {"tracked_orders": []}),
                       ("tracked_orders relabelled", {"tracked_orders": lambda t: [
                           [lab + "x", k] for lab, k in t]}),
                       ("tracked_orders other orders", {"tracked_orders": lambda t: [
                           [lab, k + 1] for lab, k in t]}),
                       ("period_revs wrong", {"period_revs": 17})]:
        if callable(upd.get("tracked_orders")):
            fn = upd["tracked_orders"]
            upd = (lambda fn: lambda d: json.dumps({**d, "tracked_orders": fn(
                d["tracked_orders"])}))(fn)
        cases.append((f"speed map {label}", sm, {"run_fn": _settings("solver_settings", upd)}))
    cases.append(("speed map order track altered", sm, {"topics": {
        "/speed_map/order_tracks": _column("pinion.y.1x_mesh", 1e-3, slice(1, 2))}}))
    cases.append(("speed map order tracks shortened", sm, {"topics": {
        "/speed_map/order_tracks": lambda d: (d.times_ns[:1], d.values[:1])}}))
    cases.append(("speed map order track fields renamed", sm, {"rename": ("pinion.y.1x_mesh",
                                                                          "pinion.y.5x_mesh")}))

    out = []
    for i, (label, base, kw) in enumerate(cases):
        path = os.path.join(folder, f"crafted_{i:03d}.mcap")
        kw = dict(kw)
        log = read_log(base)
        run_fn = kw.pop("run_fn", None)
        if run_fn is not None:
            kw["run"] = run_fn(log)
        state = log.attachments.get(STATE_ATTACHMENT, ("", b""))[1]
        if "state_json" in kw:
            header = json.dumps(kw.pop("state_json")).encode()
            kw["attachments"] = {STATE_ATTACHMENT: ("application/octet-stream",
                                                    state[:16] + struct.pack("<I", len(header))
                                                    + header)}
        if "state_cut" in kw:
            kw["attachments"] = {STATE_ATTACHMENT: ("application/octet-stream",
                                                    state[:kw.pop("state_cut")])}
        if kw.pop("state_shift", False):
            n = struct.unpack_from("<I", state, 16)[0]
            arr = bytearray(state)
            arr[20 + n] ^= 0x01                 # the first value of q, one bit
            kw["attachments"] = {STATE_ATTACHMENT: ("application/octet-stream", bytes(arr))}
        rename = kw.pop("rename", None)
        if rename is not None:
            _rewrite_renamed(base, path, *rename)
        else:
            rewrite(base, path, **kw)
        out.append((label, path))
    return out


def _rewrite_renamed(src, dst, old, new):
    log = read_log(src)
    meta = {k: v for k, v in log.run.items() if k not in _RESERVED}
    with Recorder(dst, kind=log.run["kind"], metadata=meta, description_toml=log.description,
                  attachments={k: v for k, v in log.attachments.items()
                               if k != "description.toml"}) as rec:
        for topic, data in log.topics.items():
            names = [new if f == old else f for f in data.field_names]
            rec.add_channel(topic, names).write_many(data.times_ns, data.values)
        rec.finish("ok", {k: v for k, v in log.metadata["run_end"].items()
                          if k not in ("status", "message_count", "wall_time_s",
                                       "end_time_ns")})
