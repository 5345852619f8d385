"""Shafts with mass: Timoshenko elements, trains with shaft nodes, against closed forms.

Independent references: pinned-pinned Euler/Rayleigh and Timoshenko beam frequencies (the
frequency equation of a simply supported Timoshenko beam), the Jeffcott rotor with the static
Timoshenko stiffness of a centrally loaded beam, the massless limit (static condensation onto
the gears must give the massless "fe" stiffness exactly), and the ROSS figures of a spur pair on
steel shafts (ross-rotordynamics 2.3, Timoshenko elements with distributed mass).
"""
import copy
import math
from pathlib import Path

import numpy as np
import pytest

from gearbox.core.errors import SpecError
from gearbox.io.description_file import load
from gearbox.model.assembly import assemble_stiffness, build_system
from gearbox.model.rotor import build_rotor
from gearbox.model.shaft_fe import Section, cowper_shear_factor, shaft_matrices
from gearbox.model.validation import transmission_from_dict
from gearbox.solve.modes import modal_analysis

E, G, RHO = 2.07e11, 7.96e10, 7850.0
EXAMPLE = Path(__file__).parents[1] / "examples" / "spur_pair_shafts.toml"


def pinned_pinned(n_el, kappa, L=0.5, d=0.05):
    """Lowest three x-z bending frequencies [Hz] of a pinned-pinned FE beam and closed forms."""
    A, I = math.pi * d * d / 4, math.pi * d ** 4 / 64
    sec = Section(E, G, RHO, A, I, kappa)
    K, M, _ = shaft_matrices(np.linspace(0, L, n_el + 1), sec)
    keep = [6 * k for k in range(1, n_el)] + [6 * k + 4 for k in range(n_el + 1)]
    import scipy.linalg as sl
    w2 = sl.eigh(K[np.ix_(keep, keep)], M[np.ix_(keep, keep)], eigvals_only=True)[:3]
    exact = []
    for k in (1, 2, 3):
        a = k * math.pi / L
        if math.isinf(kappa):      # Rayleigh beam: rotary inertia, no shear
            exact.append(E * I * a ** 4 / (RHO * A + RHO * I * a * a))
        else:                      # Timoshenko frequency equation, lower root
            c2 = RHO ** 2 * I / (kappa * G)
            c1 = -(RHO * A + (RHO * I + E * I * RHO / (kappa * G)) * a * a)
            exact.append(min(np.roots([c2, c1, E * I * a ** 4]).real))
    return np.sqrt(w2) / (2 * math.pi), np.sqrt(exact) / (2 * math.pi)


@pytest.mark.parametrize("kappa", [math.inf, cowper_shear_factor(1.0, 0.0, E / (2 * G) - 1)],
                         ids=["euler-rayleigh", "timoshenko"])
def test_pinned_pinned_beam_converges_to_closed_form(kappa):
    errors = []
    for n in (5, 10, 20, 40):
        fe, exact = pinned_pinned(n, kappa)
        errors.append(np.abs(fe / exact - 1))
        assert (fe >= exact * (1 - 1e-9)).all()         # consistent mass: upper bounds
    errors = np.array(errors)
    assert errors[-1].max() < 4e-4
    # monotone convergence, at least second order in the element size
    assert (errors[1:] < errors[:-1] / 3.5).all()


def test_shear_lowers_the_frequencies_of_a_stubby_beam():
    fe_t, _ = pinned_pinned(40, 0.886, L=0.2, d=0.05)
    fe_r, _ = pinned_pinned(40, math.inf, L=0.2, d=0.05)
    assert (fe_t < fe_r * 0.99).all()


def test_cowper_factor():
    assert cowper_shear_factor(1.0, 0.0, 0.3) == pytest.approx(6 * 1.3 / (7 + 1.8))
    assert cowper_shear_factor(1.0, 0.999, 0.3) == pytest.approx(2 * 1.3 / (4 + 3 * 0.3), rel=1e-3)  # thin tube


def jeffcott(**shaft):
    d = {"name": "jeffcott",
         "gears": [{"name": "disc", "teeth": 40, "module": 0.005, "face_width": 0.02,
                    "mass": 10.0, "diametral_inertia": 0.05, "polar_inertia": 0.1}],
         "shafts": [{"name": "s", "length": 0.5, "outer_diameter": 0.03, "model": "timoshenko",
                     "gears": [{"gear": "disc", "position": 0.25}],
                     "bearings": [{"position": 0.0, "stiffness": [1e14, 1e14, 1e9]},
                                  {"position": 0.5, "stiffness": [1e14, 1e14, 0.0]}], **shaft}],
         "meshes": []}
    return transmission_from_dict(d)


def test_jeffcott_rotor_with_shear_flexibility():
    """Disc at mid-span, nearly massless shaft: k = 1 / (L^3/48EI + L/(4 kappa G A) + 1/(2 k_b))."""
    tx = jeffcott(density=7.85)                 # 1/1000 of steel: shaft mass 2.8 g vs 10 kg
    s = tx.shafts[0]
    from gearbox.model.rotor import shaft_section
    sec = shaft_section(s)
    L = s.length
    k = 1 / (L ** 3 / (48 * E * sec.I) + L / (4 * sec.kappa * G * sec.A) + 1 / (2 * 1e14))
    m = 10.0 + 17 / 35 * RHO / 1000 * sec.A * L        # Rayleigh's share of the shaft mass
    res = modal_analysis(tx)
    bending = [md.frequency_hz for md in res.modes if md.kind.startswith("bending")]
    assert bending[0] == pytest.approx(math.sqrt(k / m) / (2 * math.pi), rel=2e-5)
    assert bending[1] == pytest.approx(bending[0], rel=1e-6)      # isotropic: x and y


def test_massless_limit_condenses_exactly_onto_the_fe_model(pair_dict=None):
    """Static condensation of the FE train onto the gear DOFs = the massless "fe" stiffness."""
    from conftest import pair_dict as make
    d = make(model="fe", bearing=(1e9, 1e9, 1e9))
    tx_fe = transmission_from_dict(d)
    d2 = copy.deepcopy(d)
    for s in d2["shafts"]:
        s.update(model="timoshenko", shear_modulus=G * 1e9)      # shear-free
    rotor = build_rotor(transmission_from_dict(d2))
    masters = np.concatenate([rotor.gear_dofs[g] for g in ("pinion", "wheel")])
    others = np.setdiff1d(np.arange(rotor.n_dof), masters)
    K = rotor.K
    Kc = K[np.ix_(masters, masters)] - K[np.ix_(masters, others)] @ np.linalg.solve(
        K[np.ix_(others, others)], K[np.ix_(others, masters)])
    Kfe = assemble_stiffness(tx_fe)
    # theta_z: the fe model without torsion has none from the shafts; same here
    assert np.allclose(Kc, Kfe, rtol=1e-6, atol=1e-6 * np.abs(Kfe).max())


# ROSS (ross-rotordynamics 2.3) on the same spur pair, steel Timoshenko shafts: the table
ROSS_STEEL = (483.6, 544.6, 598.3, 632.6, 2802.4)
ROSS_TORSION = 4686.5
OURS_MASSLESS = (570.1, 656.7, 758.6, 827.0, 3657.7)


def test_ross_pair_steel_shafts():
    res = modal_analysis(load(EXAMPLE))
    f = res.frequencies_hz[res.rigid_modes:]
    assert np.allclose(f[:5], ROSS_STEEL, rtol=3e-4), f[:5]
    torsion = [m.frequency_hz for m in res.modes if m.kind == "torsion"]
    assert torsion[0] == pytest.approx(ROSS_TORSION, rel=3e-4)


def test_ross_pair_massless_reading_unchanged():
    tx = load(EXAMPLE)
    d = tx_dict_with_model("fe")
    f = modal_analysis(transmission_from_dict(d)).frequencies_hz
    assert np.allclose(f[f > 0][:5], OURS_MASSLESS, rtol=1e-4)
    assert tx.shafts[0].model == "timoshenko"


def tx_dict_with_model(model):
    import tomllib
    d = tomllib.loads(EXAMPLE.read_text())
    for s in d["shafts"]:
        s["model"] = model
        s.pop("element_length")
    return d


def test_element_count_convergence_of_the_pair():
    tx = load(EXAMPLE)
    from gearbox.solve.rotor_modes import rotor_modal_analysis
    f = [rotor_modal_analysis(tx, h).result.frequencies_hz[1:9] for h in (0.05, 0.02, 0.01, 0.005)]
    d = [np.abs(f[k] / f[-1] - 1).max() for k in range(3)]
    assert d[0] > d[1] > d[2] and d[2] < 5e-4


def test_time_varying_model_refuses_shaft_nodes():
    with pytest.raises(SpecError) as e:
        build_system(load(EXAMPLE))
    assert "timoshenko" in str(e.value) and "shafts.input.model" in str(e.value)


def test_bad_shaft_fields_are_named():
    d = tx_dict_with_model("timoshenko")
    d["shafts"][0].update(density=-1.0, element_length=0.0, shear_factor=1.5)
    with pytest.raises(SpecError) as e:
        transmission_from_dict(d)
    paths = {p.path for p in e.value.problems}
    assert {"shafts[0].density", "shafts[0].element_length", "shafts[0].shear_factor"} <= paths


def test_dof_names_and_gear_dofs():
    rotor = build_rotor(load(EXAMPLE))
    assert rotor.n_dof == 2 * 21 * 6
    i = rotor.gear_dofs["pinion"]
    assert [rotor.dof_names[k] for k in i] == [f"input.n10.{x}" for x in
                                                ("x", "y", "z", "theta_x", "theta_y", "theta_z")]


def two_stage():
    def sh(name, gears, model, d=0.03):
        return {"name": name, "length": 0.25, "outer_diameter": d, "model": model,
                "torsion": True, "gears": [{"gear": g, "position": p} for g, p in gears],
                "bearings": [{"position": 0.0, "stiffness": [5e8, 5e8, 2e8]},
                             {"position": 0.25, "stiffness": [5e8, 5e8, 0.0]}]}
    return transmission_from_dict({
        "name": "two_stage",
        "gears": [{"name": "g1", "teeth": 23, "module": 0.003, "face_width": 0.03},
                  {"name": "g2", "teeth": 51, "module": 0.003, "face_width": 0.03},
                  {"name": "g3", "teeth": 19, "module": 0.004, "face_width": 0.04},
                  {"name": "g4", "teeth": 47, "module": 0.004, "face_width": 0.04}],
        "shafts": [sh("in", [("g1", 0.1)], "fe"),
                   sh("mid", [("g2", 0.06), ("g3", 0.18)], "timoshenko"),
                   sh("out", [("g4", 0.18)], "timoshenko", d=0.05)],
        "meshes": [{"name": "m1", "gears": ["g1", "g2"], "angle_deg": 0.0,
                    "stiffness_per_length": 1.4e10, "contact_length": 0.04},
                   {"name": "m2", "gears": ["g3", "g4"], "angle_deg": 60.0,
                    "stiffness_per_length": 1.4e10, "contact_length": 0.05}]})


def test_two_stage_train_with_mixed_shaft_models():
    """A massless input shaft, an FE intermediate shaft with two gears in torsion, an FE output
    shaft: one rigid mode (the train's free rotation), speeds and orders from the kinematics."""
    from gearbox.model.reduction import truncation_error
    from gearbox.solve.campbell import excitation_lines
    tx = two_stage()
    res = modal_analysis(tx)
    assert res.rigid_modes == 1
    rotor = build_rotor(tx)
    ratios = {s.shaft: s.speed_ratio for s in rotor.shafts}
    assert ratios["mid"] == pytest.approx(-23 / 51) and ratios["out"] == pytest.approx(23 / 51 * 19 / 47)
    assert np.allclose(rotor.G1, -rotor.G1.T)
    orders = {ln["name"]: ln["order"] for ln in excitation_lines(tx)}
    assert orders["m2 mesh order 1"] == pytest.approx(19 * 23 / 51)
    assert truncation_error(tx, np.inf, up_to_hz=1e4)["max"] < 1e-9
