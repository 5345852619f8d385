"""The spill-over guard of accuracy-driven harmonic sets (gearbox.solve.converged) against exact
periodic solutions.

Two nested sets that miss the same orders can agree closely while both are off: at 1.35-3 Hz
in configuration 1, case III, the n_m = n_s = 2 and 4 sets agree to 3e-6-1e-5 while the high
mesh harmonics that reach the first natural frequency are missing from both. The guard adds
the first-order response outside the accepted set (gearbox.solve.galerkin.spill_over) to the
estimate. The reference is the exact periodic solution over the full period by collocation
shooting at half-radian sub-steps (checked against DOP853 in tests/test_converged_sets.py).
"""
import numpy as np
import pytest

from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings, build
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.collocation_shooting import CollocationShooting
from gearbox.solve.converged import ESTIMATE_FACTOR, ConvergedSets, converged_rms
from gearbox.solve.galerkin import force_matrix, spill_over

DOF = "pinion.y"


@pytest.fixture(scope="module")
def case3():
    tx = load("examples/config1.toml")
    sy = build(tx, ModelSettings(case="III"))
    return sy, ConvergedSets.for_train(tx, sy), hb.prepare(sy), sy.dof_names.index(DOF)


def _reference(sy, speed):
    """Two-sided coefficients of the exact periodic pinion.y over the full period, and orders."""
    w = CollocationShooting(sy, max_phase_step=0.5).periodic_response(
        speed, sy.period_revs / speed, [DOF])
    c = w.coefficients()[0]
    n = c.size
    return c, np.fft.fftfreq(n, 1.0 / n).round().astype(np.int64)


def _errors(c, k, hs, q):
    """(true waveform error of the set, exact r.m.s. outside the set), relative to the exact
    dynamic r.m.s."""
    n = c.size
    d = c.copy()
    d[np.mod(hs, n)] -= q
    dyn = k != 0
    outside = dyn & ~np.isin(k, hs)
    den = np.sum(np.abs(c[dyn]) ** 2)
    return (float(np.sqrt(np.sum(np.abs(d[dyn]) ** 2) / den)),
            float(np.sqrt(np.sum(np.abs(c[outside]) ** 2) / den)))


@pytest.mark.slow
@pytest.mark.parametrize("speed", [1.35, 1.45])
def test_spill_over_against_exact_solution(case3, speed):
    """The first-order spill-over of a set is the part of the exact response outside the set
    to within 25 % at n_m = n_s = 4 and 6 (measured: 0.82-0.85 of it, while the true error
    including the error inside the set is 1.18-1.23 times the spill-over), so the guarded
    estimate bounds the true error with ESTIMATE_FACTOR."""
    sy, fam, prep, i = case3
    c, k = _reference(sy, speed)
    sp = np.array([speed])
    w0 = 2 * np.pi * sp / sy.period_revs
    for H in fam.sets[1:3]:
        red = {}
        q = hb.response_coefficients(prep, sy.period_revs, sp, H, [i], reduced=red)[0, 0]
        hs = H.two_sided()
        spill = spill_over(prep, hs, w0, prep.elastic[[i]], force_matrix(prep, hs), red)[0, 0]
        rel = spill / np.sqrt(np.sum(np.abs(q[hs != 0]) ** 2))
        true, outside = _errors(c, k, hs, q)
        assert 0.75 * outside < rel < 1.25 * outside
        assert rel < true <= ESTIMATE_FACTOR * rel


@pytest.mark.slow
@pytest.mark.parametrize("speed", [1.35, 1.45, 3.0, 4.0, 9.49])
def test_guard_keeps_the_guarantee_where_the_sets_agree_falsely(case3, speed):
    """Without the guard the map accepts n_m = n_s = 4 here with estimates of 2.5e-6-2.2e-5
    (true errors 1.0e-3-0.23) and 6.7e-4 at 9.49 Hz (true error 2.9e-2). With it: the
    accepted set's true error is at most ESTIMATE_FACTOR times its estimate, and a speed that
    is not converged says so."""
    sy, fam, prep, i = case3
    rms, idx, est, ok = converged_rms(sy, np.array([speed]), fam, [i], prep=prep)
    H = fam.sets[int(idx[0])]
    q = hb.response_coefficients(prep, sy.period_revs, np.array([speed]), H, [i])[0, 0]
    c, k = _reference(sy, speed)
    true, _ = _errors(c, k, H.two_sided(), q)
    if idx[0] == 1:     # the small set kept: its estimate is no longer the pair's 2.5e-6
        assert est[0] > 10 * 2.5e-6
    assert true <= ESTIMATE_FACTOR * est[0]
    assert ok[0] == (est[0] <= fam.tolerance)
    if ok[0]:
        assert true <= ESTIMATE_FACTOR * fam.tolerance


@pytest.mark.slow
def test_guard_changes_nothing_where_the_pairs_already_bound_the_error():
    """At the speeds of tests/test_converged_sets.py the guard keeps each speed's set: the
    accepted set is the first whose pair difference (computed here from the sets' responses)
    meets the tolerance."""
    tx = load("examples/config1.toml")
    for case, speeds in (("III", (8.14, 24.0, 30.0, 120.0, 660.0)), ("I", (53.5,))):
        sy = build(tx, ModelSettings(case=case))
        fam = ConvergedSets.for_train(tx, sy)
        prep = hb.prepare(sy)
        i = sy.dof_names.index(DOF)
        sp = np.array(speeds)
        _, idx, est, ok = converged_rms(sy, sp, fam, [i], prep=prep)
        assert ok.all()
        qs = [hb.response_coefficients(prep, sy.period_revs, sp, H, [i])[:, 0]
              for H in fam.sets[:int(idx.max()) + 1]]
        for s in range(sp.size):
            first = None
            for j in range(1, len(qs)):
                hs_a, hs_b = fam.sets[j - 1].two_sided(), fam.sets[j].two_sided()
                d = qs[j][s].copy()
                d[np.searchsorted(hs_b, hs_a)] -= qs[j - 1][s]
                dyn = hs_b != 0
                e = np.sqrt(np.sum(np.abs(d[dyn]) ** 2) / np.sum(np.abs(qs[j][s][dyn]) ** 2))
                if e <= fam.tolerance:
                    first = j
                    break
            assert idx[s] == first, (case, speeds[s])
