"""Accuracy-driven harmonic sets (gearbox.solve.converged) against exact periodic solutions.

The reference is the periodic solution over the whole common period (34 pinion revolutions,
918 mesh cycles) by shooting with the exponential-collocation sub-step maps
(gearbox.solve.collocation_shooting), itself checked here against the DOP853 shooting of
gearbox.solve.shooting.periodic_solution where that is affordable, and against its own
half-step result at every point.
"""
import numpy as np
import pytest

from gearbox.core.errors import SpecError
from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings, build
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.collocation_shooting import CollocationShooting
from gearbox.solve.converged import DEFAULT_TOLERANCE, ESTIMATE_FACTOR, ConvergedSets, converged_rms
from gearbox.solve.harmonic_sets import HarmonicSet, paper_harmonic_set
from gearbox.solve.shooting import periodic_solution
from gearbox.solve.speed_map import speed_map

DOF = "pinion.y"


@pytest.fixture(scope="module")
def config1():
    return load("examples/config1.toml")


def _error(waveform, H, q):
    """r.m.s. of (harmonic balance - reference) relative to the reference's dynamic r.m.s."""
    c = waveform.coefficients()[0]
    n = c.size
    k = np.fft.fftfreq(n, 1.0 / n).round().astype(np.int64)
    d = c.copy()
    d[np.mod(H.two_sided(), n)] -= q
    dyn = k != 0
    return float(np.sqrt(np.sum(np.abs(d[dyn]) ** 2) / np.sum(np.abs(c[dyn]) ** 2)))


def test_family_validation(config1):
    sy = build(config1, ModelSettings(case="III"))
    fam = ConvergedSets.for_train(config1, sy)
    assert all(np.all(np.isin(a.orders, b.orders)) for a, b in zip(fam.sets, fam.sets[1:]))
    with pytest.raises(SpecError, match="tolerance"):
        ConvergedSets(fam.sets, tolerance=0.0)
    with pytest.raises(SpecError, match="previous"):
        ConvergedSets((HarmonicSet.from_orders([0, 5]), HarmonicSet.from_orders([0, 6])))


def test_reference_agrees_with_dop853_shooting(config1):
    """The collocation shooting reference equals DOP853 shooting over one mesh-periodic period
    (case I, cheap): 4e-8 of the r.m.s. at 1 rad per sub-step, 5e-10 at 0.5 rad (order 6).
    Over the full period of case IV at 660 Hz the two agree to 6e-11 (docs/forced_response.md;
    DOP853 takes minutes there)."""
    sy = build(config1, ModelSettings(case="I"))
    f = 120.0
    P = sy.period_revs / f / 918
    ref = periodic_solution(sy, f, period=P, rtol=1e-11)
    errors = []
    for step in (1.0, 0.5):
        w = CollocationShooting(sy, max_phase_step=step).periodic_response(f, P, [DOF])
        q = ref.time_history(w.t)[sy.dof_names.index(DOF)]
        errors.append(np.sqrt(np.mean((w.q[0] - q) ** 2)) / np.std(q))
    assert errors[0] < 1e-7 and errors[1] < 2e-9 and errors[1] < errors[0] / 16


def test_default_map_is_accuracy_driven(config1):
    s = ModelSettings(case="II")
    r = speed_map(config1, s, np.linspace(5, 1800, 30), DOF, stability=False)
    assert r.accuracy["tolerance"] == DEFAULT_TOLERANCE
    assert r.accuracy["unconverged"] == 0 and np.all(r.error_estimate <= DEFAULT_TOLERANCE)
    fixed = speed_map(config1, s, r.speeds_hz, DOF, mesh_harmonics=4, stability=False)
    assert fixed.accuracy is None and len(fixed.harmonic_sets) == 1
    # the converged map agrees with the paper set within its errors where both are accurate
    assert np.allclose(r.rms_of(DOF), fixed.rms_of(DOF), rtol=0.05)


# the speeds of the table; case III at 24 and 120 Hz as well
CASES = [("III", f) for f in (8.14, 24.0, 30.0, 120.0, 660.0)] + \
        [("IV", f) for f in (8.14, 24.0, 30.0, 120.0, 660.0)] + \
        [("I", 53.5), ("II", 8.14), ("II", 660.0)]


@pytest.mark.slow
@pytest.mark.parametrize("case, speed", CASES)
def test_estimate_bounds_true_error(config1, case, speed):
    """At the chosen set the true waveform error (against the exact periodic solution over the
    full period) is <= ESTIMATE_FACTOR * estimate <= ESTIMATE_FACTOR * tolerance."""
    sy = build(config1, ModelSettings(case=case))
    fam = ConvergedSets.for_train(config1, sy)
    i = sy.dof_names.index(DOF)
    prep = hb.prepare(sy)
    rms, idx, est, ok = converged_rms(sy, np.array([speed]), fam, [i], prep=prep)
    P = sy.period_revs / speed
    w = CollocationShooting(sy).periodic_response(speed, P, [DOF])
    w_fine = CollocationShooting(sy, max_phase_step=0.5).periodic_response(speed, P, [DOF])
    H = fam.sets[int(idx[0])]
    q = hb.response_coefficients(prep, sy.period_revs, np.array([speed]), H, [i])[0, 0]
    assert ok[0] and est[0] <= fam.tolerance
    true = _error(w_fine, H, q)
    # the reference's own error: the step-1 rad and 0.5 rad results differ by about the
    # coarse one's error, and the fine one is 2^6 better (order 6); 1/8 of it is a safe bound
    uncertainty = abs(_error(w, H, q) - true) / 8
    assert uncertainty < 0.1 * fam.tolerance                   # good enough to judge 1e-3
    # the bound, above the rounding floor of the comparison (1e-9 of the r.m.s.)
    assert true <= ESTIMATE_FACTOR * est[0] + uncertainty + 1e-9
    # the paper's fixed (4, 4) set is not enough at the headline speeds: the map would be wrong
    if speed == 8.14 and case in ("III", "IV"):
        H44 = paper_harmonic_set(config1, 4, 4, system=sy, include_excitation=True)
        q44 = hb.response_coefficients(prep, sy.period_revs, np.array([speed]), H44, [i])[0, 0]
        assert _error(w_fine, H44, q44) > 10 * DEFAULT_TOLERANCE
