"""Published tier, forced response: the qualitative claims of Vinayak, Singh & Padmanabhan
(1995) §5-6 for configuration 1 (docs/model.md §6), with the representative excitation of
gearbox.excitation.paper_cases (the paper's LDP amplitudes are not published, so only resonance
locations and LTI/LTV relations are checked, not Table 6's amplitudes).

Natural frequencies of the 12-DOF model (Table 2 reading): f_n2 = 655.3 Hz, f_n6 = 1444.7 Hz;
the pinion has Z = 27 teeth, so a mesh harmonic n f_m meets f_n at a speed f_n / (27 n).
"""
import numpy as np
import pytest

from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings
from gearbox.solve.modes import modal_analysis
from gearbox.solve.speed_map import speed_map

DOF = "pinion.y"


@pytest.fixture(scope="module")
def tx():
    return load("config1")


@pytest.fixture(scope="module")
def fn(tx):
    return modal_analysis(tx).frequencies_hz


def maps(tx, case, speeds):
    return {m: speed_map(tx, ModelSettings(model=m, case=case), speeds, DOF,
                         stability=(m == "LTV")) for m in ("LTI", "LTV")}


def local_peaks(speeds, rms):
    i = np.arange(1, rms.size - 1)
    return speeds[i[(rms[i] > rms[i - 1]) & (rms[i] > rms[i + 1])]]


def test_table6_8p14hz_superharmonic_only_ltv(tx, fn):
    """8.14 Hz: 3 f_m ~ f_n2. With a periodic stiffness (case III, e only at f_m) the LTV model
    peaks there; the LTI excitation kbar e has no 3 f_m, so LTI has no peak (Table 6)."""
    speeds = np.linspace(7.0, 9.5, 26)
    r = maps(tx, "III", speeds)
    target = fn[1] / (3 * 27)
    assert any(abs(p - target) < 0.15 for p in local_peaks(speeds, r["LTV"].rms[:, 0]))
    assert local_peaks(speeds, r["LTI"].rms[:, 0]).size == 0


def test_table6_53p5hz_primary_in_both(tx, fn):
    """53.5 Hz: f_m ~ f_n6, present in both models (case I)."""
    speeds = np.linspace(51.0, 56.0, 51)
    r = maps(tx, "I", speeds)
    target = fn[5] / 27
    for m in ("LTI", "LTV"):
        peaks = local_peaks(speeds, r[m].rms[:, 0])
        assert any(abs(p - target) < 0.2 for p in peaks), (m, peaks)
    assert abs(target - 53.5) < 0.1


@pytest.mark.parametrize("case, expect_peak", [("I", False), ("II", True), ("IV", True)])
def test_table6_660hz_only_with_shaft_orders(tx, fn, case, expect_peak):
    """660 Hz: f_s ~ f_n2; a peak appears only where the excitation has shaft orders."""
    speeds = np.linspace(630.0, 680.0, 26)
    r = maps(tx, case, speeds)
    for m in ("LTI", "LTV"):
        near = [p for p in local_peaks(speeds, r[m].rms[:, 0]) if abs(p - fn[1]) < 4.0]
        assert bool(near) == expect_peak, (case, m, near)


def test_superharmonic_peaks_below_24hz_ltv_only(tx):
    """Case I: LTV superharmonic resonances below 24 Hz (2 f_m, 3 f_m from a0 e), none in LTI."""
    speeds = np.linspace(5.0, 23.0, 181)
    r = maps(tx, "I", speeds)
    assert local_peaks(speeds, r["LTV"].rms[:, 0]).size >= 2
    assert local_peaks(speeds, r["LTI"].rms[:, 0]).size == 0


@pytest.mark.parametrize("case", ["I", "IV"])
def test_lti_equals_ltv_at_high_speed(tx, case):
    """Above the primary range the mesh harmonics lie far above every mode: LTI ~ LTV."""
    speeds = np.geomspace(150.0, 1800.0, 12)
    r = maps(tx, case, speeds)
    ratio = r["LTV"].rms[:, 0] / r["LTI"].rms[:, 0]
    assert np.all(np.abs(ratio - 1.0) < 0.2), ratio


def test_case_iv_ltv_far_above_lti(tx):
    """Case IV: LTI underestimates in the primary and superharmonic ranges (parametric effects).

    The paper reports up to two orders of magnitude. Here the largest factors (x10 and more)
    occur at the parametric instability the Floquet scan flags (23.92-24.50 Hz, where f_m
    meets f_n2 with a periodic stiffness): inside, harmonic balance still returns a number but
    no steady state exists; at its edge the steady state exists and is near-resonant. On
    stable speeds LTV still exceeds LTI clearly."""
    speeds = np.concatenate([np.arange(22.5, 24.6, 0.25), np.arange(40.5, 43.1, 0.25)])
    r = {m: speed_map(tx, ModelSettings(model=m, case="IV"), speeds, DOF, shaft_harmonics=2,
                      stability=(m == "LTV")) for m in ("LTI", "LTV")}
    ok = r["LTV"].stable == 1.0
    ratio = r["LTV"].rms[:, 0] / r["LTI"].rms[:, 0]
    sup, prim = ok & (speeds < 24.0), ok & (speeds >= 24.0)
    assert ratio[sup].max() > 3.0, ratio
    assert ratio[prim].max() > 1.5, ratio
    flagged = ~ok
    assert np.all((speeds[flagged] >= 23.9) & (speeds[flagged] <= 24.6)), speeds[flagged]
    # the x10+ factors sit at the tongue: with the exact whole-period multipliers 24.5 Hz,
    # 0.003 Hz above the bisected upper edge (|mu| = 0.46 over the period, converged in the
    # step), is stable and near-resonant (a multiplier close to 1 makes (I - Phi)^-1 large);
    # the mesh-periodic part of the stiffness had flagged it
    (lo, hi), = r["LTV"].unstable_intervals
    assert 23.9 <= lo < 24.0 and 24.45 < hi < 24.5
    edge = (speeds >= lo - 0.01) & (speeds <= hi + 0.01)
    assert ratio[edge].max() > 10.0, ratio
    assert ok[speeds == 24.5].all() and ratio[speeds == 24.5][0] > 10.0


def test_principal_parametric_instability_flagged(tx, fn):
    """c_d = 1e-5: the principal instability 27 f_s ~ 2 f_n2 is flagged by the speed map."""
    speeds = np.linspace(46.0, 51.0, 51)
    r = speed_map(tx, ModelSettings(case="I"), speeds, DOF)
    unstable = r.unstable_speeds_hz
    assert unstable.size > 0
    centre = 2 * fn[1] / 27
    assert unstable.min() < centre < unstable.max()
    assert unstable.max() - unstable.min() < 3.0
    (lo, hi), = r.unstable_ranges()              # one contiguous zone
    assert lo == unstable.min() and hi == unstable.max()
    # with 20 % stiffness variation the damping suppresses it
    weak = speed_map(tx, ModelSettings(case="I", stiffness_variation=0.2), speeds, DOF)
    assert weak.unstable_speeds_hz.size == 0
