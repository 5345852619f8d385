"""Natural modes of a train with shaft nodes (eq. 30 with FE shafts; docs/model.md §3).

The same classification as :mod:`gearbox.solve.modes` on the gear DOFs: kinetic-energy shares
by kind of motion (torsion, bending along / normal to the line of action, rocking, axial) and
strain-energy shares of each mesh and of the shafts. With the consistent mass of the shaft
elements M is not diagonal, so the share of a group of DOFs is sum_i phi_i (M phi)_i over the
group (the shares still sum to 1; a cross term can make a tiny share slightly negative).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.description import Transmission
from ..model.kinematics import mesh_geometry
from ..model.rotor import RotorModel, build_rotor, rotor_split
from .modal_result import KINDS, ModalResult, Mode, modal_damping_ratios


def _loa_rotate(tx: Transmission, rotor: RotorModel, v: np.ndarray) -> np.ndarray:
    """R v with the orthogonal R turning every node's (x, y) into (along, normal to) the line of
    action of the first mesh of its shaft's first meshing gear (X where the shaft has no
    mesh)."""
    loa = {}
    for m in tx.meshes:
        l = mesh_geometry(tx, m).l
        for g in m.gears:
            loa.setdefault(g, l[:2] / np.linalg.norm(l[:2]))
    out = v.copy()
    for s, nodes in zip(tx.shafts, rotor.shafts):
        d = next((loa[g.gear] for g in s.gears if g.gear in loa), np.array([1.0, 0.0]))
        ix, iy = nodes.dofs[:, 0], nodes.dofs[:, 1]
        out[ix] = d[0] * v[ix] + d[1] * v[iy]
        out[iy] = -d[1] * v[ix] + d[0] * v[iy]
    return out


def _kinds(rotor: RotorModel) -> np.ndarray:
    label = {"x": "bending_along_loa", "y": "bending_normal_loa", "z": "axial",
             "theta_x": "rocking", "theta_y": "rocking", "theta_z": "torsion"}
    return np.array([label[n.rsplit(".", 1)[1]] for n in rotor.dof_names])


@dataclass(frozen=True)
class RotorModes:
    """The modes of a train with shaft nodes and the model they belong to."""

    result: ModalResult
    rotor: RotorModel


def rotor_modal_analysis(tx: Transmission, element_length: float | None = None) -> RotorModes:
    """Natural frequencies, shapes and classification of a train with FE shafts (eq. 30).

    Parameters
    ----------
    tx : Transmission
    element_length : float, optional
        Overrides every FE shaft's element size [m].
    """
    rotor = build_rotor(tx, element_length)
    M, K = rotor.M, rotor.K
    split = rotor_split(M, K, rotor.dof_names)
    lam, phi, n_rigid = split.omega2, split.shapes, split.n_rigid
    # per-DOF kinetic energy in along/normal coordinates (n, modes)
    e = _loa_rotate(tx, rotor, phi) * _loa_rotate(tx, rotor, M @ phi)
    kinds = _kinds(rotor)
    ke_all = {k: e[kinds == k].sum(0) for k in KINDS}
    total_T = sum(ke_all.values())
    energies = {f"mesh:{name}": ((S @ (W @ phi)) * (W @ phi)).sum(0)
                for name, (W, S) in rotor.mesh_rows.items()}
    energies["shafts"] = ((rotor.K_support @ phi) * phi).sum(0)
    total_U = ((K @ phi) * phi).sum(0)
    C = rotor.C_support.copy() if rotor.C_support is not None else np.zeros_like(M)
    for m in tx.meshes:
        W, S = rotor.mesh_rows[m.name]
        C += m.damping * (W.T @ S @ W)
    zeta = modal_damping_ratios(C, phi, np.where(np.arange(lam.size) < n_rigid, 0.0, lam))
    modes = []
    for k in range(lam.size):
        ke = {kind: float(ke_all[kind][k] / total_T[k]) for kind in KINDS}
        rigid = k < n_rigid
        se = {} if rigid else {name: float(v[k] / total_U[k]) for name, v in energies.items()}
        modes.append(Mode(index=k + 1, frequency_hz=0.0 if rigid else float(np.sqrt(lam[k]) / (2 * np.pi)),
                          kind="rigid" if rigid else max(ke, key=ke.get), kinetic_shares=ke,
                          strain_shares=se, shape=phi[:, k].copy(),
                          damping_ratio=float(zeta[k])))
    return RotorModes(ModalResult(modes=tuple(modes), dof_names=rotor.dof_names,
                                  rigid_modes=n_rigid), rotor)
