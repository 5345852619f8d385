"""The homogeneous LTV equations split into the subsystems that do not couple (docs/model.md §5).

The Floquet multipliers of a train are those of its mean-system modes grouped into classes that
nothing couples: two elastic modes belong together when a mesh row deflects both, when a
stiffness entry (any order) links the rows that deflect them, or when the mean damping (support
damping, the gyroscopic term) links them. For a spur mesh with no offset (h = 0, a1 = 0) the
line-of-action row (a0) and the rocking row (a2) deflect disjoint sets of modes (in-plane and
out-of-plane), so the monodromy matrix is block diagonal: each block can be computed alone, with
the sub-step count of its own stiffness row (the 60 a0 orders of Table 5 cases III/IV instead of
the 2290 a2 orders). Rigid modes have the multiplier 1 (twice each: position and rate);
elastic modes that no mesh and no damping couple to a deflected one are time-invariant, with
the multipliers exp(lambda P) of their own mean eigenvalues.

Each class becomes an :class:`~gearbox.model.system.LTVSystem` in its own modal coordinates
(M = I, the deflected rows W P and the rows' stiffness series only), so every solver takes it
unchanged. Pure numerics, no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from ..core.fourier import FourierSeries
from ..model.system import LTVSystem
from .periodic import rigid_elastic

#: couplings below this fraction of the largest of their kind are rounding of the modal analysis
TINY = 1e-12


@dataclass(frozen=True)
class Block:
    """One class of coupled elastic modes as a system of its own.

    system : LTVSystem in modal coordinates eta (M = I), rows of the meshes not in the class
        zeroed with their stiffness series;  modes : indices into the elastic modes
    """

    system: LTVSystem
    modes: np.ndarray


@dataclass(frozen=True)
class Decomposition:
    """blocks : tuple of Block;  n_rigid : rigid modes;  free_A : (2k, 2k) first-order mean
    generator of the k elastic modes outside every block (time-invariant), at zero speed;
    free_G : (2k, 2k) its gyroscopic part per unit speed [rad/s] (zeros without one)."""

    blocks: tuple
    n_rigid: int
    free_A: np.ndarray
    free_G: np.ndarray

    def free_multipliers(self, speed_hz: float, period: float) -> np.ndarray:
        """exp(lambda P) of the uncoupled elastic modes and 1 for each rigid coordinate."""
        ones = np.ones(2 * self.n_rigid, dtype=complex)
        if self.free_A.size == 0:
            return ones
        if np.any(self.free_G):
            lam = np.linalg.eigvals(self.free_A + 2.0 * np.pi * float(speed_hz) * self.free_G)
        else:
            lam = self._free_eigenvalues   # no gyroscopic part: the same at every speed
        return np.concatenate([ones, np.exp(lam * period)])

    def free_max(self, speeds_hz: np.ndarray, periods: np.ndarray) -> np.ndarray:
        """max |mu| of :meth:`free_multipliers` at many speeds [Hz] with their periods [s] (one
        batched eigen-analysis when the gyroscopic part makes it speed-dependent); 0 where
        there is nothing outside the blocks."""
        f = np.asarray(speeds_hz, dtype=float)
        out = np.full(f.size, 1.0 if self.n_rigid else 0.0)
        if self.free_A.size == 0:
            return out
        if np.any(self.free_G):
            lam = np.linalg.eigvals(self.free_A[None] + (2.0 * np.pi * f)[:, None, None]
                                    * self.free_G[None])
        else:
            lam = np.broadcast_to(self._free_eigenvalues, (f.size, self.free_A.shape[0]))
        mu = np.abs(np.exp(lam * np.asarray(periods, dtype=float)[:, None])).max(axis=1)
        return np.maximum(out, mu)

    @cached_property
    def _free_eigenvalues(self) -> np.ndarray:
        # computed once: a speed map asks at every speed (2000 eigen-analyses of the 40 x 40
        # free part of a Craig-Bampton pair cost a fifth of its Floquet scan)
        return np.linalg.eigvals(self.free_A)


def _components(adj: np.ndarray) -> list:
    n = adj.shape[0]
    seen = np.zeros(n, dtype=bool)
    out = []
    for i in range(n):
        if seen[i]:
            continue
        reach = np.zeros(n, dtype=bool)
        reach[i] = True
        while True:
            new = adj[reach].any(axis=0) | reach
            if np.array_equal(new, reach):
                break
            reach = new
        seen |= reach
        out.append(np.flatnonzero(reach))
    return out


def decompose(system: LTVSystem) -> Decomposition:
    """Split the homogeneous equations of ``system`` into uncoupled classes of elastic modes."""
    rigid, elastic, omega2 = rigid_elastic(system)
    ne, nm = elastic.shape[1], len(system.meshes)
    r = 2 * nm
    W = np.vstack([np.asarray(m.W, dtype=float) for m in system.meshes]) if nm else \
        np.zeros((0, system.n_dof))
    B = W @ elastic                                                           # (r, n_e)
    Cs = elastic.T @ system.support_damping() @ elastic
    G = elastic.T @ np.asarray(system.G1, dtype=float) @ elastic if system.has_gyroscopic \
        else np.zeros((ne, ne))
    Bm = np.abs(B) > TINY * max(np.abs(B).max(initial=0.0), 1e-300)
    Cabs = np.abs(Cs) + np.abs(G)
    Cm = Cabs > TINY * max(Cabs.max(initial=0.0), 1e-300)
    # rows of one mesh couple through a1 (h != 0); a row whose stiffness is identically zero
    # deflects nothing
    Sm = np.zeros((r, r), dtype=bool)
    live = np.zeros(r, dtype=bool)
    for i, m in enumerate(system.meshes):
        a = [np.any(np.abs(s.coefficients) > 0) for s in (m.a0, m.a1, m.a2)]
        live[2 * i] = a[0] or a[1]
        live[2 * i + 1] = a[2] or a[1]
        if a[1]:
            Sm[2 * i, 2 * i + 1] = Sm[2 * i + 1, 2 * i] = True
    Bm &= live[:, None]
    n = r + ne
    adj = np.eye(n, dtype=bool)
    adj[:r, :r] |= Sm
    adj[:r, r:] = Bm
    adj[r:, :r] = Bm.T
    adj[r:, r:] |= Cm
    blocks, in_block = [], np.zeros(ne, dtype=bool)
    for comp in _components(adj):
        rows, modes = comp[comp < r], comp[comp >= r] - r
        if rows.size == 0 or modes.size == 0 or not live[rows].any():
            continue
        in_block[modes] = True
        blocks.append(Block(_block_system(system, elastic[:, modes], omega2[modes], rows,
                                          Cs[np.ix_(modes, modes)], G[np.ix_(modes, modes)]),
                            modes))
    free = np.flatnonzero(~in_block)
    k = free.size
    A = np.zeros((2 * k, 2 * k))
    Gf = np.zeros((2 * k, 2 * k))
    if k:
        C_free = elastic[:, free].T @ system.mean_damping() @ elastic[:, free]
        A[:k, k:] = np.eye(k)
        A[k:, :k] = -np.diag(omega2[free])
        A[k:, k:] = -C_free
        Gf[k:, k:] = -G[np.ix_(free, free)]
    return Decomposition(tuple(blocks), rigid.shape[1], A, Gf)


def _block_system(system, P, omega2, rows, Cs, G):
    """The class of modes P (n x k, M-orthonormal) and mesh rows ``rows`` as an LTVSystem."""
    k = P.shape[1]
    N = system.period_revs
    keep = np.zeros(2 * len(system.meshes), dtype=bool)
    keep[rows] = True
    zero = FourierSeries.zero(N)
    meshes = []
    K_mesh = np.zeros((k, k))
    for i, m in enumerate(system.meshes):
        Wb = np.asarray(m.W, dtype=float) @ P
        k0, k1 = keep[2 * i], keep[2 * i + 1]
        Wb = Wb * np.array([[float(k0)], [float(k1)]])
        term = replace(m, W=Wb, a0=m.a0 if k0 else zero, a1=m.a1 if k0 and k1 else zero,
                       a2=m.a2 if k1 else zero, ste=m.ste if k0 else zero)
        K_mesh += Wb.T @ term.S_mean() @ Wb
        meshes.append(term)
    # the support stiffness in these coordinates is what the mean mesh stiffness leaves of
    # diag(omega^2)
    K_support = np.diag(omega2) - K_mesh
    K_support = 0.5 * (K_support + K_support.T)
    names = tuple(f"mode{j}" for j in range(k))
    return LTVSystem(names, np.eye(k), K_support, tuple(meshes), period_revs=N,
                     speed_ratios=system.speed_ratios, gear_names=system.gear_names,
                     reference_gear=system.reference_gear,
                     C_support=Cs if np.any(Cs) else None,
                     G1=G if np.any(G) else None)
