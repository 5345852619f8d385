"""Craig-Bampton reduction of trains with shaft nodes for the time-varying solvers.

References: the full model with shaft nodes (its eigenvalues), the reduction with every
fixed-interface mode kept (an exact change of basis: the same harmonic-balance answer as the
unreduced coordinates would give), and the exact static condensation (no shaft mode kept).
"""
from pathlib import Path

import numpy as np
import pytest

from gearbox.core.fourier import FourierSeries
from gearbox.io.description_file import load
from gearbox.model.assembly import mesh_base_orders
from gearbox.model.reduction import build_reduced_system, craig_bampton, truncation_error
from gearbox.model.rotor import rotor_split
from gearbox.solve.harmonic_balance import response_rms

EXAMPLE = Path(__file__).parents[1] / "examples" / "spur_pair_shafts.toml"


@pytest.fixture(scope="module")
def tx():
    return load(EXAMPLE)


def test_all_modes_kept_is_exact(tx):
    err = truncation_error(tx, np.inf, up_to_hz=20000.0)
    assert err["reduced_dof"] == err["full_dof"] and err["max"] < 1e-9


def test_no_mode_kept_is_the_static_condensation(tx):
    red = craig_bampton(tx, 0.0)
    assert red.n_dof == 12 and red.dof_names[:2] == ("pinion.x", "pinion.y")
    K = red.rotor.K_support
    b = np.concatenate([red.rotor.gear_dofs[g] for g in ("pinion", "gear")])
    i = np.setdiff1d(np.arange(K.shape[0]), b)
    Kc = K[np.ix_(b, b)] - K[np.ix_(b, i)] @ np.linalg.solve(K[np.ix_(i, i)], K[np.ix_(i, b)])
    assert np.allclose(red.K_support, Kc, rtol=1e-9, atol=1e-9 * np.abs(Kc).max())


def test_default_cutoff_truncation_error(tx):
    """Default cut-off 20 kHz: modes below 2.5 kHz within 2e-5, below 10 kHz within 1e-3, and
    every reduced frequency above the full one (Rayleigh-Ritz)."""
    assert truncation_error(tx, up_to_hz=2500.0)["max"] < 2e-5
    assert truncation_error(tx, up_to_hz=10000.0)["max"] < 1e-3
    red = craig_bampton(tx)
    full = np.sqrt(rotor_split(red.rotor.M, red.rotor.K).omega2)
    ours = np.sqrt(rotor_split(red.M, red.K_support + red.K_mesh).omega2)
    assert np.all(ours >= full[:ours.size] * (1 - 1e-9))


def _mesh_functions(tx, variation=0.3):
    base = mesh_base_orders(tx)["mesh"]
    N, k = base["period_revs"], base["mesh"]
    m = tx.meshes[0]
    G = FourierSeries.from_cosines([(k, variation * m.contact_length, 0.0)], N,
                                   mean=m.contact_length)
    e = FourierSeries.from_cosines([(k, 1e-6, 0.0), (2 * k, 3e-7, 0.5)], N)
    return {m.name: (G, FourierSeries.constant(0.0, N), e)}, [k, 2 * k, 3 * k, 4 * k]


@pytest.mark.parametrize("model", ["LTI", "LTV"])
def test_harmonic_balance_on_the_reduced_system(tx, model):
    """Gear responses of the default reduction against the exact change of basis (all shaft
    modes kept), mesh frequencies up to 4 x 3 kHz: within 1e-3."""
    mf, H = _mesh_functions(tx)
    speeds = np.array([20.0, 60.0, 100.0])          # input Hz: mesh 540 - 2700 Hz
    red = build_reduced_system(tx, mf)
    exact = build_reduced_system(tx, mf, cutoff_hz=np.inf)
    assert red.n_dof == 36 and exact.n_dof == 252
    for dof in ("pinion.theta_z", "gear.y"):
        a = response_rms(red, speeds, H, dof, model=model, tolerance=None)
        b = response_rms(exact, speeds, H, dof, model=model, tolerance=None)
        assert np.all(np.isfinite(a)) and np.all(a > 0)
        assert np.allclose(a, b, rtol=1e-3), (dof, a, b)


def test_stepper_follows_the_steady_state_on_the_reduced_system(tx):
    """The exponential stepper started on the harmonic-balance steady state of the reduced LTV
    system stays on it (two methods on the same reduced equations)."""
    from gearbox.solve.harmonic_balance import solve
    from gearbox.transient.methods import create_stepper
    from gearbox.transient.step_io import StepInputs
    mf, H = _mesh_functions(tx)
    system = build_reduced_system(tx, mf)
    speed = 40.0
    st = solve(system, speed, H)
    _, q0 = st.time_history(np.array([0.0]))
    _, v0 = st.time_history(np.array([0.0]), derivative=1)
    stepper = create_stepper(system, "fast", q0=q0[:, 0], qdot0=v0[:, 0])
    times = np.linspace(st.period / 300, st.period / 10, 30)
    i = system.dof_index("gear.y")
    x = []
    for t in times:
        stepper.advance(t, StepInputs(speed))
        x.append(stepper.q[i])
    _, q = st.time_history(times)
    assert np.sqrt(np.mean((np.array(x) - q[i]) ** 2)) <= 1e-3 * st.rms("gear.y")
