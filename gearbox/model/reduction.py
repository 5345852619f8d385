"""Craig-Bampton reduction of a train with shaft nodes onto its gear DOFs plus shaft modes.

The time-varying solvers work on a handful of DOFs; a train with Timoshenko shafts has hundreds
(:mod:`gearbox.model.rotor`). The meshes act only on the gears' DOFs (eqs. 13-15), so those are
kept exactly as the boundary b; each FE shaft's remaining nodes i are replaced by

    q_i = Psi q_b + Phi_s eta_s,   Psi = -K_ii^-1 K_ib (static constraint modes),

with Phi_s the shaft's fixed-interface modes (gears held) below a cut-off frequency (Craig &
Bampton, AIAA J. 6, 1968). The reduced coordinates are the 6 DOFs of every gear in gear order
(names ``"<gear>.<dof>"`` as for the massless model) followed by ``"<shaft>.mode<k>"``. The static
part is exact: with no fixed-interface mode the reduced stiffness is the exact condensation of
the shaft's stiffness onto its gears, and with all of them the reduction is a change of basis.
The truncation error of the natural frequencies is the Craig-Bampton one: a reduced frequency
is an upper bound of the full one, and modes well below the cut-off are accurate (see
:func:`truncation_error`, tested in tests/test_reduction.py).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.threads import small_matrix_work
from .assembly import DOF_LABELS, mesh_terms
from .description import Transmission
from .kinematics import common_period_revs, speed_ratios
from .rotor import FE_MODELS, RotorModel, build_rotor, rotor_split
from .system import LTVSystem

#: default cut-off of the fixed-interface shaft modes [Hz]
DEFAULT_CUTOFF_HZ = 20000.0


@dataclass(frozen=True)
class ReducedRotor:
    """A Craig-Bampton reduced train.

    Attributes
    ----------
    dof_names : tuple of str
        Gear DOFs (6 per gear, gear order) then ``"<shaft>.mode<k>"``.
    M, K_support, K_mesh, G1 : ndarray (n_r, n_r)
        Reduced mass, shaft-bearing stiffness, mean mesh stiffness and gyroscopic matrix per
        unit input speed (see :class:`gearbox.model.rotor.RotorModel`).
    C_support : ndarray (n_r, n_r) or None
        Reduced support damping T^T C T.
    T : ndarray (n_full, n_r)
        q_full = T q_reduced.
    shaft_modes : dict
        Shaft name -> frequencies of its kept fixed-interface modes [Hz].
    cutoff_hz : float
    rotor : RotorModel
        The full model.
    """

    dof_names: tuple
    M: np.ndarray
    K_support: np.ndarray
    K_mesh: np.ndarray
    G1: np.ndarray
    T: np.ndarray
    shaft_modes: dict
    cutoff_hz: float
    rotor: RotorModel
    C_support: np.ndarray | None = None

    @property
    def n_dof(self) -> int:
        return self.M.shape[0]


def craig_bampton(tx: Transmission, cutoff_hz: float = DEFAULT_CUTOFF_HZ,
                  element_length: float | None = None, rotor: RotorModel | None = None) -> ReducedRotor:
    """Reduce a train with FE shafts to its gear DOFs and the shafts' fixed-interface modes.

    Parameters
    ----------
    tx : Transmission
    cutoff_hz : float
        Fixed-interface shaft modes below this frequency are kept [Hz]; ``inf`` keeps all
        (exact), 0 none (static condensation onto the gears).
    element_length : float, optional
        Overrides every FE shaft's element size [m].
    """
    rotor = rotor if rotor is not None else build_rotor(tx, element_length)
    n = rotor.n_dof
    b = np.concatenate([rotor.gear_dofs[g.name] for g in tx.gears])
    nb = b.size
    interior = np.setdiff1d(np.arange(n), b)
    K, M = rotor.K_support, rotor.M
    cols, names, shaft_modes = [], [], {}
    Psi = np.zeros((interior.size, nb))
    if interior.size:
        Kii = K[np.ix_(interior, interior)]
        Psi = -np.linalg.solve(Kii, K[np.ix_(interior, b)])
    pos = {int(d): k for k, d in enumerate(interior)}
    for s, nodes in zip(tx.shafts, rotor.shafts):
        if s.model not in FE_MODELS:
            continue
        mine = np.array(sorted(set(nodes.dofs[nodes.dofs >= 0].tolist()) - set(b.tolist())))
        if mine.size == 0:
            continue
        split = rotor_split(M[np.ix_(mine, mine)], K[np.ix_(mine, mine)])
        f = np.sqrt(split.omega2) / (2 * np.pi)
        keep = np.flatnonzero(f < cutoff_hz)
        shaft_modes[s.name] = f[keep].tolist()
        for j, k in enumerate(keep):
            col = np.zeros(interior.size)
            col[[pos[int(d)] for d in mine]] = split.shapes[:, k]
            cols.append(col)
            names.append(f"{s.name}.mode{j + 1}")
    T = np.zeros((n, nb + len(cols)))
    T[b, np.arange(nb)] = 1.0
    T[np.ix_(interior, np.arange(nb))] = Psi
    if cols:
        T[np.ix_(interior, np.arange(nb, nb + len(cols)))] = np.column_stack(cols)
    sym = lambda A: 0.5 * (A + A.T)
    gear_names = tuple(f"{g.name}.{lab}" for g in tx.gears for lab in DOF_LABELS)
    return ReducedRotor(dof_names=gear_names + tuple(names), M=sym(T.T @ M @ T),
                        K_support=sym(T.T @ K @ T), K_mesh=sym(T.T @ rotor.K_mesh @ T),
                        G1=T.T @ rotor.G1 @ T, T=T, shaft_modes=shaft_modes,
                        cutoff_hz=float(cutoff_hz), rotor=rotor,
                        C_support=None if rotor.C_support is None
                        else sym(T.T @ rotor.C_support @ T))


@dataclass(frozen=True)
class ReducedSystem(LTVSystem):
    """An LTV system on Craig-Bampton coordinates, with the reduction it came from.

    The equations of motion are those of :class:`~gearbox.model.system.LTVSystem`; the extra
    field lets outputs at shaft nodes (bearing forces) be recovered, q_full = T q, and says
    which cut-off built it. ``dataclasses.replace`` (e.g. :meth:`LTVSystem.time_averaged`)
    keeps it.
    """

    reduction: ReducedRotor | None = field(default=None, compare=False, repr=False)


@small_matrix_work
def build_reduced_system(tx: Transmission, mesh_functions: dict | None = None,
                         cutoff_hz: float = DEFAULT_CUTOFF_HZ,
                         element_length: float | None = None,
                         gyroscopic: bool = True) -> ReducedSystem:
    """The LTV system (eq. 29) of a train with FE shafts on its Craig-Bampton coordinates.

    The gears' 6 DOFs come first in gear order with the names of the massless model, so
    torques, mesh compressions and gear outputs are where they always are; the shaft modal
    coordinates follow. M is not diagonal. ``gyroscopic``: the reduced G1 = T^T G1 T of the
    discs and shaft elements (each shaft at its own speed ratio) in the equations of motion.
    ``mesh_functions`` as in :func:`gearbox.model.assembly.build_system`. One BLAS thread
    (:func:`gearbox.core.threads.small_matrix_work`): the eigenvectors of the shaft modes enter
    the matrices, so a host process's thread count must not change their last bits (a replay
    rebuilds the same system).
    """
    red = craig_bampton(tx, cutoff_hz, element_length)
    ratios = speed_ratios(tx)
    N = common_period_revs(ratios)
    terms = mesh_terms(tx, mesh_functions, N, lambda m: red.rotor.mesh_rows[m.name][0] @ red.T)
    return ReducedSystem(dof_names=red.dof_names, M=red.M, K_support=red.K_support,
                         C_support=red.C_support, G1=red.G1 if gyroscopic else None,
                         meshes=tuple(terms), period_revs=N,
                         speed_ratios=np.array([float(ratios[g]) for g in tx.gear_names]),
                         gear_names=tx.gear_names, reference_gear=tx.reference, reduction=red)


def truncation_error(tx: Transmission, cutoff_hz: float = DEFAULT_CUTOFF_HZ, up_to_hz=None,
                     element_length: float | None = None) -> dict:
    """Relative error of the reduced natural frequencies against the full model's, for the
    modes below ``up_to_hz`` (default cutoff / 2): {"max": ..., "modes": n, "up_to_hz": ...}."""
    red = craig_bampton(tx, cutoff_hz, element_length)
    full = rotor_split(red.rotor.M, red.rotor.K)
    redu = rotor_split(red.M, red.K_support + red.K_mesh)
    up = cutoff_hz / 2 if up_to_hz is None else up_to_hz
    ff = np.sqrt(full.elastic_omega2) / (2 * np.pi)
    fr = np.sqrt(redu.elastic_omega2) / (2 * np.pi)
    k = int(np.sum(ff < up))
    if fr.size < k:         # the reduced model has lost modes in the band: no bound
        return {"max": float("inf"), "modes": k, "up_to_hz": float(up),
                "reduced_dof": red.n_dof, "full_dof": red.rotor.n_dof}
    err = np.abs(fr[:k] / ff[:k] - 1)
    return {"max": float(err.max()) if k else 0.0, "modes": k, "up_to_hz": float(up),
            "reduced_dof": red.n_dof, "full_dof": red.rotor.n_dof}
