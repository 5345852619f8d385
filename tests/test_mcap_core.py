"""A second reader: Foxglove's own ``@mcap/core`` (Node) on our good and damaged logs.

Optional: runs when ``node`` and ``npm`` are on the PATH and ``@mcap/core`` and ``fzstd`` can be
installed (into ``$GEARBOX_NPM_DIR`` or ~/.cache/gearbox-test-npm, once); skipped otherwise,
with the reason. It checks that @mcap/core reads every good log exactly as ``read_log`` does
(message counts and payload bytes per topic), and that every damaged log @mcap/core rejects is
rejected by ``read_log`` too (ours checks more: it must reject at least those).
"""
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import log_cases  # noqa: E402

from gearbox.core.errors import LogError  # noqa: E402
from gearbox.io.log_reader import read_log  # noqa: E402
from gearbox.io.mcap_records import CDR_HEADER
from gearbox.io.recorder import TOPIC_LOG

SCRIPT = os.path.join(os.path.dirname(__file__), "mcap_core_read.js")


@pytest.fixture(scope="module")
def node_modules():
    if not (shutil.which("node") and shutil.which("npm")):
        pytest.skip("node and npm are not installed: @mcap/core cannot run")
    folder = os.environ.get("GEARBOX_NPM_DIR",
                            os.path.join(os.path.expanduser("~"), ".cache", "gearbox-test-npm"))
    modules = os.path.join(folder, "node_modules")
    if not all(os.path.isdir(os.path.join(modules, p)) for p in ("@mcap/core", "fzstd")):
        os.makedirs(folder, exist_ok=True)
        try:
            r = subprocess.run(["npm", "install", "--prefix", folder, "--no-audit", "--no-fund",
                                "--silent", "@mcap/core", "fzstd"], capture_output=True,
                               text=True, timeout=300)
        except (OSError, subprocess.TimeoutExpired) as exc:
            pytest.skip(f"npm could not install @mcap/core and fzstd ({exc})")
        if r.returncode != 0:
            pytest.skip(f"npm could not install @mcap/core and fzstd: {r.stderr.strip()[-300:]}")
    return modules


def core_read(modules, paths) -> dict:
    r = subprocess.run(["node", SCRIPT, modules], input="\n".join(map(str, paths)) + "\n",
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return {d["path"]: d for d in map(json.loads, r.stdout.splitlines())}


def ours(path) -> dict:
    """Per topic: message count and SHA-256 of the payloads, from read_log."""
    import hashlib
    log = read_log(path)
    out = {}
    for topic, data in log.topics.items():
        h = hashlib.sha256()
        for row in data.values:
            h.update(CDR_HEADER + row.astype("<f8").tobytes())
        out[topic] = {"messages": len(data), "sha256": h.hexdigest()}
    if log.events:
        out[TOPIC_LOG] = {"messages": len(log.events)}
    return out


@pytest.fixture(scope="module")
def bases(tmp_path_factory):
    return log_cases.write_bases(tmp_path_factory.mktemp("bases"))


def test_mcap_core_reads_our_logs_exactly(node_modules, bases):
    old = [os.path.join(os.path.dirname(__file__), "data", f"v1_{k}.mcap")
           for k in ("transient", "steady_state", "speed_map")]
    found = core_read(node_modules, list(bases.values()) + old)
    for path, d in found.items():
        assert d["error"] is None, (path, d["error"])
        mine = ours(path)
        assert set(d["topics"]) == set(mine), path
        for topic, t in mine.items():
            assert d["topics"][topic]["messages"] == t["messages"], (path, topic)
            if "sha256" in t:
                assert d["topics"][topic]["sha256"] == t["sha256"], (path, topic)


def test_we_reject_everything_mcap_core_rejects(node_modules, bases, tmp_path):
    rng = np.random.default_rng(11)
    paths = []
    for name, src in bases.items():
        good = open(src, "rb").read()
        for i, (label, bad) in enumerate(log_cases.corruptions(good, rng, flips_per_region=2,
                                                               zeroed=8, truncations=4)):
            path = tmp_path / f"{name}_{i:04d}.mcap"
            path.write_bytes(bad)
            paths.append((str(path), label))
    found = core_read(node_modules, [p for p, _ in paths])
    rejected_by_core = accepted_by_us = 0
    for path, label in paths:
        if found[path]["error"] is None:
            continue
        rejected_by_core += 1
        try:
            read_log(path)
            accepted_by_us += 1
            print("accepted by read_log, rejected by @mcap/core:", label, found[path]["error"])
        except LogError:
            pass
    assert rejected_by_core > 100                      # the second reader did its part
    assert accepted_by_us == 0
    # and everything @mcap/core accepts from these is at least identical to the original
    # or refused by ours (ours verifies the data-section CRC, which @mcap/core's indexed
    # reader does not)
