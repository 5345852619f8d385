"""Stepper.advance with the same StepInputs object: a read-only view of a mutable base array
changes under the stepper; it must see the new torque (and reject a NaN), never keep stale
inputs. The per-call shortcuts of a host's usual call give the full path's bits and still refuse
bad targets."""
from dataclasses import fields

import numpy as np
import pytest
from stepper_cases import gear_pair

from gearbox.core.errors import SpecError
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs


@pytest.mark.parametrize("method", ["fast", "rk45"])
def test_read_only_view_of_a_changing_base_is_seen(method):
    system = gear_pair()
    n = len(system.gear_names)
    base = np.zeros(n)
    view = base[:]
    view.flags.writeable = False                  # read-only, but its base is not
    inputs = StepInputs(30.0, torque=view)
    a = create_stepper(system, method)
    b = create_stepper(system, method)
    dt = 1e-4
    for k in range(1, 6):
        a.advance(k * dt, inputs)
        b.advance(k * dt, StepInputs(30.0, torque=base.copy()))
    base[0] = 50.0                                # the host changes its buffer in place
    for k in range(6, 12):
        a.advance(k * dt, inputs)
        b.advance(k * dt, StepInputs(30.0, torque=base.copy()))
    assert np.array_equal(a.q, b.q)               # same torque seen, step by step
    assert np.abs(a.q).max() > 0
    base[0] = np.nan
    with pytest.raises(SpecError, match="inputs.torque: must be finite"):
        a.advance(12 * dt, inputs)


def _kernels():
    from gearbox.transient import ckernel
    return ["numpy", "c"] if ckernel.load() is not None else ["numpy"]


@pytest.mark.parametrize("kernel", _kernels())
def test_per_call_shortcuts_give_the_full_paths_bits(kernel):
    """A host's usual call (a float target, the same inputs object, a fixed step and speed)
    skips the input check and the interval set-up it did before; a stepper made to take the
    full path every step (a fresh inputs object, a numpy target, its per-interval memo
    emptied, the kernel's buffer written afresh) must give the same states and outputs, bit
    for bit, over steps whose dt comes in several last-bit variants, a speed change and a
    step-size change."""
    system = gear_pair(damping=1e-4)
    a = create_stepper(system, "fast", kernel=kernel)
    b = create_stepper(system, "fast", kernel=kernel)
    held = {30.0: StepInputs(30.0, torque=np.array([0.5, -0.5]), ste=np.array([1e-7])),
            31.5: StepInputs(31.5, torque=np.array([0.5, -0.5]), ste=np.array([1e-7]))}
    t, dt = 0.0, 1e-4
    for k in range(300):
        if k == 200:
            dt = 5e-5                               # a new step size
        speed = 30.0 if k < 120 else 31.5           # a new speed
        t_next = t + dt
        a.advance(t_next, held[speed])
        b._hot.clear()                              # no memo of earlier intervals
        for maps in b._cache.values():              # the kernel's buffer written afresh
            if getattr(maps, "kernel", None) is not None:
                maps.kernel._last_x = None
        b.advance(np.float64(t_next), StepInputs(speed, torque=np.array([0.5, -0.5]),
                                                 ste=np.array([1e-7])))
        oa, ob = a.outputs(), b.outputs()
        assert a.point.x.tobytes() == b.point.x.tobytes(), k
        assert a.point.mesh_values == b.point.mesh_values, k
        assert (oa.t, oa.theta, oa.speed_hz) == (ob.t, ob.theta, ob.speed_hz)
        for name in ("displacement", "velocity", "transmission_error", "mesh_force"):
            assert getattr(oa, name).tobytes() == getattr(ob, name).tobytes(), (k, name)
            assert not getattr(oa, name).flags.writeable
        t = t_next
    assert a.steps == b.steps and a.rhs_evaluations == b.rhs_evaluations
    # the outputs object as its dataclass makes it: its fields and nothing else
    assert type(oa) is type(ob) and list(vars(oa)) == [f.name for f in fields(oa)]


@pytest.mark.parametrize("target, rule", [
    (float("inf"), "t_target: must be a finite number"),
    (float("nan"), "t_target: must be a finite number"),
    (None, "t_target: must be greater than the current time"),
])
def test_shortcut_still_refuses_a_bad_target(target, rule):
    """After many usual calls with the same inputs object, a bad target is still refused with
    its field and rule, and the state stays where it was."""
    system = gear_pair()
    st = create_stepper(system, "fast")
    inputs = StepInputs(30.0)
    for k in range(1, 20):
        st.advance(k * 1e-4, inputs)
    x, t = st.point.x.tobytes(), st.t
    with pytest.raises(SpecError, match=rule):
        st.advance(t if target is None else target, inputs)
    assert st.point.x.tobytes() == x and st.t == t and st.status == "ready"
    st.advance(t + 1e-4, inputs)                     # and steps on afterwards
