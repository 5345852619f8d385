"""Replay: a log alone rebuilds the model and reproduces the run, bit for bit.

The reference is the logged run itself, written by an independent code path (the run's own
loop, or a child process killed with SIGKILL); a replay that cannot reproduce it, or a
settings change it fails to notice, fails these tests. Bad logs are checked through the CLI
in a subprocess: exit status 2, a message that says what to do, no traceback.
"""
import dataclasses
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from mcap.writer import Writer

from gearbox.io.description_file import embedded_text, parse_text
from gearbox.io.log_salvage import log_info
from gearbox.io.recorder import TOPIC_INPUTS, TOPIC_OUTPUTS, TOPIC_STATE, Recorder
from gearbox.io.replay import compare_arrays, replay, replay_run
from gearbox.io.run_read import load_run
from gearbox.io.runlog import TransientLog, log_speed_map, log_steady_state, simulate
from gearbox.model.settings import ModelSettings, build
from gearbox.plot.logs import plot_run
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.speed_map import speed_map_of_system
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs

TEXT = embedded_text("config1")
SETTINGS = ModelSettings(case="I")
CLI = [sys.executable, "-m", "gearbox.cli.main"]


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def gearbox(*args, timeout=120):
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def system():
    return build(parse_text(TEXT), SETTINGS)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    path = tmp_path_factory.mktemp("sim") / "sim.mcap"
    simulate(path, TEXT, speed_hz=30.0, duration_s=0.03, step_s=1e-4, model_settings=SETTINGS,
             description_label="embedded:config1", chunk_size=16 * 1024, buffer_rows=50)
    return path


@pytest.mark.parametrize("method,n", [("fast", 200), ("rk45", 25)])
def test_library_run_replays_bit_identically(tmp_path, method, n):
    path = tmp_path / f"{method}.mcap"
    summary = simulate(path, TEXT, speed_hz=30.0, duration_s=n * 1e-4, step_s=1e-4,
                       method=method, model_settings=SETTINGS)
    dte = load_run(path).columns(TOPIC_OUTPUTS)["mesh.dte"]
    assert summary.points == n + 1 and np.abs(dte).max() > 1e-6  # a real response
    report = replay(path)
    assert report.bit_identical and report.max_abs == 0.0 and report.points == n + 1
    assert {c.topic for c in report.topics} == {"/gear/outputs", "/gear/state", "/solver/stats"}
    assert all(c.messages == n + 1 for c in report.topics)


@pytest.mark.parametrize("method", ["fast", "rk45"])
def test_fmu_style_run_with_varying_inputs_replays_bit_identically(tmp_path, system, method):
    # variable host steps, speed ramps, torques, STE in both modes, a non-zero start time
    stepper = create_stepper(system, method, t0=0.25, theta0=1.0, q0=np.full(12, 1e-8))
    steps = [1e-4, 2.5e-4, 0.7e-4, 1e-4, 3.3e-5, 1.2e-4] * 3
    t = 0.25
    with TransientLog(tmp_path / "f.mcap", stepper=stepper, description_text=TEXT,
                      model_settings=SETTINGS, kind="fmu", metadata={"fmu.mode": "transient"},
                      solver_extra={"mode": "transient"}) as log:
        for k, h in enumerate(steps):
            t = t + h                          # the host's own time arithmetic
            inputs = StepInputs(30.0 + k, np.array([0.3 * math.sin(k), 0.1]),
                                np.array([2e-7 * math.cos(k)]),
                                "replace" if k % 4 == 1 else "add",
                                31.0 + k if k % 3 == 0 else None)
            stepper.advance(t, inputs)
            log.record(inputs, stepper)
    report = replay(tmp_path / "f.mcap")
    assert report.kind == "fmu" and report.points == len(steps) + 1
    assert report.bit_identical, report.format()


def test_replay_notices_a_different_method_setting(simulated):
    run = load_run(simulated)
    options = {**run.solver["options"], "order": 4}
    report = replay_run(dataclasses.replace(run, solver={**run.solver, "options": options}))
    assert not report.bit_identical and not report.within(1e-12)
    outputs, _, stats = report.topics
    assert outputs.max_rel > 1e-12 and not outputs.bit_identical   # another discretisation
    assert stats.field == "rhs_evaluations"   # 3 nodes per sub-step instead of 4


def test_compare_arrays_measures_abs_and_relative_differences():
    logged = np.array([[1.0, 0.0, np.nan, 4.0], [-2.0, 0.0, 1.0, 4.0]])
    replayed = logged.copy()
    c = compare_arrays("/x", "abcd", logged, replayed)
    assert c.bit_identical and c.max_abs == 0.0 and c.max_rel == 0.0
    replayed[1, 0] = -2.0 + 1e-3
    c = compare_arrays("/x", "abcd", logged, replayed)
    assert not c.bit_identical and c.max_abs == pytest.approx(1e-3)
    assert c.max_rel == pytest.approx(1e-3 / 2) and c.field == "a"
    replayed[0, 1] = 1e-30                   # a field logged as zeros that differs
    assert compare_arrays("/x", "abcd", logged, replayed).max_rel == math.inf
    replayed = logged.copy()
    replayed[0, 2] = 0.0                     # NaN against a number
    assert compare_arrays("/x", "abcd", logged, replayed).max_abs == math.inf


def test_steady_state_and_speed_map_recompute_bit_identically(tmp_path, system):
    H = hb.HarmonicSet.paper(3, 1, 27 * 34, [34, 27])
    log_steady_state(tmp_path / "ss.mcap", hb.solve(system, 33.0, H), description_text=TEXT,
                     model_settings=SETTINGS)
    report = replay(tmp_path / "ss.mcap")
    assert report.kind == "steady_state" and report.points == len(H) and report.bit_identical
    res = speed_map_of_system(system, [28.0, 45.0], H, ["pinion.y"], stability={"rtol": 1e-8})
    assert np.all(res.max_multiplier > 0) and np.all(np.isin(res.stable, [0.0, 1.0]))
    log_speed_map(tmp_path / "map.mcap", res, description_text=TEXT, model_settings=SETTINGS)
    report = replay(tmp_path / "map.mcap")
    assert report.kind == "speed_map" and report.points == 2 and report.bit_identical
    written = plot_run(load_run(tmp_path / "ss.mcap"), tmp_path / "p1")
    written += plot_run(load_run(tmp_path / "map.mcap"), tmp_path / "p2")
    assert [p.name for p in written] == ["steady_state.png", "speed_map.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in written)


def test_cli_info_plot_and_replay(simulated, tmp_path):
    r = gearbox("log", "info", simulated)
    assert r.returncode == 0 and "status: ok" in r.stdout and "/gear/outputs: 301" in r.stdout
    r = gearbox("log", "plot", simulated, "--out", tmp_path / "plots")
    assert r.returncode == 0, r.stderr
    for name in ("time_history.png", "spectra.png"):
        assert (tmp_path / "plots" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = gearbox("replay", simulated)
    assert r.returncode == 0 and "bit-identical: yes" in r.stdout


def _edited(src, dst):
    data = src.read_bytes()
    sha = load_run(src).description_sha256.encode()
    dst.write_bytes(data.replace(sha, b"0" * len(sha), 1))


def _tampered(_, dst):
    # every CRC consistent, the recorded hash wrong: the SHA-256 check itself must catch it
    from unittest import mock
    with mock.patch("gearbox.io.recorder.sha256_hex", lambda data: "0" * 64):
        simulate(dst, TEXT, speed_hz=30.0, duration_s=3e-4, step_s=1e-4,
                 model_settings=SETTINGS)


def _foreign(_, dst):
    with open(dst, "wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("s", "jsonschema", b"{}")
        channel = w.register_channel("/x", "json", schema)
        w.add_message(channel, 0, b"{}", 0)
        w.finish()


def _unknown_kind(_, dst):
    with Recorder(dst, kind="wind_turbine", description_toml=TEXT,
                  metadata={"model_settings": "{}", "solver_settings": "{}"}):
        pass


@pytest.mark.parametrize("make,message", [
    (_tampered, "does not match the SHA-256"),
    (_edited, "the data section fails its CRC check"),
    (lambda src, dst: dst.write_bytes(src.read_bytes()[:len(src.read_bytes()) * 2 // 3]),
     "gearbox log recover"),
    (_foreign, "not a gearbox log"),
    (_unknown_kind, "kind 'wind_turbine'"),
    (lambda src, dst: dst.write_text("hello"), "not an MCAP file"),
], ids=["tampered-hash", "edited-hash", "truncated", "foreign-mcap", "unknown-kind", "not-mcap"])
def test_bad_logs_give_clear_cli_errors(simulated, tmp_path, make, message):
    bad = tmp_path / "bad.mcap"
    make(simulated, bad)
    for command in (["replay", bad], ["log", "plot", bad, "--out", tmp_path / "p"]):
        r = gearbox(*command)
        assert r.returncode == 2, (r.stdout, r.stderr)
        assert message in r.stderr and "Traceback" not in r.stderr


def test_recovered_prefix_replays_and_matches_the_full_run(simulated, tmp_path):
    cut = tmp_path / "cut.mcap"
    data = simulated.read_bytes()
    cut.write_bytes(data[:len(data) * 2 // 3])
    r = gearbox("log", "recover", cut, tmp_path / "fixed.mcap")
    assert r.returncode == 0, r.stderr
    r = gearbox("replay", tmp_path / "fixed.mcap")
    assert r.returncode == 0 and "bit-identical: yes" in r.stdout, r.stdout + r.stderr
    fixed, full = load_run(tmp_path / "fixed.mcap"), load_run(simulated)
    assert fixed.status == "recovered"
    n = len(fixed.topic(TOPIC_OUTPUTS))
    assert 0 < n < len(full.topic(TOPIC_OUTPUTS))
    for topic in (TOPIC_INPUTS, TOPIC_OUTPUTS, TOPIC_STATE):
        m = len(fixed.topic(topic))
        assert np.array_equal(bits(fixed.topic(topic).values), bits(full.topic(topic).values[:m]))
    report = replay(tmp_path / "fixed.mcap")
    assert report.bit_identical and report.topics[0].messages == n


def test_killed_simulate_run_recovers_and_replays_on_the_surviving_prefix(tmp_path):
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(CLI + ["simulate", "config1", "--case", "I", "--speed", "30",
                                    "--duration", "20", "--step", "1e-4", "--log", str(path),
                                    "--flush-interval", "0.2"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            time.sleep(0.2)
            if path.exists() and path.stat().st_size > 0:
                topics = log_info(path)["topics"]
                if topics.get(TOPIC_OUTPUTS, {}).get("messages", 0) >= 1500:
                    break
        assert child.poll() is None, "the run ended before it could be killed"
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == -signal.SIGKILL
    r = gearbox("replay", path)
    assert r.returncode == 2 and "gearbox log recover" in r.stderr
    r = gearbox("log", "recover", path, tmp_path / "saved.mcap")
    assert r.returncode == 0, r.stderr
    report = replay(tmp_path / "saved.mcap")
    assert report.status == "recovered" and report.points >= 1500
    assert report.bit_identical, report.format()


def test_accuracy_driven_map_of_shaft_order_stiffness_replays_bit_identically(tmp_path):
    """Case III: GMRES solves, each harmonic set started from the previous set's solution and
    the map taking the accepted set's coefficients. The log names the family the sets were
    chosen from, and the replay chooses again from it by the same solves: bit for bit, chosen
    sets included. Without the family (an older log) it solves each logged set from zero:
    agreement to the solver's tolerance."""
    import json

    from gearbox.io.description_file import load
    from gearbox.io.run_read import load_run
    from gearbox.model.settings import ModelSettings
    from gearbox.solve.speed_map import speed_map
    tx, settings = load("config1"), ModelSettings(case="III")
    res = speed_map(tx, settings, [8.14, 30.0, 121.0], ["pinion.y"], stability=False)
    assert res.solver["iterative_solves"] > 0 and len(res.family) >= 2
    path = tmp_path / "map3.mcap"
    log_speed_map(path, res, description_text=embedded_text("config1"),
                  model_settings=settings)
    solver = load_run(path).solver
    assert [list(h) for h in res.family] == solver["converged_sets"]["sets"]
    report = replay(path)
    assert report.kind == "speed_map" and report.points == 3 and report.bit_identical, \
        report.format()
    # the same map written without the family (as logs before it were): each logged set is
    # solved from zero, the same values to the solver's tolerance but not to the bit
    old = tmp_path / "map3_old.mcap"
    log_speed_map(old, dataclasses.replace(res, family=()),
                  description_text=embedded_text("config1"), model_settings=settings)
    assert "converged_sets" not in load_run(old).solver
    report = replay(old)
    assert report.within(1e-10) and not report.bit_identical, report.format()
    assert json.dumps(solver)                         # the settings stay plain JSON
