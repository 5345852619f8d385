"""The FMU's native step (gearbox/fmi/native_step.py): the same calls give the same results
with it and without it (``GEARBOX_FMU_NATIVE_STEP=0``), bit for bit, statuses and messages
included, and it really serves the calls.

One scripted co-simulation in a child process through fmpy (which calls the FMU's binary, so
the native layer decides per call): a torque input changed every step and an STE input every
fifth, communication steps of three sizes (several last-bit variants of the interval), a state
saved and restored, a speed change, a run-up (a new speed every step), a non-finite input, a
step from the wrong time, reads of a parameter and of inputs, and a step past the stop time.
The transcript (every output as hex, every status, every message) must be identical on both
paths; the step count the FMU reports at fmi2Terminate shows the native step took nearly all
steps. Three random call sequences
(any input, refused values, speed changes, reads of any Real, states saved and restored, steps
of several sizes and from the wrong time) give the same transcripts too. With a run log the
logs are the same but for wall times and replay bit for bit, and a host that idles and dies
loses no logged point.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from gearbox.fmi.build import build_fmu

pytestmark = pytest.mark.fmu

# what every child script starts with: the FMU (argv[1]) instantiated as s, its value
# references vr and outputs; the script's own arguments follow in argv[2:]
PRELUDE = r"""
import json, math, os, random, sys, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="child")
s.instantiate(loggingOn=True)
lines = []
"""

SCRIPT = PRELUDE + r"""
case, log, restore = sys.argv[2], sys.argv[3], sys.argv[4] == "1"
def call(name, *args):
    try:
        r = getattr(s, name)(*args)
        lines.append(f"{name} ok")
        return r
    except Exception as exc:
        lines.append(f"{name} failed {type(exc).__name__}: {exc}")
        return None
s.setReal([vr["speed"]], [30.0])
s.setString([vr["case"]], [case])
s.setReal([vr["damping"]], [1e-4])
if log:
    s.setString([vr["log_path"]], [log])
s.setupExperiment(startTime=0.0, stopTime=0.02)
s.enterInitializationMode()
s.exitInitializationMode()
t, saved = 0.0, None
sizes = [1e-4, 2e-4, 0.5e-4]
for k in range(240):
    h = sizes[k % 3] if k < 90 else 1e-4
    call("setReal", [vr["pinion.torque"]], [0.01 * math.sin(k)])
    if k % 5 == 0:
        call("setReal", [vr["mesh.ste"]], [1e-7 * math.cos(k)])
    if k == 100:
        saved = (call("getFMUstate"), t)
    if k == 130 and restore:
        call("setFMUstate", saved[0])
        t = saved[1]
    if k == 150:
        call("setReal", [vr["speed"]], [35.0])
    if k >= 190:                                 # a run-up: a new speed every step
        call("setReal", [vr["speed"]], [35.0 + 0.25 * (k - 190)])
    if k == 160:
        call("setReal", [vr["pinion.torque"]], [float("nan")])
    if k == 170:
        call("doStep", t + 1e-3, h)              # not the FMU's time: refused
    if k == 180:
        lines.append("damping " + repr(call("getReal", [vr["damping"]])))
    if k % 7 == 0:
        lines.append("inputs " + repr(call("getReal", [vr["speed"], vr["pinion.torque"]])))
    call("doStep", t, h)
    if lines[-1] == "doStep ok":
        t += h
    values = call("getReal", outputs)
    lines.append(f"t={t.hex()} " + " ".join(x.hex() for x in values))
call("terminate")
s.freeInstance()
print("TRANSCRIPT " + json.dumps(lines))
"""


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return build_fmu(tmp_path_factory.mktemp("native_step_fmu"))


def run_child(script, fmu, *args, native=None):
    """(the transcript the script printed or None, its stdout); ``native``: the native step
    on or off in the child (None: the environment's)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("GEARBOX_FMU_NATIVE")}
    if native is not None:
        env["GEARBOX_FMU_NATIVE_STEP"] = "1" if native else "0"
    done = subprocess.run([sys.executable, "-c", script, str(fmu), *map(str, args)],
                          capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    line = next((x for x in done.stdout.splitlines() if x.startswith("TRANSCRIPT ")), None)
    return (None if line is None else json.loads(line[len("TRANSCRIPT "):])), done.stdout


def transcript(fmu, case, native, log="", restore=True):
    return run_child(SCRIPT, fmu, case, log, "1" if restore else "0", native=native)


@pytest.mark.parametrize("case", ["I", "IV"])
def test_native_step_is_the_python_path_bit_for_bit(fmu, case):
    python, out_python = transcript(fmu, case, native=False)
    native, out_native = transcript(fmu, case, native=True)
    steps = [x for x in python if x.startswith("t=")]
    assert len(steps) == 240 and len(set(steps)) > 200        # the run moved
    # the stopTime 0.02 s comes before the last 25 steps
    refused = [x for x in python if "failed" in x]
    # the NaN input, the step from the wrong time, the steps past the stop time
    assert any(x.startswith("setReal failed") for x in refused), refused
    assert any(x.startswith("doStep failed") for x in refused), refused
    assert native == python
    # the messages the FMU logs (fmpy prints them): the same, except the step count
    count = [x for x in out_native.splitlines() if "taken by the native step" in x]
    assert len(count) == 1, out_native[-2000:]
    taken, total = (int(v) for v in count[0].split("communication steps")[0].split()[-3::2])
    # Python takes the first step, the first of each new (interval, last bits of its end) and
    # the step after each call that only Python serves (state, speed, refused values, reads of
    # parameters): 29 of the 215 completed steps here
    assert total == len([x for x in python if x == "doStep ok"]) and taken >= 0.8 * total, count
    assert "0 of" in next(x for x in out_python.splitlines() if "taken by the native" in x)
    strip = lambda text: [x for x in text.splitlines()          # noqa: E731
                          if not x.startswith("TRANSCRIPT ") and "taken by the native" not in x]
    assert strip(out_native) == strip(out_python)


@pytest.mark.parametrize("restore", [False, True])
def test_a_logged_run_logs_the_same_points_and_replays(fmu, tmp_path, restore):
    """With log_path set the lane keeps its points for the log, which takes them in blocks:
    the log holds the same inputs, outputs, states, counters and events as the Python path's,
    bit for bit (only the wall times differ), and replays bit for bit (the run without the
    state restore: a log whose time goes back is not one trajectory and is not replayed)."""
    from gearbox.io.log_reader import read_log
    from gearbox.io.recorder import TOPIC_SOLVER_STATS
    from gearbox.io.replay import replay
    logs = {}
    for native in (False, True):
        logs[native] = tmp_path / f"run_{native}.mcap"
        lines, out = transcript(fmu, "I", native, logs[native], restore=restore)
        count = next(x for x in out.splitlines() if "taken by the native step" in x)
        taken = int(count.split("communication steps")[0].split()[-3])
        assert (taken > 150) == native, count
    runs = {native: read_log(path) for native, path in logs.items()}
    a, b = runs[False], runs[True]
    assert a.status == b.status
    for topic in ("/gear/inputs", "/gear/outputs", "/gear/state"):
        ta, tb = a.topics[topic], b.topics[topic]
        assert ta.field_names == tb.field_names
        for name in ta.field_names:
            assert np.array_equal(ta.column(name), tb.column(name), equal_nan=True), \
                (topic, name)
    sa, sb = a.topics[TOPIC_SOLVER_STATS], b.topics[TOPIC_SOLVER_STATS]
    for name in sa.field_names:
        if "wall" not in name:
            assert np.array_equal(sa.column(name), sb.column(name)), name
    assert [(e.level, e.message) for e in a.events] == [(e.level, e.message) for e in b.events]
    assert len(a.topics["/gear/state"].column("t")) > 180
    if restore:
        assert any("time went back" in e.message for e in b.events)
        return
    report = replay(logs[True])
    assert report.bit_identical, report.format()


IDLE = PRELUDE + r"""
log, n = sys.argv[2], int(sys.argv[3])
s.setReal([vr["speed"]], [30.0])
s.setString([vr["log_path"]], [log])
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
for k in range(n):
    s.setReal([vr["pinion.torque"]], [0.001 * k])
    s.doStep(k * 1e-4, 1e-4)
time.sleep(2.6)          # the host idles past two flush deadlines (1 s) ...
os._exit(0)              # ... and dies without fmi2Terminate or fmi2FreeInstance
"""


def test_points_of_an_idle_host_reach_the_log_within_the_flush_interval(fmu, tmp_path):
    """The run log's flush thread takes the lane's points at its deadlines, as it writes the
    points of the Python path: a host that stops calling and then dies loses none of them."""
    from gearbox.io.log_reader import read_log
    from gearbox.io.log_salvage import recover
    log, fixed = tmp_path / "idle.mcap", tmp_path / "recovered.mcap"
    run_child(IDLE, fmu, log, 150)
    recover(log, fixed)
    state = read_log(fixed).topics["/gear/state"]
    assert len(state.column("t")) == 151                   # the initial point and every step
    assert state.column("t")[-1] == pytest.approx(0.015, abs=1e-12)


RANDOM = PRELUDE + r"""
rng = random.Random(int(sys.argv[2]))
real = [v.valueReference for v in md.modelVariables if v.type == "Real"]
inputs = [vr["pinion.torque"], vr["gear.torque"], vr["mesh.ste"]]
scale = [0.05, 0.05, 1e-6]                     # N m, N m, m
def call(name, *args):
    try:
        r = getattr(s, name)(*args)
        lines.append(f"{name} ok " + ("" if not isinstance(r, list) else
                                      " ".join(float(x).hex() for x in r)))
        return r
    except Exception as exc:
        lines.append(f"{name} failed {exc}")
s.setReal([vr["speed"]], [30.0])
s.setString([vr["case"]], [rng.choice(["I", "IV"])])
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
t, states = 0.0, []
for k in range(400):
    r = rng.random()
    if r < 0.3:
        which = rng.sample(range(3), rng.randint(1, 3))
        call("setReal", [inputs[i] for i in which],
             [rng.uniform(-1, 1) * scale[i] for i in which])
    elif r < 0.33:
        call("setReal", [rng.choice(inputs)], [rng.choice([math.nan, math.inf])])
    elif r < 0.36:
        call("setReal", [vr["speed"]], [rng.choice([30.0, 30.0, 31.5])])
    elif r < 0.40:
        call("getReal", rng.sample(real, rng.randint(1, 8)))
    elif r < 0.42:
        states.append((call("getFMUstate"), t))
    elif r < 0.44 and states:
        state, when = rng.choice(states)
        call("setFMUstate", state)
        if lines[-1].startswith("setFMUstate ok"):
            t = when
    elif r < 0.45:
        call("doStep", t + rng.choice([1e-3, -1e-4]), 1e-4)
    h = rng.choice([1e-4, 1e-4, 1e-4, 2e-4, 0.5e-4])
    call("doStep", t, h)
    if lines[-1].startswith("doStep ok"):
        t += h
    call("getReal", outputs)
call("terminate")
print("TRANSCRIPT " + json.dumps(lines))
"""


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_call_sequences_equal_the_python_path(fmu, seed):
    """Random sequences of the calls a host makes (inputs, refused values, speed changes,
    reads of any Real, states saved and restored, steps of several sizes and from the wrong
    time): the same transcript, every value and status, with and without the native step."""
    out = {}
    for native in (False, True):
        out[native], stdout = run_child(RANDOM, fmu, seed, native=native)
        assert sum(x.startswith("doStep ok") for x in out[native]) > 300
        if native:
            # both paths in turn: the lane takes most steps, Python those after its calls
            count = next(x for x in stdout.splitlines() if "taken by the native" in x)
            taken, total = (int(v) for v in count.split("communication steps")[0].split()[-3::2])
            assert total / 2 < taken < total, count
    assert out[True] == out[False]
