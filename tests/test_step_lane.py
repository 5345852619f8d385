"""The fast stepper's communication step in C (gearbox/transient/step_lane.py), in-process.

Reference: the stepper itself, Stepper.advance + outputs() from the same point with the same
inputs. A lane armed from a stepper and driven through its C entry points (as the FMU's native
layer drives it) must give the same states, outputs and counters bit for bit, over runs with a
torque changed every step, an STE changed every few steps and communication steps of several
sizes, on trains of every kind (spur pair, case IV with its pointwise contact functions, a
helical pair, two meshes on a shared shaft, Timoshenko shafts with the gyroscopic term and
modal coordinates); and every call it must refuse it refuses without changing a byte.
"""
import ctypes
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from gearbox.io.description_file import load, parse_text
from gearbox.model import settings as gm
from gearbox.transient import ckernel
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs
from gearbox.transient.step_lane import StepLane

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

pytestmark = pytest.mark.skipif(ckernel.load() is None,
                                reason=f"no compiled kernel: {ckernel.failure()}")
IN0 = 1000                                  # value references of the inputs: IN0 + i


def example(name, **settings):
    return gm.build(load(ROOT / "examples" / name), gm.ModelSettings(**settings))


def helical():
    text = (ROOT / "examples" / "helical_pair.toml").read_text()
    return gm.build(parse_text(text, "helical", str(ROOT / "examples")), gm.ModelSettings())


SYSTEMS = {
    "config1-I": lambda: example("config1.toml", case="I"),
    "config1-IV": lambda: example("config1.toml", case="IV"),
    "config3 (two meshes)": lambda: example("config3.toml"),
    "helical": helical,
    "timoshenko, gyroscopic": lambda: example("spur_pair_shafts.toml", gyroscopic=True),
}


def outputs_of(st):
    """The FMU's outputs from the stepper (fmu_src/gearbox_fmu.py, _update_outputs)."""
    o, g = st.outputs(), 6 * st.n_gears
    out = [o.theta, *o.displacement[:g].tolist(), *o.velocity[:g].tolist()]
    for pair in zip(o.transmission_error.tolist(), o.mesh_force.tolist()):
        out += pair
    return out


def make_lane(st, **limits):
    g, nm = st.n_gears, st.n_mesh
    n_out = 1 + 12 * g + 2 * nm
    slots = {k: k for k in range(n_out)}
    slots.update({IN0 + i: -2 - i for i in range(1 + g + nm)})
    return StepLane(st, slots, 6 * g, n_out, **limits), n_out


def call_set(lane, vrs, values):
    v = (ctypes.c_uint * len(vrs))(*vrs)
    x = (ctypes.c_double * len(values))(*values)
    return lane.lib.gbx_lane_set(lane.address, v, len(vrs), x)


def call_get(lane, vrs):
    v = (ctypes.c_uint * len(vrs))(*vrs)
    x = (ctypes.c_double * len(vrs))()
    return lane.lib.gbx_lane_get(lane.address, v, len(vrs), x), list(x)


def inputs_of(speed, torque, ste):
    t, e = np.array(torque, dtype=float), np.array(ste, dtype=float)
    t.flags.writeable = e.flags.writeable = False
    return StepInputs(speed, t, e)


@pytest.mark.parametrize("ramp", [False, True], ids=["constant speed", "run-up"])
@pytest.mark.parametrize("name", list(SYSTEMS))
def test_lane_steps_are_the_steppers_bit_for_bit(name, ramp):
    """The run-up sets a new speed every step (30 -> 105 Hz): without a gyroscopic term the
    lane takes it (the sub-step count from the speed, matrices per interval); with one the
    matrices depend on the speed, so every step goes through Python."""
    system = SYSTEMS[name]()
    speed = 30.0
    ref = create_stepper(system, "fast", kernel="c")
    st = create_stepper(system, "fast", kernel="c")
    g, nm = ref.n_gears, ref.n_mesh
    lane, n_out = make_lane(st)
    torque, ste = [0.0] * g, [0.0] * nm
    sizes = [1e-4, 2e-4, 0.5e-4]
    t, armed, by_lane = 0.0, False, 0
    for k in range(150):
        h = sizes[k % 3] if k < 60 else 1e-4
        if ramp:
            speed = 30.0 + 0.5 * k
        torque[0] = 0.02 * math.sin(0.7 * k)
        if k % 4 == 0:
            ste[-1] = 2e-7 * math.cos(k)
        ref.advance(t + h, inputs_of(speed, torque, ste))
        expected = outputs_of(ref)
        vrs = [IN0 + 1] + ([IN0 + 1 + g + nm - 1] if k % 4 == 0 else [])
        values = [torque[0]] + ([ste[-1]] if k % 4 == 0 else [])
        if ramp:
            vrs, values = [IN0] + vrs, [speed] + values
        served = armed and call_set(lane, vrs, values) == 0
        served = served and lane.lib.gbx_lane_step(lane.address, t, h) == 0
        if served:
            by_lane += 1
            ok, got = call_get(lane, list(range(n_out)))
            assert ok == 0
        else:
            # what the FMU does: Python takes the lane's point, steps, arms the lane again
            point = lane.pull()
            if point is not None:
                st.adopt(point, inputs_of(*point.held[:1], point.held[1:1 + g],
                                          point.held[1 + g:]))
            st.advance(t + h, inputs_of(speed, torque, ste))
            got = outputs_of(st)
            armed = lane.arm(speed, torque, ste, got)
        assert got == expected, (name, k)
        t += h
    if ramp and st.speed_key(speed) is not None:
        assert by_lane == 0
        return
    assert by_lane >= 100, by_lane
    point = lane.pull()
    st.adopt(point, inputs_of(point.held[0], point.held[1:1 + g], point.held[1 + g:]))
    a, b = ref.get_state(), st.get_state()
    assert (a.t, a.theta, a.steps, a.rhs_evaluations, a.internal) == \
        (b.t, b.theta, b.steps, b.rhs_evaluations, b.internal)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.qdot, b.qdot)
    assert np.array_equal(a.inputs.torque, b.inputs.torque)
    assert np.array_equal(a.inputs.ste, b.inputs.ste)
    assert outputs_of(st) == outputs_of(ref)


def lane_bytes(lane):
    """Everything of the lane but scratch (the kernel call's argument header in io)."""
    return (bytes(lane.struct), lane._io[lane._i_x:].tobytes(), lane._out.tobytes(),
            lane._inputs.tobytes(), lane._held.tobytes())


def test_refused_calls_change_nothing():
    system = SYSTEMS["config1-I"]()
    st = create_stepper(system, "fast", kernel="c")
    lane, n_out = make_lane(st, speed_max=40.0)
    # steps of a binary fraction: the interval from 5 H to 6 H is the one from 4 H to 5 H
    # (the same length, the same last bits of the end time), which the stepper has taken
    H = 2.0 ** -13
    for k in range(1, 6):
        st.advance(k * H, inputs_of(30.0, [0.0, 0.0], [0.0]))
    assert lane.arm(30.0, [0.0, 0.0], [0.0], outputs_of(st))
    step = lambda t, h: lane.lib.gbx_lane_step(lane.address, t, h)   # noqa: E731
    before = lane_bytes(lane)
    for t, h in [(5 * H, math.nan), (5 * H, 0.0), (5 * H, -H), (math.inf, H),
                 (5 * H + 1e-6, H),            # not the lane's time
                 (5 * H, 3 * H)]:              # an interval the stepper has no matrices for
        assert step(t, h) == 1, (t, h)
        assert lane_bytes(lane) == before, (t, h)
    for vrs, values in [([IN0], [41.0]),                      # beyond the speed limit
                        ([IN0], [math.nan]),
                        ([IN0 + 1], [math.nan]), ([IN0 + 1], [math.inf]),
                        ([IN0 + 1, IN0 + 3], [0.1, math.nan]),  # all or nothing
                        ([0], [1.0]),                         # an output
                        ([IN0 + 99], [1.0]), ([10 ** 6], [1.0])]:
        assert call_set(lane, vrs, values) == 1, vrs
        assert lane_bytes(lane) == before, vrs
    assert call_get(lane, [0, IN0 + 99])[0] == 1
    assert call_get(lane, [10 ** 6])[0] == 1
    # the divergence guard: the step is made, found beyond the limit and undone
    lane.struct.max_deflection = 1e-30
    before = lane_bytes(lane)
    assert step(5 * H, H) == 1
    assert lane_bytes(lane) == before
    lane.struct.max_deflection = st.options["max_mesh_deflection"]
    assert step(5 * H, H) == 0 and lane.struct.t == 6 * H
    assert call_get(lane, [IN0, IN0 + 1]) == (0, [30.0, 0.0])
    # a new speed within the limit is taken; with a gyroscopic term it is not
    assert call_set(lane, [IN0], [35.0]) == 0
    gyro = create_stepper(SYSTEMS["timoshenko, gyroscopic"](), "fast", kernel="c")
    glane = make_lane(gyro)[0]
    gyro.advance(H, inputs_of(30.0, [0.0, 0.0], [0.0]))
    assert glane.arm(30.0, [0.0, 0.0], [0.0], outputs_of(gyro))
    assert call_set(glane, [IN0], [35.0]) == 1 and call_set(glane, [IN0], [30.0]) == 0
