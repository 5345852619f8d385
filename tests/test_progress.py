"""Progress bars of the long commands: on stderr only, drawn on a terminal or on request.

Each command runs twice in a child process whose stderr is a pipe, with and without
``--progress``: with it, stderr shows the command's bar up to its total; without it, no bar
at all; stdout is the same both times and never holds a bar (JSON and CSV on stdout stay
clean). One command also runs with stderr on a pseudo-terminal, where it draws unasked.
"""
import os
import pty
import re
import subprocess
import sys

import pytest

from gearbox.io.description_file import embedded_text, parse_text
from gearbox.io.runlog import log_speed_map, simulate
from gearbox.model.settings import ModelSettings, build
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.speed_map import speed_map_of_system

CLI = [sys.executable, "-m", "gearbox.cli"]
TEXT = embedded_text("config1")
SETTINGS = ModelSettings(case="I")
BAR = re.compile(r"\[[#.]{30}\] (\d+)/(\d+)")


def run(args, progress):
    r = subprocess.run(CLI + [str(a) for a in args] + (["--progress"] if progress else []),
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return r


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("logs")
    simulate(folder / "sim.mcap", TEXT, speed_hz=30.0, duration_s=0.02, step_s=1e-4,
             model_settings=SETTINGS, description_label="embedded:config1")
    tx = parse_text(TEXT)
    system = build(tx, SETTINGS)
    H = hb.HarmonicSet.paper(2, 1, 27 * 34, [34, 27])
    result = speed_map_of_system(system, [20.0, 30.0, 45.0], H, ["pinion.y", "mesh.force"],
                                 stability={"method": "collocation"}, tx=tx)
    log_speed_map(folder / "map.mcap", result, description_text=TEXT, model_settings=SETTINGS)
    return folder


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study")
    f = folder / "grid.toml"
    f.write_text('description = "config1"\nname = "grid"\n[[parameters]]\n'
                 'path = "meshes.mesh.damping"\nvalues = [1e-5, 2e-5]\n'
                 '[keep]\nfrequencies = 2\n')
    run(["study", f, "--out", folder / "g", "--serial"], False)
    return folder / "g"


CASES = {
    "replay of a time integration": (lambda logs, study, tmp: ["replay", logs / "sim.mcap"],
                                      "replay", 201),
    "replay of a speed map": (lambda logs, study, tmp: ["replay", logs / "map.mcap"], "replay", 3),
    "log plot of a speed map": (lambda logs, study, tmp: ["log", "plot", logs / "map.mcap",
                                                          "--out", tmp / "p"],
                                "log plot (figures)", 3),
    "paper": (lambda logs, study, tmp: ["paper", "--quick", "--out", tmp / "paper"], "paper", 4),
    "response --verify": (lambda logs, study, tmp: ["response", "config1", "--case", "I",
                                                    "--speed", "30", "--verify", "fast",
                                                    "--points", "64"],
                          "time integration (fast)", None),
    "campbell": (lambda logs, study, tmp: ["campbell", "config1", "--points", "40", "--list",
                                           "3"], "campbell", 40),
    "study plot": (lambda logs, study, tmp: ["study", "plot", study, "--out", tmp / "plots"],
                   "study plot", 2),
    "speedmap": (lambda logs, study, tmp: ["speedmap", "config1", "--case", "I", "--from", "20",
                                           "--to", "40", "--points", "5"], "LTV speed map", 5),
}


@pytest.mark.parametrize("name", list(CASES))
def test_bar_on_request_on_stderr_only(name, logs, study, tmp_path):
    make, label, total = CASES[name]
    args = make(logs, study, tmp_path)
    quiet = run(args, False)
    assert not BAR.search(quiet.stderr) and "\r" not in quiet.stderr
    shown = run(args, True)
    assert quiet.stdout == shown.stdout
    assert not BAR.search(shown.stdout) and "\r" not in shown.stdout
    bars = [m for m in re.finditer(re.escape(label) + r" " + BAR.pattern, shown.stderr)]
    assert bars, shown.stderr
    done, last = int(bars[-1].group(1)), int(bars[-1].group(2))
    assert done == last and (total is None or last == total)


def test_a_terminal_gets_the_bar_unasked(tmp_path):
    master, slave = pty.openpty()
    try:
        p = subprocess.run(CLI + ["campbell", "config1", "--points", "30", "--list", "1"],
                           stdout=subprocess.PIPE, stderr=slave, timeout=300)
        os.close(slave)
        slave = None
        err = b""
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:           # the terminal is closed once the child is gone
                break
            if not chunk:
                break
            err += chunk
    finally:
        if slave is not None:
            os.close(slave)
        os.close(master)
    assert p.returncode == 0
    assert re.search(rb"campbell \[#{30}\] 30/30", err), err
    assert b"campbell [" not in p.stdout
