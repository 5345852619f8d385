"""Published tier: the analytical columns of Tables 2, 3 and 4 of
Vinayak, Singh & Padmanabhan, J. Sound Vib. 185(1), 1-32 (1995), row by row, with the parameter
reading of docs/model.md §7 (examples/config*.toml). Tolerance: 1 % per mode (the reading reproduces
the tables to < 1 %); rigid modes below 1e-3 Hz; rigid-mode counts 1, 4 and 2 (§4.2-4.4).
"""
import pytest

from gearbox.io.description_file import load
from gearbox.reports import published as paper
from gearbox.solve.modes import modal_analysis
from gearbox.solve.reduced import pair_model

_RESULTS = {}


def result(config):
    if config not in _RESULTS:
        _RESULTS[config] = modal_analysis(load(config))
    return _RESULTS[config]


ROWS = [pytest.param(cfg, k, f, id=f"{paper.TABLES[cfg][0].replace(' ', '')}-mode{k + 1}-{f}Hz")
        for cfg, (_, table) in paper.TABLES.items() for k, f in enumerate(table)]


@pytest.mark.parametrize("config, k, paper_hz", ROWS)
def test_natural_frequency_row(config, k, paper_hz):
    ours = result(config).frequencies_hz[k]
    if paper_hz == 0:
        assert ours < 1e-3
    else:
        assert abs(ours - paper_hz) <= 0.01 * paper_hz, f"{ours:.2f} Hz vs paper {paper_hz} Hz"


@pytest.mark.parametrize("config, count", list(paper.RIGID_MODES.items()))
def test_rigid_mode_count(config, count):
    assert result(config).rigid_modes == count
    assert len(result(config).modes) == len(paper.TABLES[config][1])


def test_three_dof_model_config1():
    """§4.2, Fig. 4b, Table 2's 3-DOF column: 656, 1126, 1445 Hz.

    Tolerance 1 Hz: the column is printed to whole hertz (0.5 Hz), and the paper's own 3-DOF and
    12-DOF columns, which it calls "virtually the same", differ by up to 1 Hz (1126 vs 1127).
    """
    f = pair_model(load("config1")).natural_frequencies_hz()
    assert len(f) == len(paper.THREE_DOF_CONFIG1_HZ) == 3
    for ours, ref in zip(f, paper.THREE_DOF_CONFIG1_HZ):
        assert abs(ours - ref) <= 1.0, f"{ours:.2f} Hz vs paper {ref} Hz"


def test_three_dof_model_equals_the_12dof_modes_it_reduces():
    """A gear at mid-span with h = 0: the 3-DOF model is exact for modes 2, 4 and 6 of the 12-DOF
    model (docs/model.md §4), a second method for the same three frequencies."""
    f3 = pair_model(load("config1")).natural_frequencies_hz()
    f12 = result("config1").frequencies_hz
    for ours, full in zip(f3, (f12[1], f12[3], f12[5])):
        assert abs(ours - full) <= 1e-9 * full


# docs/model.md §7: mode types of configuration 1 found with this reading
CONFIG1_KINDS = ["rigid", "torsion", "bending_normal_loa", "bending_along_loa",
                 "bending_normal_loa", "bending_along_loa", "rocking", "rocking", "rocking",
                 "rocking", "axial", "axial"]


@pytest.mark.parametrize("k, kind", list(enumerate(CONFIG1_KINDS)),
                         ids=[f"mode{k + 1}-{kd}" for k, kd in enumerate(CONFIG1_KINDS)])
def test_config1_mode_type(k, kind):
    assert result("config1").modes[k].kind == kind


def test_config1_torsion_mode_is_mesh_dominated():
    """docs/model.md §7: the 656 Hz torsional mode holds about 72 % of its strain energy in the mesh."""
    share = result("config1").modes[1].strain_shares["mesh:mesh"]
    assert 0.70 <= share <= 0.74
