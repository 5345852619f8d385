"""GMRES on the real form of a conjugate-symmetric harmonic class (gearbox.solve.galerkin_gmres).

A class closed under k -> -k (configuration 1, cases III/IV: every order couples to every other)
is solved by real GMRES on half of the unknowns. The references are built here from the
definitions, independently of the solver: the dense reduced matrix G = I + R dS (I + i w0 l D)
with R_k = B (Omega^2 - (k w0)^2 + i k w0 C)^-1 B^T, solved by LU, and complex GMRES on the
whole two-sided class with the same block preconditioner (the previous form of the solve),
whose step counts the real form must reproduce.
"""
import numpy as np
import pytest

from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings, build
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.galerkin import force_matrix, forced_part, solve_reduced
from gearbox.solve.galerkin_gmres import preconditioner_gcd, sparse_toeplitz
from gearbox.solve.harmonic_sets import paper_harmonic_set
from gearbox.solve.krylov import gmres_batched
from gearbox.solve.periodic import two_sided

SPEEDS = np.array([8.14, 24.2, 48.5, 120.0, 660.0])


@pytest.fixture(scope="module", params=["III", "IV"])
def reduced_system(request):
    """Dense reduced system of the (4, 2) set at SPEEDS, from the definitions."""
    tx = load("config1")
    system = build(tx, ModelSettings(case=request.param))
    prep = hb.prepare(system)
    hs = two_sided(paper_harmonic_set(tx, 4, 2, system=system).orders)
    F = force_matrix(prep, hs)
    f_eta = (prep.elastic.T @ F).T                                    # (n_hs, n_e)
    sub = forced_part(prep, f_eta)
    assert sub.rank == 1 and np.array_equal(-hs[::-1], hs)            # one row, a symmetric class
    w0 = 2 * np.pi * SPEEDS / system.period_revs
    A = sparse_toeplitz(sub, hs).toarray()
    n_e = prep.n_elastic
    G, P = [], []
    for w in w0:
        om = hs * w
        Z = (np.diag(prep.omega2)[None] - om[:, None, None] ** 2 * np.eye(n_e)
             + 1j * om[:, None, None] * prep.C_modal[None])
        Hb = np.linalg.solve(Z, np.broadcast_to(sub.B.T, (hs.size,) + sub.B.T.shape))
        R = (sub.B @ Hb)[:, 0, 0]                                     # (n_hs,)
        Hf = np.linalg.solve(Z, f_eta[..., None])[..., 0]
        P.append((sub.B @ Hf.T)[0])
        E = 1 + 1j * w * hs * sub.D[0]
        G.append(np.eye(hs.size) + R[:, None] * A * E[None, :])
    return system, prep, hs, w0, np.array(G), np.array(P), preconditioner_gcd(sub)


def test_real_form_reaches_the_lu_solution_in_the_steps_of_complex_gmres(reduced_system):
    system, prep, hs, w0, G, P, gp = reduced_system
    z_lu = np.linalg.solve(G, P[..., None])[..., 0]
    # complex GMRES on the whole class, preconditioned with the blocks k = l mod g_p
    same = (hs[:, None] - hs[None, :]) % gp == 0
    Minv = np.linalg.inv(np.where(same[None], G, 0.0))
    z_c, rel_c, its_c = gmres_batched(lambda v, a: np.einsum("sij,sj->si", G[a], v),
                                      lambda v, a: np.einsum("sij,sj->si", Minv[a], v), P,
                                      tolerance=hb.SPEED_MAP_TOLERANCE)
    assert np.all(rel_c <= hb.SPEED_MAP_TOLERANCE)
    C = prep.elastic[[system.dof_index("pinion.y")]]
    F = force_matrix(prep, hs)
    stats, red = {}, {}
    q = solve_reduced(prep, hs, w0, C, F, hb.SPEED_MAP_TOLERANCE, stats, red)
    q_lu = solve_reduced(prep, hs, w0, C, F, None)
    z = red["z"][..., 0]                                              # (S, n_hs): every order
    assert np.array_equal(red["orders"], hs)
    scale = np.abs(z_lu).max(axis=1, keepdims=True)
    assert np.all(np.abs(z - z_lu) <= 1e-10 * scale)
    assert np.all(np.abs(q - q_lu) <= 1e-10 * np.abs(q_lu).max(axis=2, keepdims=True))
    # conjugate symmetry of the returned deflections (half of them solved, the rest mirrored;
    # the self-conjugate block k = 0 mod g_p holds both k and -k, symmetric to rounding)
    mirrored = hs % gp != 0
    assert np.array_equal(z[:, ::-1][:, mirrored], np.conj(z[:, mirrored]))
    assert np.all(np.abs(z[:, ::-1] - np.conj(z)) <= 1e-12 * scale)
    # the same Krylov process: the same number of steps (one more or fewer by rounding at the
    # stopping test), and the same residual level
    assert stats["direct_fallbacks"] == 0
    assert abs(stats["max_iterations"] - int(its_c.max())) <= 1
    assert 0 < stats["max_relative_residual"] <= hb.SPEED_MAP_TOLERANCE


def test_real_gmres_solves_a_real_linear_system():
    """z -> A z + B conj(z) is real-linear only: GMRES on the float view of z solves it (the
    reference: the equivalent real system of twice the size, by LU)."""
    rng = np.random.default_rng(11)
    S, N = 3, 25
    A = np.eye(N) + 0.3 * (rng.standard_normal((S, N, N)) + 1j * rng.standard_normal((S, N, N))) \
        / np.sqrt(N)
    B = 0.2 * (rng.standard_normal((S, N, N)) + 1j * rng.standard_normal((S, N, N))) / np.sqrt(N)
    b = rng.standard_normal((S, N)) + 1j * rng.standard_normal((S, N))

    def op(v, a):
        z = v.view(complex)
        out = np.einsum("sij,sj->si", A[a], z) + np.einsum("sij,sj->si", B[a], np.conj(z))
        return np.ascontiguousarray(out).view(float)

    x, rel, its = gmres_batched(op, lambda v, a: v, b.view(float), tolerance=1e-12,
                                max_iterations=2 * N)
    assert x.dtype == float and np.all(rel <= 1e-12)
    # the real 2N x 2N form: [Re; Im] of A z + B conj z
    Ar, Ai, Br, Bi = A.real, A.imag, B.real, B.imag
    M = np.block([[Ar + Br, -Ai + Bi], [Ai + Bi, Ar - Br]])
    ref = np.linalg.solve(M, np.concatenate([b.real, b.imag], axis=1)[..., None])[..., 0]
    z = x.view(complex)
    assert np.abs(np.concatenate([z.real, z.imag], axis=1) - ref).max() < 1e-10 * np.abs(ref).max()


def test_speed_chunks_reuse_each_class_plan(reduced_system, monkeypatch):
    """With a memory budget of one or two speeds per chunk, the layout and operator made at the
    first chunk serve the others: the same solution as one chunk for all speeds."""
    from gearbox.solve import galerkin
    system, prep, hs, w0, G, P, gp = reduced_system
    C = prep.elastic[[system.dof_index("pinion.y")]]
    F = force_matrix(prep, hs)
    whole = solve_reduced(prep, hs, w0, C, F, hb.SPEED_MAP_TOLERANCE)
    monkeypatch.setattr(galerkin, "_MEMORY_ELEMENTS", hs.size * 40 * 2)
    stats = {}
    chunked = solve_reduced(prep, hs, w0, C, F, hb.SPEED_MAP_TOLERANCE, stats)
    assert stats["iterative_solves"] == w0.size
    assert np.all(np.abs(chunked - whole) <= 1e-11 * np.abs(whole).max(axis=2, keepdims=True))
