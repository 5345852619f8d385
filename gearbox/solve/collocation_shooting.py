"""Shooting over a whole period with the exponential-collocation sub-step maps (docs/model.md §5).

The exponential collocation of :class:`gearbox.transient.integrators.SubstepMaps` (order 6, mean
system exact, only the rank-2-per-mesh stiffness variation collocated) turns one sub-step into an
affine map x -> T_j x + b_j that depends on the mesh functions at the nodes only. Over a period
P of the coefficients, the product of these maps gives

- the monodromy matrix Phi = T_{n-1} ... T_0 (Floquet multipliers eig(Phi), exact to the
  method's order: no part of the stiffness is left out, however long P is), and
- the periodic solution x_0 = (I - Phi)^-1 x_p, x_p the image of 0 under the composed affine
  map, and from it the state at every sub-step: the response waveform over P.

The sub-step count follows the highest harmonic of the mesh functions (``max_phase_step`` rad of
its phase per sub-step), not the natural frequencies: about ten sub-steps per mesh cycle, so a
full common period of configuration 1 (918 mesh cycles) takes some ten thousand sub-steps,
built in batches and multiplied as a binary tree (log2 n batched products).

Rigid modes of the mean system are not deflected by any mesh (checked by
:func:`gearbox.solve.periodic.rigid_elastic`) and carry no STE force; they are projected out,
as are elastic modes no mesh deflects (undamped, unforced, multiplier of modulus 1), so Phi and
x_0 are in the coordinates [eta, eta'] of the mesh-deflecting elastic modes (M-orthonormal).

Used as the independent time-domain reference of the accuracy-driven harmonic sets
(:mod:`gearbox.solve.converged`), checked against DOP853 shooting
(:func:`gearbox.solve.shooting.periodic_solution`). Pure numerics, no I/O; numpy only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.errors import Problem, SolverError, SpecError
from ..model.system import LTVSystem
from ..transient.integrators import (CoefficientTable, CollocationMatrices, ModalModel, SubstepMaps,
                                     lobatto_nodes)
from .periodic import rigid_elastic


@dataclass(frozen=True, eq=False)
class PeriodicWaveform:
    """Periodic response sampled at the sub-step ends of one period.

    t : (n,) [s];  q : (n_dofs, n) [m, rad] of the requested DOFs;  period [s];
    monodromy : (2 n_e, 2 n_e) in [eta, eta'];  max_multiplier : max |eig(monodromy)|.
    """

    t: np.ndarray
    q: np.ndarray
    period: float
    monodromy: np.ndarray
    max_multiplier: float

    def coefficients(self) -> np.ndarray:
        """Two-sided Fourier coefficients over the period by FFT, shape (n_dofs, n); entry k
        (numpy FFT order) is the coefficient of exp(i 2 pi k t / period)."""
        return np.fft.fft(self.q, axis=1) / self.q.shape[1]


class CollocationShooting:
    """Products of the sub-step maps of one system at many speeds.

    Parameters
    ----------
    system : LTVSystem
    order : {2, 4, 6}
        Collocation order (default 6).
    max_phase_step : float
        Largest phase advance [rad] of the highest significant mesh-function harmonic per
        sub-step (default 1.0).
    """

    def __init__(self, system: LTVSystem, *, order: int = 6, max_phase_step: float = 1.0):
        if not (isinstance(max_phase_step, (int, float)) and 0 < max_phase_step <= 3.0):
            raise SpecError([Problem("max_phase_step", "must be in (0, 3] rad", max_phase_step)])
        self.system = system
        self.nodes = lobatto_nodes(order)
        self.max_phase_step = float(max_phase_step)
        self.table = CoefficientTable(system.meshes)
        self.model = ModalModel(system, np.zeros(0, dtype=np.int64))
        self.rate = self.table.max_rate()
        _, elastic, _ = rigid_elastic(system)
        # elastic modes that no mesh deflects carry no force and no variation: their (undamped)
        # motion is decoupled and zero in the periodic solution, and a multiplier of exactly
        # modulus 1 would make I - Phi singular; they are projected out with the rigid modes
        W = np.vstack([np.asarray(m.W, dtype=float) for m in system.meshes]) \
            if system.meshes else np.zeros((0, system.n_dof))
        B = np.abs(W @ elastic)
        touched = B.max(axis=0, initial=0.0) > 1e-12 * max(B.max(initial=0.0), 1e-300)
        # ... unless the damping couples them to a mode a mesh deflects (non-proportional
        # support damping): then they move with it and stay in
        Cm = np.abs(elastic.T @ system.mean_damping() @ elastic)
        if system.has_gyroscopic:
            Cm = Cm + np.abs(elastic.T @ np.asarray(system.G1, dtype=float) @ elastic)
        coupled = Cm > 1e-12 * max(Cm.max(initial=0.0), 1e-300)
        while True:
            grown = touched | coupled[touched].any(axis=0)
            if grown.sum() == touched.sum():
                break
            touched = grown
        elastic = elastic[:, touched]
        n = system.n_dof
        PeTM = elastic.T @ np.asarray(system.M, dtype=float)
        Z = np.zeros_like(PeTM)
        self._to_elastic = np.block([[PeTM, Z], [Z, PeTM]])             # (2n_e, 2n)
        self._from_elastic = np.block([[elastic, Z.T], [Z.T, elastic]])  # (2n, 2n_e)
        self._elastic = elastic
        self._n = n
        self._grids: dict = {}        # mesh functions on the node grid, by sub-step count

    def _grid(self, n_sub: int) -> np.ndarray:
        """The mesh functions at the nodes of n_sub equal sub-steps over the common period.

        Over the whole period the sub-step count is period_revs 2 pi rate / max_phase_step at
        every speed, so a scan's exact evaluations (a Floquet map at dozens of speeds) share one
        grid: made once (read-only), the same values as made at each speed."""
        g = self._grids.get(n_sub)
        if g is None:
            if len(self._grids) >= 4:
                self._grids.clear()
            g = self.table.values_on_grid(n_sub, self.nodes)
            g.setflags(write=False)
            self._grids[n_sub] = g
        return g

    def substeps(self, period: float, speed_hz: float) -> int:
        """Sub-steps over ``period`` [s] at a speed [Hz]."""
        f = abs(float(speed_hz))
        if f * self.rate <= 0:
            return 1
        h = self.max_phase_step / (2.0 * math.pi * f * self.rate)
        return max(1, math.ceil(period / h))

    def _maps(self, period: float, speed_hz: float, forced: bool):
        n_sub = self.substeps(period, speed_hz)
        h = period / n_sub
        model = self.model.at_speed(float(speed_hz))      # Omega G1 at this speed, if any
        mats = CollocationMatrices(model, h, self.nodes)
        maps = SubstepMaps(mats, model.Cz, len(self.system.meshes), self.table.means)
        a = 2.0 * math.pi * float(speed_hz)
        ste = np.zeros(len(self.system.meshes))
        torque = np.zeros(0)
        Ts, bs = [], []
        full = abs(a * period - self.table.period_rad) <= 1e-12 * self.table.period_rad
        # over the whole common period the node angles are a uniform grid: FFT evaluation
        grid = self._grid(n_sub) if full else None
        for j0 in range(0, n_sub, 512):
            p = min(n_sub, j0 + 512) - j0
            if grid is not None:
                vals = grid[j0:j0 + p]
            else:
                tau = (np.arange(j0, j0 + p)[:, None] + self.nodes[None, :]) * h
                vals = self.table.values(a * tau)
            if not forced:
                vals = vals.copy()
                vals[..., 3:] = 0.0                  # e, a0 e, a1 e: the homogeneous equations
            T, b = maps.maps(vals, ste, torque, "add")
            Ts.append(T)
            bs.append(b)
        return np.concatenate(Ts), np.concatenate(bs), h

    @staticmethod
    def _compose(T: np.ndarray, b: np.ndarray):
        """(Phi, x_p) of the maps applied in order 0, 1, ...: a binary tree of batched products."""
        while T.shape[0] > 1:
            if T.shape[0] % 2:
                T = np.concatenate([T, np.eye(T.shape[1])[None]])
                b = np.concatenate([b, np.zeros((1, b.shape[1]))])
            T1, T2, b1, b2 = T[0::2], T[1::2], b[0::2], b[1::2]
            b = (T2 @ b1[..., None])[..., 0] + b2
            T = T2 @ T1
        return T[0], b[0]

    def monodromy(self, speed_hz: float, period: float) -> np.ndarray:
        """Phi over ``period`` [s] in elastic [eta, eta'] coordinates (homogeneous equations)."""
        T, b, _ = self._maps(period, speed_hz, forced=False)
        Phi, _ = self._compose(T, b)
        return self._to_elastic @ Phi @ self._from_elastic

    def max_multiplier(self, speed_hz: float, period: float) -> float:
        """max |Floquet multiplier| over ``period`` [s] (elastic modes)."""
        mu = np.linalg.eigvals(self.monodromy(speed_hz, period))
        return float(np.abs(mu).max()) if mu.size else 0.0

    def periodic_response(self, speed_hz: float, period: float, dofs) -> PeriodicWaveform:
        """The periodic solution over ``period`` [s] (a period of the stiffness and of the STE
        force, e.g. the common period period_revs / f), sampled at every sub-step start."""
        f = float(speed_hz)
        if not (np.isfinite(f) and f > 0 and np.isfinite(period) and period > 0):
            raise SpecError([Problem("speed_hz, period", "must be finite and > 0", (f, period))])
        T, b, h = self._maps(period, f, forced=True)
        Phi, xp = self._compose(T, b)
        Pe = self._to_elastic @ Phi @ self._from_elastic
        I_P = np.eye(Pe.shape[0]) - Pe
        # singular when a multiplier is 1; a large multiplier (an unstable speed) is fine: the
        # periodic solution exists there, only it is not approached
        if I_P.size and np.linalg.svd(I_P, compute_uv=False).min() < 1e-10:
            raise SolverError(f"I - Phi is singular at {f} Hz: a Floquet multiplier equals 1")
        x = self._from_elastic @ np.linalg.solve(I_P, self._to_elastic @ xp)
        idx = [self.system.dof_names.index(d) if isinstance(d, str) else int(d) for d in dofs]
        q = np.empty((len(idx), T.shape[0]))
        for j in range(T.shape[0]):
            q[:, j] = x[idx]
            x = T[j] @ x + b[j]
        mu = np.linalg.eigvals(Pe)
        return PeriodicWaveform(np.arange(T.shape[0]) * h, q, float(period), Pe,
                                float(np.abs(mu).max()) if mu.size else 0.0)
