"""Stepper.advance with the same StepInputs object: a read-only view of a mutable base array
changes under the stepper; it must see the new torque (and reject a NaN), never keep stale
inputs."""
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
