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
    n_rigid = int(rigid.sum())
    omega2 = np.where(rigid, 0.0, lam)
    return ModalSplit(omega2, phi, n_rigid)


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
