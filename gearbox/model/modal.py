"""The one split of the mean undamped system into rigid and elastic modes (eq. 30).

Every analysis that needs the modes of (M, K̄) — the eigen-analysis, the harmonic balance and
shooting (which remove the rigid coordinates exactly), the exponential stepper (which integrates
the mean system exactly in modal coordinates) — takes them from :func:`modal_split`, so all of
them agree on which modes are rigid and all reject the same indefinite stiffness.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import Problem, SolverError, SpecError

#: eigenvalue / largest eigenvalue below which a mode is rigid (and above minus which a
#: negative eigenvalue is rounding, not an indefinite stiffness)
RIGID_TOL = 1e-9
#: eigenvalue / largest eigenvalue below which a mode is rigid whatever its strain energy: the
#: rounding of eigh is about n eps of the largest (5.6e-14 at 252 DOF; below 1e-14 measured)
ROUNDING_TOL = 1e-12
#: strain energy / the stiffness it strains above which a mode between ROUNDING_TOL and
#: RIGID_TOL of the largest eigenvalue is elastic
ELASTIC_ENERGY_TOL = 1e-6


@dataclass(frozen=True)
class ModalSplit:
    """Mass-normalised modes of (M, K): Phi^T M Phi = I, Phi^T K Phi = diag(omega2).

    Attributes
    ----------
    omega2 : ndarray (n,)
        Squared natural frequencies [rad^2/s^2], ascending; exactly 0 for the rigid modes.
    shapes : ndarray (n, n)
        Mass-normalised mode shapes, one per column.
    n_rigid : int
        Number of rigid (zero-frequency) modes, the first ``n_rigid`` columns.
    """

    omega2: np.ndarray
    shapes: np.ndarray
    n_rigid: int

    @property
    def rigid(self) -> np.ndarray:
        """Rigid-mode shapes (n, n_rigid)."""
        return self.shapes[:, :self.n_rigid]

    @property
    def elastic(self) -> np.ndarray:
        """Elastic-mode shapes (n, n - n_rigid)."""
        return self.shapes[:, self.n_rigid:]

    @property
    def elastic_omega2(self) -> np.ndarray:
        """Squared natural frequencies of the elastic modes [rad^2/s^2]."""
        return self.omega2[self.n_rigid:]


def modal_split(M: np.ndarray, K: np.ndarray, dof_names=None) -> ModalSplit:
    """Rigid and elastic modes of the symmetric pencil (K - omega^2 M) phi = 0 (eq. 30).

    A mode is rigid when its eigenvalue is below RIGID_TOL of the largest and, unless it is
    below ROUNDING_TOL of it, its strain energy is rounding (:func:`_still_rigid`).

    Parameters
    ----------
    M : ndarray (n, n)
        Mass matrix, symmetric positive definite [kg, kg m^2].
    K : ndarray (n, n)
        Mean stiffness, symmetric positive semi-definite [N/m, N m/rad] (symmetrised here).
    dof_names : sequence of str, optional
        Names of the DOFs, to say where an indefinite stiffness lives.

    Raises
    ------
    SpecError
        M or K not finite, M not symmetric positive definite.
    SolverError
        K indefinite (an eigenvalue below -RIGID_TOL times the largest): named with the DOFs
        its mode moves most. Never reported as a rigid mode.
    """
    M = np.asarray(M, dtype=float)
    K = np.asarray(K, dtype=float)
    problems = []
    for name, A in (("M", M), ("K", K)):
        if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape != M.shape:
            problems.append(Problem(f"system.{name}", "must be a square matrix of the size of M",
                                    A.shape))
        elif not np.isfinite(A).all():
            problems.append(Problem(f"system.{name}", "must be finite (a description value "
                                    "overflowed or is not a number)", "non-finite entries"))
    if problems:
        raise SpecError(problems)
    if not np.allclose(M, M.T, rtol=1e-12, atol=0):
        raise SpecError([Problem("system.M", "must be symmetric positive definite",
                                 "not symmetric")])
    if np.count_nonzero(M - np.diag(np.diagonal(M))) == 0:
        # diagonal M (rigid gears on their centres): a scaled standard problem; numpy's eigh
        # on it is an order of magnitude faster than LAPACK's generalized driver (1200 DOF)
        d = np.diagonal(M)
        if not (d > 0).all():
            raise SpecError([Problem("system.M", "must be symmetric positive definite",
                                     f"smallest diagonal entry {d.min():.3e}")])
        inv_l = 1.0 / np.sqrt(d)
        A = inv_l[:, None] * K * inv_l[None, :]
        lam, v = np.linalg.eigh(0.5 * (A + A.T))
        phi = inv_l[:, None] * v
    else:
        # M = L L^T: the standard problem of L^-1 K L^-T (numpy only: the FMU's stepper uses
        # this split, and an FMU should not need scipy)
        try:
            L = np.linalg.cholesky(M)
        except np.linalg.LinAlgError:
            raise SpecError([Problem("system.M", "must be symmetric positive definite",
                                     "Cholesky factorisation failed")]) from None
        Li = np.linalg.inv(L)
        A = Li @ K @ Li.T
        lam, v = np.linalg.eigh(0.5 * (A + A.T))
        phi = Li.T @ v
    if not np.isfinite(lam).all():
        raise SpecError([Problem("system.K", "must give finite eigenvalues (a description "
                                 "value is too large or too small)", "non-finite eigenvalues")])
    top = max(float(np.abs(lam).max()), np.finfo(float).tiny)
    if lam[0] < -RIGID_TOL * top:
        raise SolverError(_indefinite_message(lam, phi, M, top, dof_names))
    rigid = lam < RIGID_TOL * top
    if rigid.any():
        rigid = _still_rigid(K, lam, phi, rigid, top)
    n_rigid = int(rigid.sum())
    if n_rigid and not rigid[:n_rigid].all():
        order = np.argsort(~rigid, kind="stable")        # rigid first, each group ascending
        lam, phi, rigid = lam[order], phi[:, order], rigid[order]
    omega2 = np.where(rigid, 0.0, lam)
    return ModalSplit(omega2, phi, n_rigid)


def _still_rigid(K, lam, phi, rigid, top) -> np.ndarray:
    """The candidates of the eigenvalue rule that stay rigid.

    A light node on a stiff spring (a shaft's end node on a 1e14 N/m bearing, kept by a
    Craig-Bampton reduction with a high cut-off) makes the largest eigenvalue so large that
    RIGID_TOL of it is the eigenvalue of a real mode of hundreds of Hz (4e-11 to 1e-9 of the
    largest measured). A rigid mode's eigenvalue is rounding, below ROUNDING_TOL of the largest
    (1e-14 measured); between the two, a mode is rigid only when its strain energy is rounding
    against the stiffnesses it strains, |phi^T K phi| <= ELASTIC_ENERGY_TOL |phi|^T |K| |phi|
    (a real mode strains its springs: 1e-2 to 1 measured; a rigid one 1e-9 or less). The ratio
    alone would not do: a DOF whose stiffness entries are themselves rounding (an unsupported
    axial DOF) has a ratio near 1 and a rounding eigenvalue.
    """
    k = np.flatnonzero(rigid & (lam > ROUNDING_TOL * top))
    if k.size == 0:
        return rigid
    p = phi[:, k]
    U = ((K @ p) * p).sum(0)
    a = np.abs(p)
    scale = ((np.abs(K) @ a) * a).sum(0)
    out = rigid.copy()
    out[k[np.abs(U) > ELASTIC_ENERGY_TOL * scale]] = False
    return out


def _indefinite_message(lam, phi, M, top, dof_names) -> str:
    k = int(np.argmin(lam))
    shape = phi[:, k]
    energy = shape * (M @ shape)
    order = np.argsort(-np.abs(energy))[:3]
    where = ""
    if dof_names is not None:
        total = max(float(np.abs(energy).sum()), 1e-300)
        where = "; its mode moves " + ", ".join(
            f"{dof_names[i]} ({100 * abs(energy[i]) / total:.0f} %)" for i in order)
    return (f"the mean stiffness matrix is indefinite: eigenvalue {lam[k]:.3e} rad^2/s^2 "
            f"against the largest {top:.3e}{where}. A stiffness term of the description is "
            f"negative or a scale factor makes the shaft/bearing stiffness inconsistent "
            f"(e.g. one coupling term scaled without the terms it couples)")
