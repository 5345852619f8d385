"""Shared builders of small transmissions for the tests (plain dicts, as a TOML file would be)."""
import copy

import numpy as np
import pytest

from gearbox.core.threads import limited_blas_threads
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs


@pytest.fixture(autouse=True, scope="session")
def _one_blas_thread():
    """The whole suite under the library's BLAS thread limit (GEARBOX_BLAS_THREADS, default 1):
    scripts in tests call numerics outside the library's own limited entry points too."""
    with limited_blas_threads():
        yield


def pair_dict(*, helix=0.0, pressure=20.0, offset=0.0, a=0.1, b=0.1, shaft_d=0.03,
              bearing=(1e9, 1e9, 1e9), model="fe", K=1e9, gamma=0.02, teeth=(27, 34),
              module=0.002, width=0.02, damping=1e-5):
    """A two-gear pair on two shafts, each gear at distance a from bearing 1 and b from bearing 2."""
    def shaft(name, gear):
        return {"name": name, "length": a + b, "outer_diameter": shaft_d, "model": model,
                "gears": [{"gear": gear, "position": a}],
                "bearings": [{"position": 0.0, "stiffness": list(bearing)},
                             {"position": a + b, "stiffness": list(bearing)}]}
    return {
        "name": "pair",
        "gears": [{"name": "pinion", "teeth": teeth[0], "module": module, "face_width": width,
                   "helix_angle_deg": helix, "pressure_angle_deg": pressure},
                  {"name": "wheel", "teeth": teeth[1], "module": module, "face_width": width,
                   "helix_angle_deg": -helix, "pressure_angle_deg": pressure}],
        "shafts": [shaft("s1", "pinion"), shaft("s2", "wheel")],
        "meshes": [{"name": "m", "gears": ["pinion", "wheel"], "angle_deg": 30.0,
                    "stiffness_per_length": K, "contact_length": gamma, "offset": offset,
                    "damping": damping}],
    }


@pytest.fixture
def pair():
    return copy.deepcopy(pair_dict())


def follow(system, st, method, times, **opts):
    """q (n_dof, n_t) of a time stepper started on a steady state ``st`` (its state at t = 0)
    and advanced at its speed through ``times`` [s]."""
    _, q0 = st.time_history(np.array([0.0]))
    _, v0 = st.time_history(np.array([0.0]), derivative=1)
    stepper = create_stepper(system, method, q0=q0[:, 0], qdot0=v0[:, 0], **opts)
    out = []
    for t in times:
        stepper.advance(t, StepInputs(st.speed_hz))
        out.append(stepper.q.copy())
    return np.array(out).T
