"""A train with its shaft nodes kept: mass, stiffness and gyroscopic matrices (docs/model.md §3).

Shafts with ``model = "timoshenko"`` are meshed into Timoshenko elements
(:mod:`gearbox.model.shaft_fe`) carrying their own mass, rotary and polar inertia; bearings are
springs at their nodes (eq. 17 at the bearing itself, so no offset arm) and each gear is a rigid
disc (eq. 16) at the node of its seat. Shafts with the massless readings ("fe", "paper") keep
their condensed stiffness on the gears' 6 DOFs (eqs. 19-20, 26-27). The meshes act on the gear
DOFs exactly as in eqs. 13-15, wherever those DOFs sit.

Each shaft spins at its own speed Omega_s = r_s Omega with r_s the signed speed ratio of its
gears (:func:`gearbox.model.kinematics.speed_ratios`) and Omega the reference (input) speed, so
the gyroscopic matrix of the whole train is linear in the input speed:

    M q'' + Omega G1 q' + K q = f,     G1 = sum_s r_s (G_shaft,s + sum_discs J_p G_disc).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import SolverError
from .assembly import (DOF_LABELS, gear_mass_matrix, mesh_mean_S, mesh_w_rows, rayleigh_matrix,
                       shaft_bearing_damping, shaft_matrix)
from .description import Shaft, Transmission
from .kinematics import speed_ratios
from .modal import ModalSplit
from .shaft_fe import Section, cowper_shear_factor, disc_gyroscopic, mesh_positions, shaft_matrices

FE_MODELS = ("timoshenko",)


@dataclass(frozen=True)
class ShaftNodes:
    """Where one shaft's nodes sit in the global DOF vector.

    Attributes
    ----------
    shaft : str
    positions : ndarray (n_nodes,)
        Axial node positions from the shaft start [m] (one node per gear for massless shafts).
    dofs : ndarray (n_nodes, 6) of int
        Global index of each node's [x, y, z, theta_x, theta_y, theta_z]; -1 where that DOF is
        not part of the model (theta_z of a shaft without torsion, away from its gears).
    speed_ratio : float
        Spin of the shaft per unit reference speed, signed. [-]
    """

    shaft: str
    positions: np.ndarray
    dofs: np.ndarray
    speed_ratio: float


@dataclass(frozen=True)
class RotorModel:
    """Matrices of a train with shaft nodes.

    Attributes
    ----------
    dof_names : tuple of str
        ``"<shaft>.n<k>.<dof>"`` for FE shaft nodes, ``"<gear>.<dof>"`` for gears on massless
        shafts.
    M, K_support, K_mesh, G1 : ndarray (n, n)
        Mass [kg, kg m^2], shaft-bearing stiffness, mean mesh stiffness (eq. 25) [N/m, N,
        N m] and the gyroscopic matrix per unit reference speed [kg m^2] (skew-symmetric).
    gear_dofs : dict
        Gear name -> its 6 global DOF indices (eq. 13 order).
    shafts : tuple of ShaftNodes
    mesh_rows : dict
        Mesh name -> (W (2 x n), S (2 x 2)) of eq. 15 on the global DOFs.
    C_support : ndarray (n, n) or None
        Support damping: bearing dampers (at their nodes on FE shafts, on the static deflection
        shape of massless shafts) and Rayleigh support damping [N s/m, N s, N m s].
    """

    dof_names: tuple
    M: np.ndarray
    K_support: np.ndarray
    K_mesh: np.ndarray
    G1: np.ndarray
    gear_dofs: dict
    shafts: tuple
    mesh_rows: dict
    C_support: np.ndarray | None = None

    @property
    def K(self) -> np.ndarray:
        """Mean stiffness K_sb + K_m,o (eq. 30)."""
        return self.K_support + self.K_mesh

    @property
    def n_dof(self) -> int:
        return self.M.shape[0]

    def G(self, speed: float) -> np.ndarray:
        """Gyroscopic matrix at a reference speed [rad/s]: speed * G1."""
        return speed * self.G1


def has_shaft_nodes(tx: Transmission) -> bool:
    """True when some shaft is a finite-element shaft with mass (nodes kept)."""
    return any(s.model in FE_MODELS for s in tx.shafts)


def default_element_length(shaft: Shaft) -> float:
    """The element size used when the description gives none: length / 20. [m]"""
    return shaft.length / 20.0


def shaft_section(shaft: Shaft) -> Section:
    """Section of a shaft: its area, second moment, density, and the shear correction factor
    given or, for a tube, Cowper's with nu = E / (2 G) - 1 clipped to [0, 0.5] (so that a very
    large G, the way to switch shear off, does not drive nu to -1 and kappa to 0)."""
    kappa = shaft.shear_factor
    if kappa is None:
        nu = min(max(shaft.youngs_modulus / (2.0 * shaft.shear_modulus) - 1.0, 0.0), 0.5)
        if shaft.outer_diameter is not None:
            kappa = cowper_shear_factor(shaft.outer_diameter, shaft.inner_diameter, nu)
        else:
            kappa = cowper_shear_factor(1.0, 0.0, nu)
    return Section(E=shaft.youngs_modulus, G=shaft.shear_modulus, rho=shaft.density,
                   A=shaft.section_area, I=shaft.section_second_moment, kappa=kappa)


class _Dofs:
    """Hands out global DOF indices and names in order."""

    def __init__(self):
        self.names = []

    def add(self, name):
        self.names.append(name)
        return len(self.names) - 1


def build_rotor(tx: Transmission, element_length: float | None = None) -> RotorModel:
    """Assemble M, K and G1 of a train with its FE shaft nodes kept.

    Parameters
    ----------
    tx : Transmission
    element_length : float, optional
        Overrides every FE shaft's element size [m] (convergence studies).
    """
    ratios = speed_ratios(tx)
    dofs = _Dofs()
    gear_at = {}
    layout = []         # (shaft, positions, dof table, torsion)
    for s in tx.shafts:
        r = float(ratios[s.gears[0].gear])
        if s.model in FE_MODELS:
            h = element_length or s.element_length or default_element_length(s)
            pos = mesh_positions([g.position for g in s.gears] + [b.position for b in s.bearings],
                                 s.length, h)
            seats = {int(np.argmin(np.abs(pos - g.position))) for g in s.gears}
            table = np.full((pos.size, 6), -1)
            for k in range(pos.size):
                for j, lab in enumerate(DOF_LABELS):
                    if lab == "theta_z" and not s.torsion and k not in seats:
                        continue
                    table[k, j] = dofs.add(f"{s.name}.n{k}.{lab}")
            for g in s.gears:
                gear_at[g.gear] = table[int(np.argmin(np.abs(pos - g.position)))]
        else:
            pos = np.array([g.position for g in s.gears])
            table = np.array([[dofs.add(f"{g.gear}.{lab}") for lab in DOF_LABELS]
                              for g in s.gears])
            for g, row in zip(s.gears, table):
                gear_at[g.gear] = row
        layout.append((s, pos, table, r))
    n = len(dofs.names)
    M, Ks, G1, Cs = (np.zeros((n, n)) for _ in range(4))
    nodes = []
    gear_cols = {g.name: np.arange(6 * k, 6 * k + 6) for k, g in enumerate(tx.gears)}
    for s, pos, table, r in layout:
        if s.model in FE_MODELS:
            k_s, m_s, g_s = shaft_matrices(pos, shaft_section(s), torsion=s.torsion)
            flat = table.ravel()
            keep = flat >= 0
            ix = np.ix_(flat[keep], flat[keep])
            sub = np.ix_(np.flatnonzero(keep), np.flatnonzero(keep))
            Ks[ix] += k_s[sub]
            M[ix] += m_s[sub]
            G1[ix] += r * g_s[sub]
            for b in s.bearings:
                row = table[int(np.argmin(np.abs(pos - b.position)))]
                Ks[np.ix_(row[:3], row[:3])] += np.diag(b.stiffness)
                Cs[np.ix_(row[:3], row[:3])] += np.diag(b.damping)
        else:
            gears, Kc = shaft_matrix(s)
            idx = np.concatenate([gear_at[g] for g in gears])
            Ks[np.ix_(idx, idx)] += Kc
            _, Cb = shaft_bearing_damping(tx, s)    # on the static deflection shape
            if Cb is not None:
                Cs[np.ix_(idx, idx)] += Cb
        nodes.append(ShaftNodes(s.name, pos, table, r))
    for g in tx.gears:
        idx = gear_at[g.name]
        M[np.ix_(idx, idx)] += gear_mass_matrix(g)
        r = float(ratios[g.name])
        G1[np.ix_(idx, idx)] += r * disc_gyroscopic(g.inertia()[2])
    Km = np.zeros((n, n))
    rows = {}
    for m in tx.meshes:
        Wg = mesh_w_rows(tx, m)
        W = np.zeros((2, n))
        for g in m.gears:
            W[:, gear_at[g]] += Wg[:, gear_cols[g]]
        S = mesh_mean_S(m)
        rows[m.name] = (W, S)
        Km += W.T @ S @ W
    M, Ks = 0.5 * (M + M.T), 0.5 * (Ks + Ks.T)
    if tx.support_damping.active:
        # the rigid modes by rotor_split (light nodes on stiff bearings, see there)
        Cs += rayleigh_matrix(tx.support_damping, M, Ks, lambda: rotor_split(M, Ks + Km).rigid)
    Cs = 0.5 * (Cs + Cs.T)
    return RotorModel(dof_names=tuple(dofs.names), M=M, K_support=Ks,
                      K_mesh=Km, G1=G1, gear_dofs={g: np.asarray(v) for g, v in gear_at.items()},
                      shafts=tuple(nodes), mesh_rows=rows, C_support=Cs if np.any(Cs) else None)


#: strain energy / its scale below which a mode of a model with shaft nodes is rigid
ENERGY_RIGID_TOL = 1e-11


def rotor_split(M: np.ndarray, K: np.ndarray, dof_names=None) -> ModalSplit:
    """Rigid and elastic modes of a model with shaft nodes (eq. 30).

    :func:`gearbox.model.modal.modal_split` calls a mode rigid when its eigenvalue is below
    1e-9 of the largest; with shaft nodes the largest is a light node on a stiff bearing
    (1e14 N/m on grams gives omega^2 ~ 1e16), which would call real modes of hundreds of Hz
    rigid. Here a mode is rigid when its strain energy is rounding against the stiffnesses it
    strains: |phi^T K phi| < ENERGY_RIGID_TOL |phi|^T |K| |phi|. Only a stiffness contrast above
    1e11 between springs a mode moves nearly rigidly across could fool it.

    Raises
    ------
    SolverError
        K indefinite: a negative eigenvalue with a strain energy above the tolerance.
    """
    M = 0.5 * (M + M.T)
    L = np.linalg.cholesky(M)
    Li = np.linalg.inv(L)
    lam, v = np.linalg.eigh(Li @ (0.5 * (K + K.T)) @ Li.T)
    phi = Li.T @ v
    U = ((K @ phi) * phi).sum(0)
    aphi = np.abs(phi)
    scale = ((np.abs(K) @ aphi) * aphi).sum(0)
    rigid = np.abs(U) < ENERGY_RIGID_TOL * np.maximum(scale, np.finfo(float).tiny)
    # eigh's eigenvalues are exact only to about n eps max|lam| (its backward error): with
    # a light node on a stiff bearing that is ~1 rad^2/s^2, and a rigid mode can come out that
    # far below zero (how far depends on the BLAS's summation order, e.g. its thread count).
    # K is positive semi-definite by construction, so such a mode is rigid, not indefinite.
    rounding = 10.0 * lam.size * np.finfo(float).eps * float(np.abs(lam).max())
    rigid |= (lam < 0) & (lam >= -rounding)
    bad = (lam < 0) & ~rigid
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        where = ""
        if dof_names is not None:
            i = int(np.argmax(np.abs(phi[:, k])))
            where = f"; its mode moves {dof_names[i]} most"
        raise SolverError(f"the mean stiffness matrix is indefinite: eigenvalue {lam[k]:.3e} "
                          f"rad^2/s^2{where}. A stiffness term of the description is negative")
    order = np.argsort(np.where(rigid, -1.0, lam), kind="stable")
    lam, phi, rigid = lam[order], phi[:, order], rigid[order]
    return ModalSplit(np.where(rigid, 0.0, lam), phi, int(rigid.sum()))
