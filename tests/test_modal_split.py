"""The one rigid/elastic modal split (gearbox.model.modal): closed forms and its errors."""
from pathlib import Path

import numpy as np
import pytest

from gearbox.core.errors import SolverError, SpecError
from gearbox.io.description_file import load
from gearbox.model.modal import modal_split
from gearbox.solve.modes import modal_analysis


def two_masses(m1=2.0, m2=3.0, k=5e6):
    return np.diag([m1, m2]), k * np.array([[1.0, -1.0], [-1.0, 1.0]])


def test_free_two_mass_chain_has_one_rigid_mode_and_the_closed_form_frequency():
    M, K = two_masses()
    split = modal_split(M, K)
    assert split.n_rigid == 1 and split.omega2[0] == 0.0
    assert split.elastic_omega2[0] == pytest.approx(5e6 * (1 / 2.0 + 1 / 3.0), rel=1e-12)
    # mass-normalised and diagonalising
    assert np.allclose(split.shapes.T @ M @ split.shapes, np.eye(2), atol=1e-12)
    assert np.allclose(split.shapes.T @ K @ split.shapes, np.diag(split.omega2), atol=1e-6)


def test_a_full_mass_matrix_gives_the_same_frequencies_as_the_diagonal_path():
    M, K = two_masses()
    T = np.array([[1.0, 0.3], [-0.2, 1.1]])        # any invertible change of coordinates
    split = modal_split(T.T @ M @ T, T.T @ K @ T)
    assert split.n_rigid == 1
    assert split.elastic_omega2[0] == pytest.approx(5e6 * (1 / 2.0 + 1 / 3.0), rel=1e-10)


@pytest.mark.parametrize("full_mass", [False, True])
def test_a_light_node_on_a_stiff_spring_does_not_make_a_real_mode_rigid(full_mass):
    """The free two-mass chain next to a 1 g node on a 1e14 N/m spring (omega^2 = 1e17, so
    RIGID_TOL of it is above the chain's 4.2e6 rad^2/s^2): still one rigid mode, and the
    chain's closed-form frequency elastic (a shaft end node on a stiff bearing does this to a
    Craig-Bampton system with a high cut-off)."""
    M2, K2 = two_masses()
    M = np.diag([2.0, 3.0, 1e-3])
    K = np.zeros((3, 3))
    K[:2, :2] = K2
    K[2, 2] = 1e14
    if full_mass:
        T = np.array([[1.0, 0.3, 0.0], [-0.2, 1.1, 0.1], [0.0, 0.05, 1.0]])
        M, K = T.T @ M @ T, T.T @ K @ T
    split = modal_split(M, K)
    assert split.n_rigid == 1 and split.omega2[0] == 0.0
    assert split.elastic_omega2[0] == pytest.approx(5e6 * (1 / 2.0 + 1 / 3.0), rel=1e-8)
    assert split.elastic_omega2[1] == pytest.approx(1e17, rel=1e-6)


def test_an_indefinite_stiffness_is_an_error_naming_its_dofs_not_a_rigid_mode():
    M = np.eye(3)
    K = np.diag([4.0, -1.0, 9.0])
    with pytest.raises(SolverError, match=r"indefinite.*b \(100 %\)"):
        modal_split(M, K, ("a", "b", "c"))


@pytest.mark.parametrize("bad", ["M_nan", "K_inf", "M_not_spd", "shape"])
def test_bad_matrices_are_spec_errors(bad):
    M, K = two_masses()
    if bad == "M_nan":
        M = M.copy(); M[0, 0] = np.nan
    elif bad == "K_inf":
        K = K.copy(); K[1, 1] = np.inf
    elif bad == "M_not_spd":
        M = np.diag([1.0, -1.0])
    else:
        K = np.eye(3)
    with pytest.raises(SpecError):
        modal_split(M, K)


def test_gear_off_mid_span_with_only_rocking_scaled_is_rejected(tmp_path):
    # the eq. 19 terms scaled inconsistently make the shaft stiffness indefinite: that is a
    # mistake in the description, reported at load time with the field that causes it (and
    # the eigen-analysis alone would say so too, instead of reporting rigid modes)
    src = Path(__file__).resolve().parents[1] / "examples" / "config1.toml"
    bad = tmp_path / "offset.toml"
    bad.write_text(src.read_text().replace("position = 0.0996", "position = 0.03"))
    with pytest.raises(SpecError, match="indefinite") as err:
        load(str(bad))
    assert err.value.problems[0].path == "shafts[0].stiffness_scale"
    assert err.value.problems[0].value < 0
