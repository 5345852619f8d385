"""Analytic tier for the model: closed forms and invariants of the assembled matrices.

- single-mesh torsional frequency sqrt(k / m_e) / 2 pi with stiff supports;
- the mesh matrix of eq. (15) in closed low-rank form against direct quadrature of the integral;
- the beam terms of eq. (19) against an independent Euler-beam condensation;
- M, K symmetric, K positive semi-definite, rigid modes in the null space of every mesh.
"""
import math

import numpy as np
import pytest
from conftest import pair_dict

from gearbox.io.description_file import load
from gearbox.model.assembly import (assemble_mass, assemble_stiffness, assemble_support,
                                    build_system, mesh_stiffness_matrix, mesh_w_rows,
                                    shaft_closed_form, shaft_fe_condensed, stiffness_coefficients)
from gearbox.model.kinematics import common_period_revs, mesh_geometry, speed_ratios
from gearbox.model.validation import transmission_from_dict
from gearbox.solve.modes import modal_analysis
from gearbox.solve.reduced import pair_model


def test_single_mesh_torsional_frequency():
    """With near-rigid shafts and bearings the only soft mode is torsion at sqrt(k/m_e)."""
    tx = transmission_from_dict(pair_dict(shaft_d=0.5, bearing=(1e16, 1e16, 1e16), K=1e8))
    g1, g2 = tx.gears
    J1, J2 = g1.inertia()[2], g2.inertia()[2]
    r1, r2 = g1.base_radius, g2.base_radius
    me = 1.0 / (r1 ** 2 / J1 + r2 ** 2 / J2)
    k = tx.meshes[0].mean_stiffness
    # the mesh force has a cos(alpha) component along the torque arm only through p; for a spur
    # mesh the compression from theta_z is r_b theta_z exactly, so k acts on r_b.
    expected = math.sqrt(k / me) / (2 * math.pi)
    f = modal_analysis(tx).frequencies_hz
    assert f[0] == 0.0
    assert f[1] == pytest.approx(expected, rel=1e-4)


def _quadrature_mesh_matrix(tx, mesh, K, gamma, h, n=8):
    """Direct Gauss-Legendre quadrature of eq. (15): integral of K w(s)^T w(s) over the line."""
    geo = mesh_geometry(tx, mesh)
    x, wts = np.polynomial.legendre.leggauss(n)
    s = h + 0.5 * gamma * x
    idx_i = slice(0, 6)
    nd = 6 * len(tx.gears)
    out = np.zeros((nd, nd))
    ii = tx.gear_names.index(mesh.gears[0]) * 6
    jj = tx.gear_names.index(mesh.gears[1]) * 6
    for sk, wk in zip(s, wts):
        ui = geo.r_i * geo.e + sk * geo.q
        uj = -geo.r_j * geo.e + sk * geo.q
        w = np.zeros(nd)
        w[ii:ii + 6] = np.concatenate([geo.p, np.cross(ui, geo.p)])
        w[jj:jj + 6] = -np.concatenate([geo.p, np.cross(uj, geo.p)])
        out += 0.5 * gamma * wk * K * np.outer(w, w)
    return out


@pytest.mark.parametrize("helix, offset", [(0.0, 0.0), (0.0, 0.004), (20.0, 0.0), (-15.0, 0.003)])
def test_mesh_matrix_closed_form_equals_quadrature(helix, offset):
    tx = transmission_from_dict(pair_dict(helix=helix, offset=offset))
    m = tx.meshes[0]
    Kc = mesh_stiffness_matrix(tx, m)
    Kq = _quadrature_mesh_matrix(tx, m, m.stiffness_per_length, m.contact_length, m.offset)
    assert np.max(np.abs(Kc - Kq)) <= 1e-9 * np.max(np.abs(Kq))


def test_spur_mesh_scalars():
    """Spur, h = 0: k = K Gamma along p, torsion k r_b^2, rocking K Gamma^3/12 about z x p."""
    tx = transmission_from_dict(pair_dict(pressure=0.0))
    m = tx.meshes[0]
    Km = mesh_stiffness_matrix(tx, m)
    geo = mesh_geometry(tx, m)
    k = m.stiffness_per_length * m.contact_length
    assert geo.p @ Km[:3, :3] @ geo.p == pytest.approx(k, rel=1e-12)
    assert Km[5, 5] == pytest.approx(k * tx.gears[0].base_radius ** 2, rel=1e-12)
    axis = np.cross([0, 0, 1.0], geo.p)
    assert axis @ Km[3:6, 3:6] @ axis == pytest.approx(m.stiffness_per_length * m.contact_length ** 3 / 12,
                                                       rel=1e-12)


def _beam_condensation(E, I, a, b, n_el=40):
    """Independent check: a fine Euler-beam mesh of one plane (w, w'), pinned ends, condensed by
    solving for unit displacements of the gear node (no shared code with gearbox.model.assembly)."""
    L = a + b
    nodes = np.unique(np.concatenate([np.linspace(0, a, n_el + 1), np.linspace(a, L, n_el + 1)]))
    n = 2 * nodes.size
    K = np.zeros((n, n))
    for k in range(nodes.size - 1):
        h = nodes[k + 1] - nodes[k]
        ke = E * I / h ** 3 * np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                                        [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]])
        K[2 * k:2 * k + 4, 2 * k:2 * k + 4] += ke
    g = int(np.argmin(abs(nodes - a)))
    fixed = [0, n - 2]                               # pinned: deflection zero at both bearings
    master = [2 * g, 2 * g + 1]
    free = [i for i in range(n) if i not in fixed + master]
    Kc = np.zeros((2, 2))
    for c in range(2):
        u = np.zeros(n)
        u[master[c]] = 1.0
        rhs = -K[np.ix_(free, master)] @ u[master]
        u[free] = np.linalg.solve(K[np.ix_(free, free)], rhs)
        Kc[:, c] = (K @ u)[master]
    return Kc


@pytest.mark.parametrize("a, b", [(0.1, 0.1), (0.06, 0.14), (0.15, 0.05)])
def test_eq19_against_beam_condensation(a, b):
    d = pair_dict(a=a, b=b, model="paper")
    tx = transmission_from_dict(d)
    s = tx.shafts[0]
    Ks = shaft_closed_form(s, a, b)
    ref = _beam_condensation(s.youngs_modulus, s.section_second_moment, a, b)
    # x-z plane: (x, theta_y) with theta_y = dx/dz
    tol = 1e-9 * np.abs(ref).max()
    np.testing.assert_allclose(Ks[np.ix_([0, 4], [0, 4])], ref, rtol=1e-9, atol=tol)
    # y-z plane: (y, -theta_x)
    S = np.diag([1.0, -1.0])
    np.testing.assert_allclose(Ks[np.ix_([1, 3], [1, 3])], S @ ref @ S, rtol=1e-9, atol=tol)


def test_fe_shaft_with_rigid_bearings_equals_eq19():
    a, b = 0.07, 0.13
    d = pair_dict(a=a, b=b, bearing=(1e20, 1e20, 0.0))
    s = transmission_from_dict(d).shafts[0]
    _, Kfe = shaft_fe_condensed(s)
    Ks = shaft_closed_form(s, a, b)
    bend = [0, 1, 3, 4]
    np.testing.assert_allclose(Kfe[np.ix_(bend, bend)], Ks[np.ix_(bend, bend)], rtol=1e-6,
                               atol=1e-6 * np.abs(Ks).max())


@pytest.mark.parametrize("config", ["config1", "config2", "config3"])
def test_matrices_symmetric_and_psd(config):
    tx = load(config)
    M, K = assemble_mass(tx), assemble_stiffness(tx)
    assert np.allclose(M, M.T) and np.all(np.linalg.eigvalsh(M) > 0)
    assert np.max(np.abs(K - K.T)) <= 1e-12 * np.max(np.abs(K))
    assert np.linalg.eigvalsh(K).min() >= -1e-9 * np.abs(K).max()


@pytest.mark.parametrize("helix", [0.0, 25.0])
def test_rigid_rotation_in_null_space_of_every_mesh(helix):
    tx = transmission_from_dict(pair_dict(helix=helix))
    ratios = speed_ratios(tx)
    q = np.zeros(12)
    q[5] = 1.0
    q[11] = float(ratios["wheel"]) * 1.0   # opposite sense, Z1/Z2
    W = mesh_w_rows(tx, tx.meshes[0])
    # nominal rotation: theta_wheel = -Z1/Z2 theta_pinion, so the mesh does not deform
    assert np.max(np.abs(W @ q)) <= 1e-12
    assert np.max(np.abs(assemble_stiffness(tx) @ q)) <= 1e-6


def test_three_dof_equals_12dof_line_of_action_modes():
    """Gear at mid-span, h = 0: the 3-DOF modes are exactly three of the 12-DOF modes."""
    tx = load("config1")
    f12 = modal_analysis(tx).frequencies_hz
    f3 = pair_model(tx).natural_frequencies_hz()
    for f in f3:
        assert np.min(np.abs(f12 - f)) <= 1e-9 * f


def test_common_period_27_34():
    tx = load("config1")
    r = speed_ratios(tx)
    assert common_period_revs(r) == 34
    assert build_system(tx).period_revs == 34


def test_stiffness_coefficients_low_rank_form():
    a0, a1, a2 = stiffness_coefficients(2.0, 0.03, 0.004)
    assert (a0, a1) == pytest.approx((0.06, 0.06 * 0.004))
    assert a2 == pytest.approx(2.0 * (0.03 * 0.004 ** 2 + 0.03 ** 3 / 12))


def test_support_matrix_scale_factor_applies_to_rocking_only():
    tx = load("config1")
    K = assemble_support(tx)
    d = pair_dict(a=0.0996, b=0.0996, model="paper", shaft_d=0.02,
                  bearing=(1e11, 1e11, 1e11))
    d["shafts"][0]["stiffness_scale"] = {"rocking": 0.5}
    K2 = assemble_support(transmission_from_dict(d))
    K1 = assemble_support(transmission_from_dict(pair_dict(a=0.0996, b=0.0996, model="paper",
                                                           shaft_d=0.02, bearing=(1e11, 1e11, 1e11))))
    assert K2[3, 3] == pytest.approx(0.5 * K1[3, 3]) and K2[0, 0] == pytest.approx(K1[0, 0])
    assert K2[9, 9] == pytest.approx(K1[9, 9])
    assert K[3, 3] > 0
