"""Right-preconditioned GMRES for many independent linear systems at once (one per speed).

The harmonic-balance speed map solves A_s x_s = b_s for hundreds of speeds s with the same
structure; running the Arnoldi process for all of them together turns every operator application
into one matrix-matrix product. Givens rotations (complex form) give each system's residual norm
at every step; each system stops at its own step count. With right preconditioning the GMRES
residual is the residual of the original system, so the tolerance is on ||b - A x|| / ||b||; the
caller re-checks it on the returned x. The arrays may be real: then the process runs in real
arithmetic (real inner products and rotations), as it must for an operator that is only
real-linear (e.g. z -> A z + B conj(z), a complex vector seen as its real and imaginary parts).
Pure numerics: no I/O.
"""
from __future__ import annotations

from typing import Callable

import numpy as np


def gmres_batched(apply_operator: Callable, apply_preconditioner: Callable, b: np.ndarray, *,
                  tolerance: float, max_iterations: int = 60, restarts: int = 3,
                  x0: np.ndarray | None = None):
    """Solve A_s x_s = b_s for every s with GMRES(max_iterations), preconditioner M_s ~ A_s.

    Parameters
    ----------
    apply_operator, apply_preconditioner : callable ``(x, active) -> y``
        x (n_active, N) complex; active the indices of the systems in x. Return A_s x_s and
        M_s^-1 x_s, same shape.
    b : ndarray of complex or float, shape (S, N)
        With float, x, the Krylov basis and the operators' arguments are float too.
    tolerance : float
        Target relative residual ||b - A x|| / ||b||.
    max_iterations : int
        Krylov dimension per cycle.
    restarts : int
        Further cycles started from the current residual for systems not yet converged.
    x0 : ndarray (S, N), optional
        Initial guesses (default 0). The tolerance stays relative to ||b||, so a guess close to
        the solution needs fewer steps (none when it already meets the tolerance); the result
        is the same to the tolerance.

    Returns
    -------
    x : ndarray (S, N)
    relative_residual : ndarray (S,)
        ||b - A x|| / ||b||, recomputed from x (0 where b = 0; NaN after a breakdown).
    iterations : ndarray of int (S,)
        Krylov steps (preconditioned operator applications) used per system.
    """
    S, N = b.shape
    x = np.zeros_like(b)
    bnorm = np.linalg.norm(b, axis=1)
    iterations = np.zeros(S, dtype=np.int64)
    rel = np.zeros(S)
    active = np.nonzero(bnorm > 0)[0]
    r = b[active]
    if x0 is not None and active.size:
        x[active] = x0[active]
        r = b[active] - apply_operator(x[active], active)
        rel[active] = np.linalg.norm(r, axis=1) / bnorm[active]
        keep = ~(rel[active] <= tolerance)
        active, r = active[keep], r[keep]
    for _ in range(1 + int(restarts)):
        if active.size == 0:
            break
        dx, used = _cycle(apply_operator, apply_preconditioner, r, active,
                          tolerance * bnorm[active], int(max_iterations))
        x[active] += dx
        iterations[active] += used
        r = b[active] - apply_operator(x[active], active)
        rel[active] = np.linalg.norm(r, axis=1) / bnorm[active]
        keep = ~(rel[active] <= tolerance)       # NaN (breakdown) is not converged
        active, r = active[keep], r[keep]
    return x, rel, iterations


def _cycle(apply_operator, apply_preconditioner, r0, active, target, m):
    """One GMRES(m) cycle from residual r0 (n, N); returns (correction, steps used).

    Systems that meet their target leave the batch (their correction is formed from their own
    Arnoldi basis then, the same as at the end of the cycle), once they make up a fifth of it:
    the operator is then applied only to the systems still iterating."""
    n, N = r0.shape
    beta = np.linalg.norm(r0, axis=1)
    dt = r0.dtype                       # complex, or float for a real-linear operator
    real = not np.iscomplexobj(r0)
    V = np.zeros((n, m + 1, N), dtype=dt)
    V[:, 0] = r0 / beta[:, None]
    Hs = np.zeros((n, m + 1, m), dtype=dt)
    cs, sn = np.zeros((n, m)), np.zeros((n, m), dtype=dt)
    g = np.zeros((n, m + 1), dtype=dt)
    g[:, 0] = beta
    steps = np.full(n, m)
    done = np.zeros(n, dtype=bool)
    live = np.arange(n)                 # the systems in the working arrays, by their row
    dx = np.zeros((n, N), dtype=dt)
    tiny = np.finfo(float).tiny
    for j in range(m):
        w = apply_operator(apply_preconditioner(V[:, j], active[live]), active[live])
        h = np.zeros((live.size, j + 2), dtype=dt)
        for _ in range(2):              # classical Gram-Schmidt, twice (orthogonal to rounding)
            if real:
                c = (V[:, :j + 1] @ w[..., None])[..., 0]
            else:
                c = np.conj(V[:, :j + 1] @ np.conj(w)[..., None])[..., 0]
            w = w - (c[:, None, :] @ V[:, :j + 1])[:, 0]
            h[:, :j + 1] += c
        hn = np.linalg.norm(w, axis=1)
        h[:, j + 1] = hn
        V[:, j + 1] = w / np.where(hn > tiny, hn, 1.0)[:, None]
        for i in range(j):              # previous rotations on the new column
            a, bb = h[:, i].copy(), h[:, i + 1].copy()
            h[:, i] = cs[:, i] * a + sn[:, i] * bb
            h[:, i + 1] = -np.conj(sn[:, i]) * a + cs[:, i] * bb
        a, bb = h[:, j], h[:, j + 1]
        den = np.sqrt(np.abs(a) ** 2 + np.abs(bb) ** 2)
        den = np.where(den > tiny, den, 1.0)
        phase = np.where(np.abs(a) > tiny, a / np.where(np.abs(a) > tiny, np.abs(a), 1.0), 1.0)
        cs[:, j] = np.abs(a) / den
        sn[:, j] = phase * np.conj(bb) / den
        h[:, j] = phase * den
        h[:, j + 1] = 0.0
        g[:, j + 1] = -np.conj(sn[:, j]) * g[:, j]
        g[:, j] = cs[:, j] * g[:, j]
        Hs[:, :j + 2, j] = h
        newly = ~done & ((np.abs(g[:, j + 1]) <= target[live]) | (hn <= tiny))
        steps[live[newly]] = j + 1
        done |= newly
        if done.all():
            break
        if j + 1 < m and done.sum() * 5 >= live.size:       # the finished leave the batch
            _corrections(dx, live[done], steps, Hs[done], g[done], V[done])
            keep = ~done
            live = live[keep]
            Vn = np.empty((live.size, m + 1, N), dtype=dt)
            Vn[:, :j + 2] = V[keep, :j + 2]
            V, Hs, cs, sn, g = Vn, Hs[keep], cs[keep], sn[keep], g[keep]
            done = done[keep]
    _corrections(dx, live, steps, Hs, g, V)
    return apply_preconditioner(dx, active), steps


def _corrections(dx, rows, steps, Hs, g, V):
    """dx[rows] = V_k y_k with R_k y_k = g_k (k = each system's steps), upper triangular."""
    k_of = steps[rows]
    for k in np.unique(k_of):
        sel = np.nonzero(k_of == k)[0]
        R = Hs[sel, :k, :k]
        y = np.linalg.solve(R, g[sel, :k, None])[..., 0]         # k small
        dx[rows[sel]] = (y[:, None, :] @ V[sel, :k])[:, 0]
