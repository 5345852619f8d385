"""Model settings: the LTI system is the time average of the LTV one with the same STE
(paper §6), the paper's Table 5 cases have the order structure they claim, bad settings say why."""
import numpy as np
import pytest

from gearbox.core.errors import SpecError
from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings, build


@pytest.fixture(scope="module")
def tx():
    return load("config1")


@pytest.mark.parametrize("case", ["I", "II", "III", "IV"])
def test_lti_is_mean_of_ltv(tx, case):
    ltv = build(tx, ModelSettings(model="LTV", case=case))
    lti = build(tx, ModelSettings(model="LTI", case=case))
    np.testing.assert_allclose(lti.stiffness(0.3), ltv.mean_stiffness(), rtol=1e-12,
                               atol=1e-12 * np.abs(ltv.mean_stiffness()).max())
    th = np.linspace(0, 2 * np.pi * 34, 50)
    for a, b in zip(lti.meshes, ltv.meshes):
        assert a.a0.orders.tolist() == [0]
        np.testing.assert_array_equal(a.ste(th), b.ste(th))


def test_case_order_structure(tx):
    mesh_order, shaft_i, shaft_j = 918, 34, 27
    for case, k_shaft, e_shaft in (("I", False, False), ("II", False, True),
                                   ("III", True, False), ("IV", True, True)):
        m = build(tx, ModelSettings(case=case)).meshes[0]
        k_off_mesh = [k for k in m.a0.orders if k % mesh_order]
        e_off_mesh = [k for k in m.ste.orders if k % mesh_order]
        assert bool(k_off_mesh) == k_shaft, case
        assert bool(e_off_mesh) == e_shaft, case


def test_damping_override(tx):
    s = build(tx, ModelSettings(damping=2e-4))
    assert all(m.damping == 2e-4 for m in s.meshes)


def test_bad_settings_named(tx):
    with pytest.raises(SpecError) as err:
        build(tx, ModelSettings(model="XYZ", damping=-1.0, case="V"))
    paths = {p.path for p in err.value.problems}
    assert paths == {"model", "damping", "case"}
