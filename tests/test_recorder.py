"""MCAP logging: exact round trips, concurrency, crash salvage and clear errors.

The independent references are ``mcap``'s own reader (which decodes every message of our files
through its record parser and must agree bit for bit with the columnar reader), the values the
tests generate themselves, and a child process killed with SIGKILL mid-run.
"""
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from gearbox.core.errors import LogError, SpecError
from gearbox.io.log_reader import read_log
from gearbox.io.log_salvage import format_info, log_info, recover
from gearbox.io.mcap_records import sanitize_field_names
from gearbox.io.recorder import TOPIC_OUTPUTS, TOPIC_SOLVER_STATS, TOPIC_STATE, Recorder, sha256_hex

DESCRIPTION = '[[gears]]\nname = "pinion"\nteeth = 49  # comment kept verbatim\n'
STATE_FIELDS = [f"{g}.{d}" for g in ("pinion", "gear") for d in
                ("x", "y", "z", "theta_x", "theta_y", "theta_z")]


def bits(a):
    """Bit patterns, so NaN payloads, -0.0 and inf compare exactly."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def special_rows(rng, n, width):
    values = rng.standard_normal((n, width)) * 10.0 ** rng.integers(-300, 300, (n, width))
    specials = np.array([np.nan, np.inf, -np.inf, -0.0, 5e-324, np.finfo(float).max])
    mask = rng.random((n, width)) < 0.05
    values[mask] = rng.choice(specials, mask.sum())
    return values


def write_sample(path, rng, **kwargs):
    """Three topics mixing write() and write_many(); returns what was written."""
    written = {}
    with Recorder(path, kind="time_integration", description_toml=DESCRIPTION,
                  metadata={"solver.method": "newmark", "solver.dt_s": 1e-5, "model.n_dof": 12,
                            "solver.adaptive": False},
                  attachments={"excitation.csv": ("text/csv", b"t,T\n0,1\n")}, **kwargs) as rec:
        state = rec.add_channel(TOPIC_STATE, STATE_FIELDS)
        stats = rec.add_channel(TOPIC_SOLVER_STATS, ["iterations", "residual"])
        outputs = rec.add_channel(TOPIC_OUTPUTS, ["mesh[0].force", "mesh[0].force N"])
        n = 3000
        times = np.arange(n, dtype=np.int64) * 10_000 + 2**62  # large int64 times survive
        rows = special_rows(rng, n, len(STATE_FIELDS))
        for i in range(n):
            state.write(int(times[i]), rows[i])
            if i % 7 == 0:
                stats.write(np.int64(times[i]), [i, rows[i, 0]])
        out_rows = special_rows(rng, n, 2)
        outputs.write_many(times, out_rows)
        rec.log(int(times[5]), "mesh 0 lost contact", level="warning")
        written[TOPIC_STATE] = (times, rows)
        written[TOPIC_SOLVER_STATS] = (times[::7], np.column_stack([np.arange(0, n, 7),
                                                                   rows[::7, 0]]))
        written[TOPIC_OUTPUTS] = (times, out_rows)
    return written


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_round_trip_is_exact_and_agrees_with_mcap_reader(tmp_path, compression):
    path = tmp_path / "run.mcap"
    written = write_sample(path, np.random.default_rng(1), compression=compression,
                           chunk_size=64 * 1024, buffer_rows=100)
    log = read_log(path)
    assert log.status == "ok"
    assert log.topics[TOPIC_STATE].field_names == tuple(STATE_FIELDS)
    assert log.topics[TOPIC_OUTPUTS].field_names == ("mesh[0].force", "mesh[0].force N")
    for topic, (times, rows) in written.items():
        data = log.topics[topic]
        assert data.times_ns.dtype == np.int64 and np.array_equal(data.times_ns, times)
        assert np.array_equal(bits(data.values), bits(rows))
    assert [(e.level, e.message) for e in log.events] == [("warning", "mesh 0 lost contact")]

    # Independent decoder: mcap's record parser, message by message, in log-time order.
    seen = {topic: [] for topic in written}
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == sum(
            len(t) for t, _ in written.values()) + 1
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.topic in seen:
                assert schema.encoding == "omgidl" and channel.message_encoding == "cdr"
                assert message.data[:4] == b"\x00\x01\x00\x00"
                assert message.log_time == message.publish_time
                seen[channel.topic].append((message.log_time, message.sequence,
                                            np.frombuffer(message.data[4:], "<f8")))
    for topic, (times, rows) in written.items():
        got = sorted(seen[topic], key=lambda m: m[1])
        assert [m[1] for m in got] == list(range(len(times)))
        assert np.array_equal([m[0] for m in got], times)
        assert np.array_equal(bits(np.array([m[2] for m in got])), bits(rows))
    # Every chunk CRC is valid (mcap's stream reader checks them).
    assert sum(1 for _ in StreamReader(str(path), validate_crcs=True).records) > 0


def test_schema_names_fields_as_idl_identifiers(tmp_path):
    names = ["pinion.theta_z", "gear.y", "double", "9th", "a-b", "A.B", "a_b", "_x_"]
    idl = sanitize_field_names(names)
    assert idl[:2] == ["pinion_theta_z", "gear_y"]
    assert all(n[0].isalpha() and n.replace("_", "").isalnum() for n in idl)
    assert len({n.lower() for n in idl}) == len(names)  # IDL ignores case when comparing
    with Recorder(tmp_path / "n.mcap", kind="test") as rec:
        rec.add_channel("/gear/state", names).write(0, range(len(names)))
    with open(tmp_path / "n.mcap", "rb") as f:
        schema = make_reader(f).get_summary().schemas[1]
    text = schema.data.decode()
    assert schema.encoding == "omgidl" and schema.name == "gear_state"
    assert text.startswith("struct gear_state {") and all(f"double {n};" in text for n in idl)
    assert read_log(tmp_path / "n.mcap").topics["/gear/state"].field_names == tuple(names)


def test_metadata_attachments_and_description_hash(tmp_path):
    path = tmp_path / "run.mcap"
    fmu = tmp_path / "gearbox.fmu"
    fmu.write_bytes(b"PK\x03\x04 fake fmu bytes")
    with Recorder(path, kind="speed_map", description_toml=DESCRIPTION, fmu_path=fmu,
                  metadata={"solver.tolerance": 1e-9, "speeds": 40, "note": "ünïcode"}) as rec:
        rec.add_channel("/speed_map/points", ["speed_rpm", "rms"]).write(0, [1000.0, 2.5])
        rec.finish("ok", extra={"points": 1})
    log = read_log(path)
    run = log.run
    assert run["kind"] == "speed_map" and run["format"] == "gearbox-mcap/2"
    assert float(run["solver.tolerance"]) == 1e-9 and run["speeds"] == "40"
    assert run["note"] == "ünïcode" and run["description_sha256"] == sha256_hex(
        DESCRIPTION.encode())
    assert run["fmu_sha256"] == sha256_hex(fmu.read_bytes()) and run["fmu_name"] == "gearbox.fmu"
    assert log.description == DESCRIPTION
    assert log.attachments["description.toml"] == ("application/toml", DESCRIPTION.encode())
    assert log.metadata["run_end"]["points"] == "1" and log.status == "ok"

    # Alter one byte of the attached description: its record's CRC no longer matches.
    raw = path.read_bytes()
    at = raw.index(b"teeth = 49")
    path.write_bytes(raw[:at] + b"teeth = 48" + raw[at + 10:])
    with pytest.raises(LogError, match=r"Attachment record at byte \d+: fails its CRC"):
        read_log(path)


def test_a_description_that_does_not_match_its_hash_is_refused(tmp_path, monkeypatch):
    # every CRC consistent (the writer itself recorded a wrong hash): the SHA-256 check remains
    import gearbox.io.recorder as recorder
    monkeypatch.setattr(recorder, "sha256_hex", lambda data: "0" * 64)
    with Recorder(tmp_path / "h.mcap", kind="test", description_toml=DESCRIPTION):
        pass
    monkeypatch.undo()
    with pytest.raises(LogError, match="does not match the SHA-256"):
        read_log(tmp_path / "h.mcap")


def test_four_threads_lose_nothing(tmp_path):
    path = tmp_path / "threads.mcap"
    n = 4000
    with Recorder(path, kind="test", buffer_rows=64, chunk_size=8192) as rec:
        own = [rec.add_channel(f"/thread/t{k}", ["k", "i"]) for k in range(4)]
        shared = rec.add_channel("/thread/shared", ["k", "i"])

        def work(k):
            for i in range(n):
                own[k].write(i, [k, i])
                shared.write(k * n + i, [k, i])
                if i % 1000 == 0:
                    rec.log(i, f"thread {k} at {i}")

        threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    log = read_log(path)
    for k in range(4):
        d = log.topics[f"/thread/t{k}"]
        assert np.array_equal(d.times_ns, np.arange(n))  # per-channel order is write order
        assert np.array_equal(d.values, np.column_stack([np.full(n, k), np.arange(n)]))
    d = log.topics["/thread/shared"]
    assert len(d) == 4 * n
    assert np.array_equal(np.sort(d.times_ns), np.arange(4 * n))
    assert np.array_equal(d.values[np.argsort(d.times_ns)],
                          np.column_stack([np.repeat(np.arange(4), n), np.tile(np.arange(n), 4)]))
    assert len(log.events) == 16


CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    from gearbox.io.recorder import Recorder
    path, rate = sys.argv[1], float(sys.argv[2])
    rec = Recorder(path, kind="time_integration", description_toml="a = 1\\n",
                   metadata={"rate_hz": rate}, flush_interval_s=0.3)
    state = rec.add_channel("/gear/state", [f"q{j}" for j in range(24)])
    stats = rec.add_channel("/solver/stats", ["step"])
    t0 = time.time()
    print(repr(t0), flush=True)
    i = 0
    while i < 10 * rate:
        due = int((time.time() - t0) * rate)
        while i <= due:
            row = i + np.arange(24) * 0.25
            row[i % 24] = np.nan
            state.write(i * 1_000_000, row)
            stats.write(i * 1_000_000, [i])
            i += 1
        time.sleep(0.0005)
    rec.finish()
""")


def test_sigkill_loses_at_most_one_flush_interval(tmp_path):
    path, fixed = tmp_path / "killed.mcap", tmp_path / "fixed.mcap"
    rate = 3000.0
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path), str(rate)],
                             stdout=subprocess.PIPE, text=True)
    t0 = float(child.stdout.readline())
    time.sleep(max(0.0, t0 + 2.0 - time.time()))
    t_kill = time.time()
    child.send_signal(signal.SIGKILL)
    child.wait()
    written = int((t_kill - t0) * rate) + 1  # steps due by the kill (an upper bound)

    with pytest.raises(LogError, match="gearbox log recover"):
        read_log(path)
    info = log_info(path)
    assert not info["complete"] and info["status"] is None and info["gearbox"]
    assert "UNFINISHED" in format_info(info)

    stats = recover(path, fixed)
    log = read_log(fixed)
    assert log.status == "recovered" and log.description == "a = 1\n"
    state = log.topics["/gear/state"]
    n = len(state)
    # A prefix of what was written, exactly ...
    expected = np.arange(n)[:, None] + np.arange(24) * 0.25
    expected[np.arange(n), np.arange(n) % 24] = np.nan
    assert np.array_equal(state.times_ns, np.arange(n) * 1_000_000)
    assert np.array_equal(bits(state.values), bits(expected))
    assert np.array_equal(log.topics["/solver/stats"].values[:, 0],
                          np.arange(len(log.topics["/solver/stats"])))
    # ... covering everything up to about one flush interval (0.3 s) before the kill; the
    # extra 0.3 s allows for the child being descheduled on a busy machine.
    assert n <= written
    assert n >= written - (0.3 + 0.3) * rate, (n, written)
    assert stats["messages_per_topic"]["/gear/state"] == n
    with open(fixed, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.chunk_indexes
    assert all(ci.message_index_offsets for ci in summary.chunk_indexes)
    assert log_info(fixed)["indexed"]


def test_crash_before_first_chunk_keeps_the_run_description(tmp_path):
    path = tmp_path / "early.mcap"
    rec = Recorder(path, kind="fmu_cosimulation", description_toml=DESCRIPTION)
    rec.add_channel(TOPIC_STATE, STATE_FIELDS).write(0, np.zeros(12))  # buffered, not flushed
    snapshot = tmp_path / "snapshot.mcap"
    snapshot.write_bytes(path.read_bytes())  # what a SIGKILL now would leave on disk
    rec.finish()
    assert snapshot.stat().st_size > len(DESCRIPTION)
    stats = recover(snapshot, tmp_path / "fixed.mcap")
    log = read_log(tmp_path / "fixed.mcap")
    assert stats["messages"] == 0 and log.description == DESCRIPTION
    assert log.run["kind"] == "fmu_cosimulation" and len(log.topics[TOPIC_STATE]) == 0


def test_unreadable_files_raise_clear_log_errors(tmp_path):
    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as f:
        w = Writer(f)
        w.start(library="someone-else")
        ch = w.register_channel("/x", "json", w.register_schema("x", "jsonschema", b"{}"))
        w.add_message(ch, 0, b"{}", 0)
        w.finish()
    with pytest.raises(LogError, match="not a gearbox log.*someone-else"):
        read_log(foreign)
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    with pytest.raises(LogError, match="not an MCAP file"):
        read_log(text)
    with pytest.raises(LogError, match="cannot open log"):
        read_log(tmp_path / "missing.mcap")
    good = tmp_path / "good.mcap"
    write_sample(good, np.random.default_rng(2))
    raw = good.read_bytes()
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(LogError, match="truncated or unfinished.*gearbox log recover"):
        read_log(truncated)
    stats = recover(truncated, tmp_path / "fixed.mcap")
    assert stats["stopped_because"].startswith("truncated record")
    with pytest.raises(LogError, match="never overwrites"):
        recover(truncated, truncated)
    # A corrupted chunk fails its CRC check instead of yielding wrong numbers.
    corrupt = tmp_path / "corrupt.mcap"
    write_sample(corrupt, np.random.default_rng(3), compression="none")
    with open(corrupt, "rb") as f:
        first = make_reader(f).get_summary().chunk_indexes[0]
    raw = bytearray(corrupt.read_bytes())
    raw[first.chunk_start_offset + first.chunk_length // 2] ^= 0xFF
    corrupt.write_bytes(bytes(raw))
    with pytest.raises(LogError, match="CRC"):
        read_log(corrupt)


def test_bad_calls_raise_and_name_the_problem(tmp_path):
    with pytest.raises(SpecError, match=r"metadata\.kind: is reserved"):
        Recorder(tmp_path / "a.mcap", kind="test", metadata={"kind": "x"})
    with pytest.raises(SpecError, match=r"metadata\.bad: must be str, number or bool"):
        Recorder(tmp_path / "a.mcap", kind="test", metadata={"bad": [1, 2]})
    with pytest.raises(SpecError, match="attachments"):
        Recorder(tmp_path / "a.mcap", kind="test", attachments={"description.toml": ("a", b"")})
    with Recorder(tmp_path / "b.mcap", kind="test") as rec:
        ch = rec.add_channel("/gear/state", ["a", "b"])
        with pytest.raises(SpecError, match="already registered"):
            rec.add_channel("/gear/state", ["a"])
        with pytest.raises(SpecError, match="distinct"):
            rec.add_channel("/gear/other", ["a", "a"])
        with pytest.raises(SpecError, match="must start with '/'"):
            rec.add_channel("gear", ["a"])
        with pytest.raises(LogError, match="integer number of nanoseconds"):
            ch.write(1.5, [1, 2])
        with pytest.raises(LogError, match="0 <= time_ns"):
            ch.write(-1, [1, 2])
        with pytest.raises(LogError, match="expected 2 values"):
            ch.write(0, [1, 2, 3])
        with pytest.raises(LogError, match="expected 2 values"):
            ch.write(0, [1])
        with pytest.raises(LogError, match="real numbers"):
            ch.write(0, ["x", 2])
        with pytest.raises(LogError, match="integer array"):
            ch.write_many(np.array([0.0, 1.0]), np.zeros((2, 2)))
        with pytest.raises(LogError, match="shape"):
            ch.write_many([0, 1], np.zeros((2, 3)))
        with pytest.raises(LogError, match="level"):
            rec.log(0, "x", level="loud")
        ch.write(3, [1, 2])
    with pytest.raises(LogError, match="finished"):
        ch.write(4, [1, 2])
    assert len(read_log(tmp_path / "b.mcap").topics["/gear/state"]) == 1


def test_exception_in_the_run_is_recorded_as_error(tmp_path):
    path = tmp_path / "err.mcap"
    with pytest.raises(ZeroDivisionError):
        with Recorder(path, kind="test") as rec:
            rec.add_channel("/gear/state", ["a"]).write(0, [1.0])
            1 / 0
    log = read_log(path)
    assert log.status == "error" and "ZeroDivisionError" in log.metadata["run_end"]["error"]
    assert np.array_equal(log.topics["/gear/state"].values, [[1.0]])


def test_messages_larger_than_a_chunk_and_partial_writes_stay_exact(tmp_path, monkeypatch):
    """The open chunk's buffer grows for a message far larger than the chunk size, and a write
    the OS cuts short (``writev`` returning fewer bytes) is completed in order; mcap's own reader
    and CRC check must agree with what was written."""
    import os

    real_writev = os.writev
    short = []

    def short_writev(fd, buffers):                  # at most 100 bytes per call, as a signal
        data = b"".join(bytes(memoryview(b).cast("B")) for b in buffers)   # or full disk may
        short.append(len(data))
        return real_writev(fd, [data[:100]])
    monkeypatch.setattr(os, "writev", short_writev)
    path = tmp_path / "big.mcap"
    rng = np.random.default_rng(3)
    long_message = "x" * 50_000                    # > 8 x (2 chunk sizes + slack) of the buffer
    with Recorder(path, kind="test", chunk_size=1024, buffer_rows=8) as rec:
        state = rec.add_channel(TOPIC_STATE, STATE_FIELDS)
        times = np.arange(400, dtype=np.int64) * 1000
        rows = special_rows(rng, 400, len(STATE_FIELDS))
        state.write_many(times[:150], rows[:150])
        rec.log(150_000, long_message)
        for i in range(150, 400):
            state.write(int(times[i]), rows[i])
    assert short and max(short) > 100
    with open(path, "rb") as f:
        got = [(m.log_time, m.sequence, m.data) for _, c, m in
               make_reader(f).iter_messages(log_time_order=False) if c.topic == TOPIC_STATE]
    assert [g[1] for g in got] == list(range(400))
    assert np.array_equal([g[0] for g in got], times)
    assert np.array_equal(bits(np.array([np.frombuffer(g[2][4:], "<f8") for g in got])),
                          bits(rows))
    assert [e.message for e in read_log(path).events] == [long_message]
    assert sum(1 for _ in StreamReader(str(path), validate_crcs=True).records) > 0
