"""Tests of the mesh excitation (gearbox.excitation.functions and its helper modules).

Tiers: analytic (closed-form patterns, exact Fourier round trips), cross-method (closed form
against brute-force geometry + FFT, exact spur integration against the helical sampling path),
bookkeeping (eq. 38 base orders for the paper's 27/34 pair, docs/model.md §5) and validation.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from gearbox import SpecError
from gearbox.core.fourier import FourierSeries
from gearbox.excitation.csv_tables import read_excitation_csv
from gearbox.excitation.functions import mesh_functions, validate_excitation
from gearbox.excitation.paper_cases import paper_case
from gearbox.excitation.patterns import (contact_length_cycle_coefficients, contact_length_pattern,
                                         loaded_ste_cycle_coefficients, loaded_ste_pattern)
from gearbox.excitation.schema import excitation_from_dict
from gearbox.excitation.tables import table_excitation
from gearbox.excitation.types import (FourierFunction, FourierTerm, GearErrors, GeometricExcitation,
                                      MeshExcitation, MeshFunctions, MeshKinematics)
from gearbox.model.assembly import stiffness_coefficients

B = 0.01984           # config. 1 face width [m] (docs/model.md §7)
EPS = 0.0353 / B      # contact ratio that gives the paper's mean contact length 35.3 mm


@pytest.fixture
def kin():
    return MeshKinematics.for_pair(27, 34, B, EPS, pressure_angle=math.radians(20.0))


def helical(eps_alpha=1.45, eps_beta=0.83, beta=math.radians(18.0), b=0.03):
    return MeshKinematics.for_pair(23, 41, b, eps_alpha, overlap_ratio=eps_beta,
                                   base_helix_angle=beta)


def coefficient(series: FourierSeries, order: int) -> complex:
    hit = np.flatnonzero(series.orders == order)
    return complex(series.coefficients[hit[0]]) if hit.size else 0.0j


# ---------------------------------------------------------------------------------------------
# bookkeeping

def test_base_orders_of_27_34(kin):
    assert kin.period_revs == 34
    assert kin.mesh_order == 918
    assert kin.shaft_order_i == 34 and kin.shaft_order_j == 27
    assert kin.base_order(1, -2, 3) == 918 - 68 + 81


def test_sidebands_land_at_mesh_plus_shaft_orders(kin):
    terms = (FourierTerm(1e-6, 0.3, 1, 1, 0), FourierTerm(2e-6, -0.7, 2, -1, 2),
             FourierTerm(3e-6, 1.1, 0, 0, 1), FourierTerm(4e-6, 0.5, 0, -2, 0),
             FourierTerm(5e-6, 0.2, 1, -3, -1))
    exc = MeshExcitation.from_fourier(ste=FourierFunction(1e-7, terms))
    ste = mesh_functions(exc, kin).ste
    expected = {918 + 34: (1e-6, 0.3), 1836 - 34 + 54: (2e-6, -0.7), 27: (3e-6, 1.1),
                68: (4e-6, -0.5),  # negative order folds with the phase negated
                918 - 102 - 27: (5e-6, 0.2)}
    assert set(ste.orders) == {0, *expected}
    for k, (a, ph) in expected.items():
        assert coefficient(ste, k) == pytest.approx(0.5 * a * np.exp(1j * ph), abs=1e-18)
    # and pointwise against the defining sum cos(n f_m + m f_si + m' f_sj)
    theta = np.linspace(0, 2 * np.pi * 34, 777)
    ref = 1e-7 + sum(t.amplitude * np.cos((918 * t.mesh_order + 34 * t.shaft_order_i
                                           + 27 * t.shaft_order_j) * theta / 34 + t.phase)
                     for t in terms)
    np.testing.assert_allclose(ste(theta), ref, atol=1e-18)


def test_defaults_of_constant_and_fourier(kin):
    f = mesh_functions(MeshExcitation.constant(), kin)
    assert f.contact_length.mean == pytest.approx(kin.nominal_contact_length)
    assert f.ste.orders.size == 0 and f.period_revs == 34
    f = mesh_functions(MeshExcitation.from_fourier(), kin)
    assert f.contact_length.mean == pytest.approx(kin.nominal_contact_length)


# ---------------------------------------------------------------------------------------------
# spur and helical contact length

def count_pairs_brute(tau, eps):
    """Pairs in contact at mesh position tau: pair k started at tau = -k, lasts eps cycles."""
    return sum(1 for k in range(-5, 6) if 0 <= tau - (-k) < eps)


def test_spur_rectangular_pattern_against_sampled_fft(kin):
    c = contact_length_cycle_coefficients(kin, 12)
    assert c[0].real == pytest.approx(B * EPS, rel=1e-14)
    samples = 1 << 16
    tau = (np.arange(samples) + 0.5) / samples
    pattern = B * np.array([count_pairs_brute(t, EPS) for t in tau[::64]])
    assert set(np.unique(pattern / B)) == {1.0, 2.0}
    full = B * np.where(np.mod(tau, 1) < EPS - 1, 2.0, 1.0)
    np.testing.assert_allclose(full[::64], pattern)
    fft = np.fft.rfft(full)[:13] / samples * np.exp(-1j * np.pi * np.arange(13) / samples)
    np.testing.assert_allclose(c, fft, atol=2e-4 * B)
    # the phase convention: the double-pair zone starts at theta = 0
    series = mesh_functions(MeshExcitation("geometric", geometric=GeometricExcitation(
        max_mesh_order=400)), kin).contact_length
    mid_double, mid_single = 0.5 * (EPS - 1), 0.5 * (EPS - 1) + 0.5
    theta = np.array([mid_double, mid_single]) * 2 * np.pi / 27
    np.testing.assert_allclose(series(theta), [2 * B, B], rtol=5e-3)


def clipped_length(p0, p1, width, height):
    """Liang-Barsky: length of segment p0-p1 inside [0, width] x [0, height]."""
    d = p1 - p0
    lo, hi = 0.0, 1.0
    for p, q in ((-d[0], p0[0]), (d[0], width - p0[0]), (-d[1], p0[1]), (d[1], height - p0[1])):
        if p == 0:
            if q < 0:
                return 0.0
            continue
        r = q / p
        if p < 0:
            lo = max(lo, r)
        else:
            hi = min(hi, r)
    return max(0.0, hi - lo) * float(np.hypot(*d))


def helical_length_brute(tau, eps_alpha, eps_beta, beta, b, base_pitch=0.011):
    """Sum of contact-line lengths in the plane of action, physical coordinates."""
    run = b * math.tan(beta)  # transverse advance of a line across the face
    assert run / base_pitch == pytest.approx(eps_beta)
    total = 0.0
    for k in range(-3, 8):
        lead = (tau + k) * base_pitch
        total += clipped_length(np.array([lead - run, 0.0]), np.array([lead, b]),
                                eps_alpha * base_pitch, b)
    return total


@pytest.mark.parametrize("eps_alpha,eps_beta", [(1.45, 0.83), (1.62, 1.0), (1.3, 2.4)],
                         ids=["partial", "integer-overlap", "wide"])
def test_helical_sum_of_lines(eps_alpha, eps_beta):
    beta, b = math.radians(18.0), 0.011 * eps_beta / math.tan(math.radians(18.0))
    k = helical(eps_alpha, eps_beta, beta, b)
    c = contact_length_cycle_coefficients(k, 8)
    assert c[0].real == pytest.approx(b * eps_alpha / math.cos(beta), rel=1e-13)
    samples = 2048
    tau = np.arange(samples) / samples
    brute = np.array([helical_length_brute(t, eps_alpha, eps_beta, beta, b) for t in tau])
    np.testing.assert_allclose(contact_length_pattern(k, tau), brute, rtol=1e-12, atol=1e-15)
    assert brute.mean() == pytest.approx(b * eps_alpha / math.cos(beta), rel=1e-3)
    fft = np.fft.rfft(brute)[:9] / samples
    # the pattern is continuous with kinks, so aliasing is O(1/samples^2)
    np.testing.assert_allclose(c, fft, atol=1e-5 * c[0].real)


def test_helical_limit_is_spur(kin):
    nearly_spur = MeshKinematics.for_pair(27, 34, B, EPS, overlap_ratio=1e-7,
                                          base_helix_angle=1e-7)
    # a line of projected length eps_beta shifts the pattern's centre by eps_beta/2: the
    # difference is first order, |c_n| * pi n eps_beta <= B * pi * 6 * 1e-7
    np.testing.assert_allclose(contact_length_cycle_coefficients(nearly_spur, 6),
                               contact_length_cycle_coefficients(kin, 6),
                               rtol=0, atol=B * math.pi * 6 * 1e-7)


# ---------------------------------------------------------------------------------------------
# loaded STE of the geometric model

def test_spur_optimum_relief_gives_flat_ste(kin):
    deflection = 3e-6
    single = deflection * EPS  # W/(K b): the whole load on one pair
    c = loaded_ste_cycle_coefficients(kin, 20, deflection, tip_relief=single)
    assert c[0].real == pytest.approx(single, rel=1e-12)
    assert np.max(np.abs(c[1:])) < 1e-12 * single


def test_spur_loaded_ste_levels_and_exact_integration(kin):
    deflection, relief = 3e-6, 1e-6
    tau = np.array([0.1, 0.5 * (EPS - 1), 0.5 * EPS, 0.95])  # double, double, single, single
    e = loaded_ste_pattern(kin, tau, deflection, relief)
    double = 0.5 * (deflection * EPS + relief)  # shared by two pairs, mean relief C_a/2
    np.testing.assert_allclose(e, [double, double, deflection * EPS, deflection * EPS])
    exact = loaded_ste_cycle_coefficients(kin, 8, deflection, relief)
    d = EPS - 1
    n = np.arange(1, 9)
    # two-level pattern: (double - single) times the box [0, d)
    box = (1 - np.exp(-2j * np.pi * n * d)) / (2j * np.pi * n)
    np.testing.assert_allclose(exact[1:], (double - deflection * EPS) * box, atol=1e-18)
    # a relief length shorter than the double zone makes the pattern piecewise linear
    short = loaded_ste_cycle_coefficients(kin, 8, deflection, relief, relief_length=0.3)
    samples = 1 << 15
    tt = (np.arange(samples) + 0.5) / samples
    fft = np.fft.rfft(loaded_ste_pattern(kin, tt, deflection, relief, 0.3))[:9] / samples
    fft *= np.exp(-1j * np.pi * np.arange(9) / samples)
    np.testing.assert_allclose(short, fft, atol=1e-4 * deflection)


def test_helical_ste_sampling_matches_spur_exact_in_the_limit(kin):
    nearly_spur = MeshKinematics.for_pair(27, 34, B, EPS, overlap_ratio=1e-6,
                                          base_helix_angle=1e-6)
    args = (6, 3e-6, 2e-6, 0.3)
    np.testing.assert_allclose(loaded_ste_cycle_coefficients(nearly_spur, *args),
                               loaded_ste_cycle_coefficients(kin, *args), atol=3e-3 * 3e-6)


def test_runout_indexing_and_modulation(kin):
    alpha = kin.pressure_angle
    geo = GeometricExcitation(
        profile_error=1e-6, profile_error_phase=0.4,
        gear_i=GearErrors(runout=10e-6, runout_phase=0.2, indexing=((1, 8e-6, 0.0),),
                          modulation_depth=0.1),
        gear_j=GearErrors(indexing=((2, 5e-6, 1.0),)))
    f = mesh_functions(MeshExcitation("geometric", geometric=geo), kin)
    ste, gamma = f.ste, f.contact_length
    # shaft order 1 of gear i: runout (sin alpha) + pitch error (cos alpha), cosines added
    want = 0.5 * (10e-6 * math.sin(alpha) * np.exp(0.2j) + 8e-6 * math.cos(alpha))
    assert coefficient(ste, 34) == pytest.approx(want, abs=1e-18)
    assert coefficient(ste, 54) == pytest.approx(0.5 * 5e-6 * math.cos(alpha) * np.exp(1j),
                                                 abs=1e-18)
    assert coefficient(ste, 918) == pytest.approx(0.5e-6 * np.exp(0.4j), abs=1e-18)
    # modulation: sidebands 918 +- 34 with mu/2 of the carrier (normalised by sum|a_m| = a_1)
    carrier = coefficient(gamma, 918)
    assert abs(coefficient(gamma, 918 + 34)) == pytest.approx(0.05 * abs(carrier), rel=1e-12)
    assert abs(coefficient(gamma, 918 - 34)) == pytest.approx(0.05 * abs(carrier), rel=1e-12)
    assert coefficient(gamma, 918 + 54) == 0  # gear j has no modulation depth
    assert gamma.mean == pytest.approx(B * EPS)


# ---------------------------------------------------------------------------------------------
# tables

def cosine_table(kin, closed, start=0.0, revolutions=None, points=64):
    period = 360.0 / kin.teeth_i if revolutions is None else 360.0 * revolutions
    angle = start + period * np.arange(points + (1 if closed else 0)) / points
    theta_i = np.radians(angle)
    if revolutions is None:
        ste = 1e-6 + 2e-6 * np.cos(27 * theta_i + 0.3) + 0.5e-6 * np.cos(3 * 27 * theta_i - 1.0)
    else:  # shaft orders 1/2, 1 and 3 of gear i plus mesh order 1
        ste = (0.7e-6 * np.cos(0.5 * theta_i + 0.1) + 1.5e-6 * np.cos(theta_i - 0.2)
               + 0.4e-6 * np.cos(3 * theta_i) + 2e-6 * np.cos(27 * theta_i + 0.3))
    gamma = 0.035 + 0.004 * np.cos(27 * theta_i - 0.5)
    return angle, gamma, ste


@pytest.mark.parametrize("closed", [True, False], ids=["closed", "open"])
@pytest.mark.parametrize("start", [0.0, 1.7], ids=["from-0", "from-1.7deg"])
def test_mesh_cycle_table_round_trip_exact(kin, closed, start):
    angle, gamma, ste = cosine_table(kin, closed, start)
    f = mesh_functions(table_excitation(angle, contact_length=gamma, ste=ste, max_mesh_order=5),
                       kin)
    assert f.ste.mean == pytest.approx(1e-6, rel=1e-12)
    assert coefficient(f.ste, 918) == pytest.approx(1e-6 * np.exp(0.3j), abs=1e-18)
    assert coefficient(f.ste, 2754) == pytest.approx(0.25e-6 * np.exp(-1j), abs=1e-18)
    for k in (1836, 3672, 4590):
        assert abs(coefficient(f.ste, k)) < 1e-19
    assert coefficient(f.contact_length, 918) == pytest.approx(0.002 * np.exp(-0.5j), abs=1e-16)
    assert f.offset.mean == kin.nominal_offset


def test_revolution_table_round_trip_exact(kin):
    angle, _, ste = cosine_table(kin, closed=True, revolutions=2, points=2 * 27 * 16)
    f = mesh_functions(table_excitation(angle, ste=ste, max_mesh_order=2), kin)
    # one revolution of gear i = 34 base orders, so half an order of gear i = 17
    expected = {17: 0.7e-6 * np.exp(0.1j), 34: 1.5e-6 * np.exp(-0.2j), 102: 0.4e-6,
                918: 2e-6 * np.exp(0.3j)}
    for k, a in expected.items():
        assert coefficient(f.ste, k) == pytest.approx(0.5 * a, abs=1e-18)
    others = np.setdiff1d(f.ste.orders, [0, *expected])
    assert np.max(np.abs([coefficient(f.ste, k) for k in others])) < 1e-18
    assert f.ste.orders.max() <= 2 * 918


def test_nonuniform_table_converges(kin):
    rng = np.random.default_rng(1)
    period = 360.0 / 27
    angle = np.sort(np.concatenate([[0.0, period], rng.uniform(0, period, 400)]))
    ste = 2e-6 * np.cos(np.radians(angle) * 27 + 0.3)
    f = mesh_functions(table_excitation(angle, ste=ste, max_mesh_order=3), kin)
    # linear interpolation error bound: h^2/8 * max|f''| with the largest spacing h
    h = np.max(np.diff(angle)) / period * 2 * np.pi
    assert abs(coefficient(f.ste, 918) - 1e-6 * np.exp(0.3j)) < 2e-6 * h ** 2 / 8


def test_csv_file_with_units(kin, tmp_path):
    angle, gamma, ste = cosine_table(kin, closed=True)
    path = tmp_path / "ldp.csv"
    lines = ["# exported by a contact program", "Angle [deg]; contact_length [mm]; STE (um)"]
    lines += [f"{a:.12f}; {g * 1e3:.12f}; {e * 1e6:.12f}" for a, g, e in zip(angle, gamma, ste)]
    path.write_text("\n".join(lines) + "\n")
    data = read_excitation_csv(path)
    np.testing.assert_allclose(data["ste"], ste, rtol=1e-9)
    exc, problems = excitation_from_dict({"model": "table", "file": "ldp.csv",
                                          "max_mesh_order": 4}, "meshes[0].excitation",
                                         base_dir=str(tmp_path))
    assert problems == []
    f = mesh_functions(exc, kin)
    assert coefficient(f.ste, 918) == pytest.approx(1e-6 * np.exp(0.3j), abs=1e-15)
    # foreign headers through a column map
    path.write_text("roll,TE,load\n" + "\n".join(f"{a},{e},1" for a, e in zip(angle, ste)))
    exc, problems = excitation_from_dict({"model": "table", "file": str(path),
                                          "columns": {"angle": "Roll", "ste": "te"}}, "x")
    assert problems == []
    assert coefficient(mesh_functions(exc, kin).ste, 918) == pytest.approx(1e-6 * np.exp(0.3j),
                                                                           abs=1e-15)


def test_csv_problems_are_listed(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("angle [deg],ste [inch],stress\n0,1,2\n1,x,2\n")
    with pytest.raises(SpecError) as err:
        read_excitation_csv(path, field_path="meshes[1].excitation.file")
    rules = [p.rule for p in err.value.problems]
    assert any("unknown unit" in r for r in rules) and any("unknown column" in r for r in rules)
    assert all(p.path.startswith("meshes[1].excitation.file") for p in err.value.problems)
    exc, problems = excitation_from_dict({"model": "table", "file": "missing.csv"}, "m",
                                         base_dir=str(tmp_path))
    assert exc is None and "cannot read CSV" in problems[0].rule


# ---------------------------------------------------------------------------------------------
# validation

def test_bad_table_lists_every_problem(kin):
    angle = np.linspace(0, 360 / 27, 20)
    angle[5] = angle[3]
    ste = np.zeros(20)
    ste[7] = np.nan
    d = {"model": "table", "angle": list(angle), "ste": list(ste),
         "contact_length": [0.03] * 19, "max_mesh_order": 0, "colour": "red"}
    exc, problems = excitation_from_dict(d, "meshes[0].excitation")
    assert exc is None
    got = {p.path: p for p in problems}
    assert set(got) == {"meshes[0].excitation.angle[5]", "meshes[0].excitation.ste[7]",
                        "meshes[0].excitation.contact_length", "meshes[0].excitation.max_mesh_order",
                        "meshes[0].excitation.colour"}
    assert "increase" in got["meshes[0].excitation.angle[5]"].rule
    assert math.isnan(got["meshes[0].excitation.ste[7]"].value)
    assert got["meshes[0].excitation.colour"].value == "red"
    with pytest.raises(SpecError) as err:
        table_excitation(angle, ste=ste)
    assert len(err.value.problems) == 2
    with pytest.raises(SpecError):
        table_excitation([0.0, 1.0, 2.0], ste=[0.0, 0.0, 0.0])  # too few points


@pytest.mark.parametrize("span", [360 / 27 * 0.9, 360 / 27 * 1.5, 500.0], ids=str)
def test_wrong_span_is_a_problem(kin, span):
    angle = np.linspace(0, span, 40)
    exc = table_excitation(angle, ste=np.zeros(40), path="meshes[2].excitation")
    problems = validate_excitation(exc, kin)
    assert [p.path for p in problems] == ["meshes[2].excitation.angle"]
    assert problems[0].value == pytest.approx(span)
    with pytest.raises(SpecError):
        mesh_functions(exc, kin)


def test_revolutions_must_divide_the_period(kin):
    exc = table_excitation(np.linspace(0, 3 * 360, 301), ste=np.zeros(301))
    (problem,) = validate_excitation(exc, kin)
    assert "divide" in problem.rule


def test_bad_fourier_and_geometric_dicts():
    d = {"model": "fourier",
         "ste": {"terms": [{"mesh_order": 1, "amplitude": 1e-6},
                           {"mesh_order": 2, "amplitude": 1e-6},
                           {"mesh_order": -1, "amplitude": 1e-6},
                           {"mesh_order": 1.5, "amplitude": -2.0, "phase": "x", "unit": "um"}]},
         "contact_length": {"mean": -0.01}}
    exc, problems = excitation_from_dict(d, "meshes[0].excitation")
    assert exc is None
    text = [str(p) for p in problems]
    assert "meshes[0].excitation.ste.terms[2].mesh_order: must be an integer >= 0, got -1" in text
    paths = {p.path for p in problems}
    assert {"meshes[0].excitation.ste.terms[3].mesh_order",
            "meshes[0].excitation.ste.terms[3].amplitude",
            "meshes[0].excitation.ste.terms[3].phase", "meshes[0].excitation.ste.terms[3].unit",
            "meshes[0].excitation.contact_length.mean"} <= paths
    g = {"model": "geometric", "tip_relief": -1e-6,
         "gear_i": {"modulation_depth": 0.2, "indexing": [{"shaft_order": 0, "amplitude": 1e-6}]},
         "gear_j": {"runout": 1e-5, "eccentricity": 1}}
    exc, problems = excitation_from_dict(g, "m")
    assert {p.path for p in problems} == {"m.tip_relief", "m.gear_i.indexing[0].shaft_order",
                                          "m.gear_j.eccentricity"}
    exc, problems = excitation_from_dict({"model": "splines"}, "m")
    assert problems[0].path == "m.model"


def test_good_dicts_parse(kin):
    exc, problems = excitation_from_dict({}, "m")
    assert problems == [] and exc.model == "constant"
    exc, problems = excitation_from_dict(
        {"model": "geometric", "static_deflection": 2e-6, "tip_relief": 1e-6,
         "gear_i": {"runout": 1e-5, "indexing": [{"amplitude": 5e-6}], "modulation_depth": 0.1}},
        "m")
    assert problems == []
    f = mesh_functions(exc, kin)
    assert abs(coefficient(f.ste, 34)) > 0 and abs(coefficient(f.contact_length, 918 + 34)) > 0


def test_relief_length_checked_against_kinematics(kin):
    exc = MeshExcitation("geometric", geometric=GeometricExcitation(tip_relief=1e-6,
                                                                    tip_relief_length=1.2))
    assert [p.path for p in validate_excitation(exc, kin)] == ["excitation.tip_relief_length"]


def test_contact_length_must_stay_positive(kin):
    exc = MeshExcitation.from_fourier(contact_length=FourierFunction(
        0.01, (FourierTerm(0.02, 0.0, 1),)))
    (problem,) = validate_excitation(exc, kin)
    assert problem.path == "excitation.contact_length" and problem.value < 0


def test_kinematics_rules():
    with pytest.raises(SpecError) as err:
        MeshKinematics(27, 34, 34, 28, 34, -0.01, 0.5, 0.03)
    paths = {p.path for p in err.value.problems}
    assert {"mesh.shaft_order_j", "mesh.face_width", "mesh.contact_ratio"} <= paths
    with pytest.raises(SpecError):
        MeshKinematics.for_pair(20, 30, 0.02, 1.5, overlap_ratio=0.5)  # helical needs beta_b


# ---------------------------------------------------------------------------------------------
# paper cases and the stiffness coefficients

def shaft_free(series: FourierSeries) -> bool:
    return bool(np.all(series.orders % 918 == 0))


@pytest.mark.parametrize("case,stiffness_periodic,ste_periodic",
                         [("I", False, False), ("II", False, True), ("III", True, False),
                          ("IV", True, True)], ids=["I", "II", "III", "IV"])
def test_paper_cases_structure(kin, case, stiffness_periodic, ste_periodic):
    f = mesh_functions(paper_case(case, kin, mesh_harmonics=3, shaft_harmonics=4), kin)
    assert shaft_free(f.contact_length) != stiffness_periodic
    assert shaft_free(f.ste) != ste_periodic
    allowed = {n * 918 + m * s for n in range(4) for m in range(-4, 5) for s in (34, 27)}
    assert set(f.contact_length.orders) <= allowed and set(f.ste.orders) <= allowed
    assert f.contact_length.mean == pytest.approx(kin.nominal_contact_length)
    if not stiffness_periodic:
        # "only the mesh harmonic term cos(2 pi f_m t)" (§6.2.1): mesh order 1 alone, the same
        # f_m component as the periodic pattern, whose mesh part has 20 % peak-to-peak
        assert f.contact_length.orders.tolist() == [0, 918]
        full = mesh_functions(paper_case("III", kin, mesh_harmonics=3, shaft_harmonics=4),
                              kin).contact_length
        assert coefficient(f.contact_length, 918) == pytest.approx(coefficient(full, 918),
                                                                    rel=1e-12)
        pattern = mesh_functions(paper_case("III", kin, mesh_harmonics=3, shaft_harmonics=4,
                                            indexing_error=0.0), kin).contact_length
        values = pattern(np.linspace(0, 2 * np.pi / 27, 500))
        assert (values.max() - values.min()) / pattern.mean == pytest.approx(0.2, rel=2e-3)
    if not ste_periodic:
        assert f.ste.orders.tolist() == [0, 918] or f.ste.orders.tolist() == [918]
    if ste_periodic:
        assert abs(coefficient(f.ste, 34)) == pytest.approx(0.5 * 10e-6 * math.cos(
            kin.pressure_angle))
        assert abs(coefficient(f.ste, 918 + 34)) > 0 and abs(coefficient(f.ste, 918 - 27)) > 0


def test_stiffness_coefficients_pointwise(kin):
    f = mesh_functions(paper_case("IV", kin), kin)
    f = MeshFunctions(f.contact_length, FourierSeries.from_cosines([(918, 1e-3, 0.2)], 34, 2e-3),
                      f.ste)
    a0, a1, a2 = stiffness_coefficients(2.56e7, f.contact_length, f.offset)
    theta = np.linspace(0, 2 * np.pi * 34, 301)
    G, h = f.contact_length(theta), f.offset(theta)
    np.testing.assert_allclose(a0(theta), 2.56e7 * G, rtol=1e-12)
    np.testing.assert_allclose(a1(theta), 2.56e7 * G * h, rtol=1e-10)
    np.testing.assert_allclose(a2(theta), 2.56e7 * (G * h ** 2 + G ** 3 / 12), rtol=1e-10)


def test_bad_column_map_is_reported_not_raised(tmp_path):
    (tmp_path / "t.csv").write_text("a,b\n0,0\n")
    exc, problems = excitation_from_dict({"model": "table", "file": "t.csv",
                                          "columns": {"angle": 3, "stress": "b"}}, "m",
                                         base_dir=str(tmp_path))
    assert exc is None and {p.path for p in problems} == {"m.columns.angle", "m.columns.stress"}


def test_whitespace_csv_keeps_units_with_names(tmp_path):
    path = tmp_path / "ws.txt"
    path.write_text("angle (deg)   ste [um]\n0 1.5\n1 2.5\n")
    data = read_excitation_csv(path)
    np.testing.assert_allclose(data["ste"], [1.5e-6, 2.5e-6])
    np.testing.assert_allclose(data["angle"], [0.0, 1.0])
