"""Cross-method tier on configuration 1: harmonic balance against time integration, the
paper's harmonic-set comparison at 30 Hz, and Floquet stability against divergence of a time
integration. References: Vinayak et al. (1995) §5.3 (Figs. 10-13), docs/model.md §5."""
import numpy as np
import pytest
from conftest import follow

from gearbox.core.errors import SolverError
from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings, build
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.harmonic_sets import paper_harmonic_set
from gearbox.solve.shooting import minimal_period
from gearbox.solve.stability import FloquetScanner
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs

DOF = "pinion.y"


@pytest.fixture(scope="module")
def tx():
    return load("config1")


def test_rk45_started_from_harmonic_balance_stays_on_it(tx):
    """Case I at 30 Hz (c_d = 1e-4 as the paper's Figs. 10-13): RK45 from the HB state over
    three mesh cycles stays on the HB solution."""
    system = build(tx, ModelSettings(case="I", damping=1e-4))
    H = paper_harmonic_set(tx, 8, 0, system=system)
    st = hb.solve(system, 30.0, H)
    P = minimal_period(system, 30.0)
    times = np.linspace(P / 50, 3 * P, 150)
    q = follow(system, st, "rk45", times, rtol=1e-10)
    _, ref = st.time_history(times)
    i = system.dof_index(DOF)
    assert np.sqrt(np.mean((q[i] - ref[i]) ** 2)) <= 1e-5 * st.rms(DOF)


def test_larger_harmonic_set_closes_the_gap_at_30hz(tx):
    """§5.3: n_s = 2, n_m = 2 against n_s = 4, n_m = 3 at 30 Hz; the larger set is closer to
    the exact periodic response (case II: STE with shaft orders and sidebands). The reference
    is a large set checked against an independent time integration over the whole period."""
    system = build(tx, ModelSettings(case="II", damping=1e-4))
    ref = hb.solve(system, 30.0, paper_harmonic_set(tx, 6, 6, system=system))
    T = ref.period
    times = np.linspace(T / 400, T, 400)
    q = follow(system, ref, "fast", times)
    i = system.dof_index(DOF)
    _, q_ref = ref.time_history(times)
    assert np.sqrt(np.mean((q[i] - q_ref[i]) ** 2)) <= 1e-4 * ref.rms(DOF)

    def gap(n_m, n_s):
        st = hb.solve(system, 30.0, paper_harmonic_set(tx, n_m, n_s, system=system))
        _, x = st.time_history(times)
        return np.sqrt(np.mean((x[i] - q_ref[i]) ** 2)) / ref.rms(DOF)

    small, large = gap(2, 2), gap(3, 4)
    assert large < 0.5 * small, (small, large)
    assert small > 1e-3     # the paper's visible discrepancy of Figs. 10-11


@pytest.mark.parametrize("speed", [30.0, 48.5, 49.0])
def test_collocation_floquet_equals_shooting(tx, speed):
    system = build(tx, ModelSettings(case="I"))
    a = FloquetScanner(system, "collocation").max_multiplier(speed)
    b = FloquetScanner(system, "shooting").max_multiplier(speed)
    assert abs(a - b) <= 1e-7


def growth(system, speed, duration):
    """r.m.s. of the mesh deflection in the last tenth over the first tenth (after 1/10)."""
    stepper = create_stepper(system, "fast", q0=np.full(system.n_dof, 1e-9))
    n = 200
    W = system.meshes[0].W[0]
    x = []
    try:
        for t in np.linspace(duration / n, duration, n):
            stepper.advance(t, StepInputs(speed))
            x.append(W @ stepper.q)
    except SolverError:
        return np.inf
    x = np.array(x)
    return np.sqrt(np.mean(x[-20:] ** 2)) / np.sqrt(np.mean(x[20:40] ** 2))


def test_flagged_instability_diverges_in_time_integration(tx):
    """Where |mu| > 1 (27 f_s ~ 2 f_n2, c_d = 1e-5) the time integration grows without bound;
    just outside the flagged zone it does not."""
    system = build(tx, ModelSettings(case="I"))
    scan = FloquetScanner(system)
    inside, outside = 48.5, 45.0
    mu_in, mu_out = scan.max_multiplier(inside), scan.max_multiplier(outside)
    assert mu_in > 1.01 and mu_out <= 1.0 + 1e-6
    assert growth(system, inside, 0.25) > 100.0
    assert growth(system, outside, 0.25) < 3.0
