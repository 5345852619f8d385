"""Logs that cannot lie: every check the MCAP format allows, on damaged and crafted logs.

References: the good log itself (a damaged copy must never read as data; a crafted one must
be refused by replay), byte edits made here with their CRCs recomputed by zlib (so that one
check at a time is exercised: Statistics counts, message-index times, index coverage), and
the logs written by the previous format (tests/data, written by gearbox 0.1.0 with format
gearbox-mcap/1), which must still read and replay bit-identically.
"""
import os
import struct
import sys
import zlib

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import log_cases  # noqa: E402

from gearbox.core.errors import LogError, SolverError, SpecError  # noqa: E402
from gearbox.io.log_reader import read_log
from gearbox.io.log_salvage import format_info, log_info, recover
from gearbox.io.recorder import Recorder  # noqa: E402
from gearbox.io.replay import replay  # noqa: E402

DATA = os.path.join(os.path.dirname(__file__), "data")


@pytest.fixture(scope="module")
def bases(tmp_path_factory):
    return log_cases.write_bases(tmp_path_factory.mktemp("bases"))


def _records(data):
    """(offset, opcode, length) of the data-section records."""
    out, p = [], 8
    while True:
        op, n = struct.unpack_from("<BQ", data, p)
        out.append((p, op, n))
        if op == 0x0F:
            return out
        p += 9 + n


def _fix_data_crc(data: bytearray) -> None:
    end = [p for p, op, _ in _records(data) if op == 0x0F][0]
    struct.pack_into("<I", data, end + 9, zlib.crc32(data[:end]))


def _fix_summary_crc(data: bytearray) -> None:
    footer = len(data) - 8 - 29
    start, offsets = struct.unpack_from("<QQ", data, footer + 9)
    crc = zlib.crc32(bytes(data[footer:footer + 25]), zlib.crc32(bytes(data[start:footer])))
    struct.pack_into("<I", data, footer + 25, crc)


def _write(tmp_path, name, data):
    path = tmp_path / name
    path.write_bytes(bytes(data))
    return path


def test_a_flipped_message_index_length_is_an_error_not_lost_points(bases, tmp_path):
    data = bytearray(open(bases["transient"], "rb").read())
    index = [p for p, op, _ in _records(data) if op == 0x07][0]
    data[index + 9 + 2] ^= 0x10                       # the entries' byte count
    path = _write(tmp_path, "mi.mcap", data)
    with pytest.raises(LogError, match=rf"MessageIndex record at byte {index}"):
        read_log(path)
    info = log_info(path)
    assert not info["verified"] and "MessageIndex record at byte" in info["problems"][0]
    assert "PROBLEM" in format_info(info) and "repair" in format_info(info)


def test_every_check_on_its_own(bases, tmp_path):
    """Edits with every CRC recomputed, so that only the named check can catch them."""
    good = open(bases["transient"], "rb").read()
    recs = _records(good)
    # an index time outside its chunk's range
    data = bytearray(good)
    index = [p for p, op, _ in recs if op == 0x07][0]
    struct.pack_into("<Q", data, index + 9 + 6, 2**62)
    _fix_data_crc(data)
    _fix_summary_crc(data)
    with pytest.raises(LogError, match=rf"MessageIndex record at byte {index}: it lists times"):
        read_log(_write(tmp_path, "time.mcap", data))
    # an index entry pointing at another message: one message unindexed, one twice
    data = bytearray(good)
    n = struct.unpack_from("<I", data, index + 9 + 2)[0]
    if n >= 32:
        first = struct.unpack_from("<Q", data, index + 9 + 6 + 8)[0]
        struct.pack_into("<Q", data, index + 9 + 6 + 16 + 8, first)
        struct.pack_into("<Q", data, index + 9 + 6 + 16, struct.unpack_from(
            "<Q", data, index + 9 + 6)[0])
        _fix_data_crc(data)
        with pytest.raises(LogError, match="do not cover its .* bytes exactly once"):
            read_log(_write(tmp_path, "dup.mcap", data))
    # Statistics counts
    data = bytearray(good)
    footer = len(data) - 8 - 29
    start = struct.unpack_from("<Q", data, footer + 9)[0]
    p = start
    while data[p] != 0x0B:
        p += 9 + struct.unpack_from("<Q", data, p + 1)[0]
    struct.pack_into("<Q", data, p + 9, struct.unpack_from("<Q", data, p + 9)[0] + 1)
    _fix_summary_crc(data)
    with pytest.raises(LogError, match="Statistics record: message_count"):
        read_log(_write(tmp_path, "stats.mcap", data))
    # the data-section CRC itself
    data = bytearray(good)
    header = recs[0][0]
    data[header + 9 + 4] ^= 0x01                      # the Header's library string
    with pytest.raises(LogError, match="data section fails its CRC check"):
        read_log(_write(tmp_path, "crc.mcap", data))
    # a record length whose high byte flipped: refused before allocating
    data = bytearray(good)
    chunk = [p for p, op, _ in recs if op == 0x06][0]
    data[chunk + 8] ^= 0x80
    path = _write(tmp_path, "len.mcap", data)
    with pytest.raises(LogError, match=rf"opcode 0x06 at byte {chunk} claims"):
        read_log(path)
    stats = recover(path, tmp_path / "len_fixed.mcap")
    assert "claims" in stats["stopped_because"] and stats["chunks"] == 0


def test_run_end_counts_must_match_the_data(tmp_path):
    with Recorder(tmp_path / "a.mcap", kind="test") as rec:
        rec.add_channel("/x", ["a"]).write_many(np.arange(5), np.ones((5, 1)))
        rec.finish("ok", {"message_count": 4})
    with pytest.raises(LogError, match="run_end record says '4' messages, the log holds 5"):
        read_log(tmp_path / "a.mcap")


def test_zero_filled_tail_is_scanned_in_bounded_time(bases, tmp_path):
    path = tmp_path / "tail.mcap"
    log_cases.zero_tail(bases["transient"], path, keep=0.6)      # 8 GiB, sparse
    assert path.stat().st_size == 8 << 30
    with pytest.raises(LogError, match="truncated or unfinished"):
        read_log(path)
    size = os.path.getsize(bases["transient"])
    info = log_info(path)            # the scan stops where the real data ends (a record cut
    assert info["salvageable_bytes"] <= size * 0.6    # short reads zeros as its payload)
    stats = recover(path, tmp_path / "fixed.mcap")
    assert stats["chunks"] > 0 and stats["bytes_salvaged"] <= size * 0.6
    assert read_log(tmp_path / "fixed.mcap").status == "recovered"
    # cut at a record boundary: the zeros themselves are named
    data = open(bases["transient"], "rb").read()
    boundary = [p for p, op, _ in _records(data) if op == 0x06][-1]
    (tmp_path / "cut.mcap").write_bytes(data[:boundary])
    with open(tmp_path / "cut.mcap", "ab") as f:
        f.truncate(8 << 30)
    assert "zero-filled bytes" in log_info(tmp_path / "cut.mcap")["stopped_because"]


def test_hundreds_of_damaged_logs_never_read_as_data(bases, tmp_path):
    rng = np.random.default_rng(5)
    n = 0
    for name, src in bases.items():
        good = open(src, "rb").read()
        for label, bad in log_cases.corruptions(good, rng, flips_per_region=1, zeroed=6,
                                                truncations=6):
            path = _write(tmp_path, "bad.mcap", bad)
            with pytest.raises(LogError):
                read_log(path)
            try:
                info = log_info(path)               # a summary with the problem stated
                assert info["problems"] or not info["complete"], (name, label)
            except LogError:                        # (or no MCAP at all: magic damaged)
                pass
            try:
                out = recover(path, tmp_path / "out.mcap")
            except LogError:
                continue
            finally:
                n += 1
            assert out["repairs"] or out["stopped_because"] != "end of data section", \
                (name, label)
    assert n >= 250


def test_crafted_logs_are_refused_without_quoting_files(bases, tmp_path):
    passwd = open("/etc/passwd").readline().strip() if os.path.exists("/etc/passwd") else None
    path_env = os.environ.get("PATH", "unset-path-value")
    cases = log_cases.crafted(bases, tmp_path / "crafted")
    assert len(cases) >= 75
    for label, path in cases:
        try:                        # refused, or replayed and found to differ (exit 1)
            report = replay(path)
            assert not report.within(1e-9), label
            text = report.format()
        except (LogError, SpecError, SolverError) as err:
            text = str(err)
        assert (passwd is None or passwd not in text) and path_env not in text, label
        assert len(text) < 2000, label


@pytest.mark.parametrize("kind", ["transient", "steady_state", "speed_map"])
def test_logs_of_the_previous_format_read_and_replay(kind):
    path = os.path.join(DATA, f"v1_{kind}.mcap")
    log = read_log(path)
    assert log.run["format"] == "gearbox-mcap/1"
    report = replay(path)
    assert report.points > 1
    assert report.platform_differences is None       # these logs record no platform
    if kind == "transient":
        # the time integration is bit-identical on the platform that wrote the log; these
        # logs were written on another machine (numpy's sin/cos/exp and reductions have one
        # kernel per instruction set), so here it must agree to rounding: every topic within
        # 1e-13 of its largest logged value (the measured differences are 5e-15 of it)
        if not report.bit_identical:
            for c in report.topics:
                scale = np.abs(log.topics[c.topic].values).max()
                assert c.max_abs <= 1e-13 * scale, (c.topic, c.max_abs, scale)
    else:
        # these logs were written before the harmonic balance took its modal split from the one
        # shared routine (gearbox.model.modal: numpy's eigh of the mass-scaled stiffness rather
        # than LAPACK's generalized driver), so they replay to rounding, not to the bit: the
        # responses are ~1e-7 m, the differences below 1e-18 m (gear.z.re, a numerical zero)
        # and the residual norm's below 1e-16
        worst = {t.topic: t.max_abs for t in report.topics}
        assert max(v for k, v in worst.items() if "diagnostics" not in k) < 1e-18
        assert report.max_abs < 1e-16
    info = log_info(path)
    assert info["verified"] and "no data-section CRC" in info["problems"][0]
