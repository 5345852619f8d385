"""Warm-started GMRES and reused coefficients of accuracy-driven speed maps (cases III/IV).

Each harmonic set's GMRES starts from the previous (smaller, nested) set's mesh deflections, and
a one-DOF map takes the accepted set's coefficients instead of solving that set again. The
reference is LU (``tolerance_solver=None``, ``tolerance=None``): the same sets must be chosen
and every r.m.s. must agree to the solver tolerance.
"""
import numpy as np
import pytest

from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings, build
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.converged import ConvergedSets, converged_rms
from gearbox.solve.galerkin import force_matrix, solve_reduced
from gearbox.solve.harmonic_sets import paper_harmonic_set
from gearbox.solve.krylov import gmres_batched
from gearbox.solve.periodic import two_sided
from gearbox.solve.speed_map import speed_map_of_system

DOF = "pinion.y"
SPEEDS = np.array([8.14, 30.0, 120.0, 660.0])


@pytest.fixture(scope="module", params=["III", "IV"])
def case(request):
    tx = load("config1")
    system = build(tx, ModelSettings(case=request.param))
    # nested sets whose classes (450 to ~900 unknowns) are solved by GMRES, small enough for LU
    sets = tuple(paper_harmonic_set(tx, 4, n, system=system) for n in (2, 3, 4))
    return tx, system, ConvergedSets(sets, 1e-3, ("(4,2)", "(4,3)", "(4,4)"))


def test_warm_started_sets_choose_as_lu_does(case):
    tx, system, family = case
    dof = [system.dof_index(DOF)]
    stats = {}
    rms, index, est, ok = converged_rms(system, SPEEDS, family, dof, statistics=stats)
    rms_lu, index_lu, est_lu, ok_lu = converged_rms(system, SPEEDS, family, dof,
                                                    tolerance_solver=None)
    assert stats["iterative_solves"] > SPEEDS.size and stats["direct_fallbacks"] == 0
    assert stats["max_relative_residual"] <= hb.SPEED_MAP_TOLERANCE
    np.testing.assert_array_equal(index, index_lu)
    np.testing.assert_array_equal(ok, ok_lu)
    assert np.allclose(rms, rms_lu, rtol=1e-10, atol=0)
    assert np.allclose(est, est_lu, rtol=1e-6, atol=1e-11)


def test_one_dof_map_reuses_accepted_coefficients_and_counts_every_solve(case):
    tx, system, family = case
    result = speed_map_of_system(system, SPEEDS, family, (DOF,), stability=None, tx=tx)
    rms_lu, index_lu, _, _ = converged_rms(system, SPEEDS, family, [system.dof_index(DOF)],
                                           tolerance_solver=None)
    assert np.allclose(result.rms, rms_lu, rtol=1e-10, atol=0)
    chosen = [len(result.harmonic_sets[int(i)]) for i in result.set_index]
    assert chosen == [len(family.sets[int(i)]) for i in index_lu]
    # order tracks are the same coefficients: their squares sum to at most the total r.m.s.
    assert np.all(np.sum(result.order_rms ** 2, axis=2) <= result.rms ** 2 * (1 + 1e-9))
    # no solve in the mapping pass, but the statistics count the solves that chose the sets
    s = result.solver
    assert s["iterative_solves"] > SPEEDS.size and s["direct_fallbacks"] == 0
    assert 0 < s["max_iterations"] and 0 < s["max_relative_residual"] <= hb.SPEED_MAP_TOLERANCE


def test_initial_guess_from_smaller_set_gives_lu_solution_in_fewer_steps(case):
    """solve_reduced started from the (4,3) deflections solves the (4,4) set to the tolerance
    in fewer GMRES steps than from zero; both against LU."""
    tx, system, family = case
    prep = hb.prepare(system)
    w0 = 2 * np.pi * SPEEDS / system.period_revs
    C = prep.elastic[[system.dof_index(DOF)]]

    def run(j, reduced=None, tolerance=hb.SPEED_MAP_TOLERANCE):
        hs = two_sided(family.sets[j].orders)
        stats = {}
        q = solve_reduced(prep, hs, w0, C, force_matrix(prep, hs), tolerance, stats, reduced)
        return q, stats

    small = {}
    run(1, small)
    assert small["z"].shape[0] == SPEEDS.size and small["orders"].size > 0
    cold_q, cold = run(2)
    warm_q, warm = run(2, small)
    lu_q, _ = run(2, tolerance=None)
    scale = np.abs(lu_q).max(axis=2, keepdims=True)
    assert np.abs(warm_q - lu_q).max() < 1e-10 * scale.max()
    assert np.all(np.abs(warm_q - lu_q) <= 1e-10 * scale)
    assert np.all(np.abs(cold_q - lu_q) <= 1e-10 * scale)
    assert warm["max_iterations"] < cold["max_iterations"]


def test_gmres_initial_guess():
    """An exact guess needs no step and is returned; a near one needs fewer than zero does."""
    rng = np.random.default_rng(7)
    S, N = 4, 30
    A = np.eye(N) + 0.4 * (rng.standard_normal((S, N, N)) + 1j * rng.standard_normal((S, N, N))) \
        / np.sqrt(N)
    b = rng.standard_normal((S, N)) + 1j * rng.standard_normal((S, N))
    ref = np.linalg.solve(A, b[..., None])[..., 0]

    def op(v, a):
        return np.einsum("sij,sj->si", A[a], v)

    x, rel, its = gmres_batched(op, lambda v, a: v, b, tolerance=1e-12, max_iterations=N,
                                x0=ref)
    assert np.all(its == 0) and np.all(rel <= 1e-12) and np.array_equal(x, ref)
    near = ref * (1 + 1e-4 * rng.standard_normal((S, N)))
    x, rel, its_near = gmres_batched(op, lambda v, a: v, b, tolerance=1e-12, max_iterations=N,
                                     x0=near)
    _, _, its_zero = gmres_batched(op, lambda v, a: v, b, tolerance=1e-12, max_iterations=N)
    assert np.abs(x - ref).max() < 1e-10 * np.abs(ref).max() and np.all(rel <= 1e-12)
    assert np.all(its_near < its_zero)
