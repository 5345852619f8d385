"""LTI eigen-analysis of a train and the paper's mode identification (eq. 30, §4).

(K - omega^2 M) phi = 0 with the mean stiffness K = K_m,o + K_sb. Rigid modes (free rotation of
each torsionally independent train, unsupported axial motion) come out as exact zeros: they are
the null space of K, found by a rank test relative to the largest eigenvalue. Each mode is
classified by its kinetic-energy shares (torsion, bending along / normal to the line of action,
rocking, axial) and by the strain-energy share of each mesh and of the shafts.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import linalg

from .assembly import (assemble_mass, assemble_support, dof_names, gear_dofs,
                       mesh_stiffness_matrix)
from .kinematics import mesh_geometry
from .spec import Transmission

KINDS = ("torsion", "bending_along_loa", "bending_normal_loa", "rocking", "axial")
RIGID_TOL = 1e-9   # eigenvalue / largest eigenvalue below which a mode is rigid


@dataclass(frozen=True)
class Mode:
    """One natural mode.

    frequency_hz : natural frequency [Hz] (0 for a rigid mode)
    kind : "rigid" or the dominant kinetic-energy share (one of KINDS)
    kinetic_shares : {kind: share of kinetic energy}, sums to 1
    strain_shares : {"mesh:<name>" | "shafts": share of strain energy}, sums to 1 (empty if rigid)
    shape : mass-normalised mode shape (n_dof,)
    """

    index: int
    frequency_hz: float
    kind: str
    kinetic_shares: dict
    strain_shares: dict
    shape: np.ndarray = field(repr=False)

    def as_dict(self) -> dict:
        return {"index": self.index, "frequency_hz": self.frequency_hz, "kind": self.kind,
                "kinetic_shares": self.kinetic_shares, "strain_shares": self.strain_shares}


@dataclass(frozen=True)
class ModalResult:
    """All modes of a train, ascending; rigid modes first with frequency 0."""

    modes: tuple
    dof_names: tuple
    rigid_modes: int

    @property
    def frequencies_hz(self) -> np.ndarray:
        return np.array([m.frequency_hz for m in self.modes])

    @property
    def shapes(self) -> np.ndarray:
        """(n_dof, n_modes) mass-normalised."""
        return np.column_stack([m.shape for m in self.modes])

    def as_dict(self) -> dict:
        return {"frequencies_hz": self.frequencies_hz.tolist(), "rigid_modes": self.rigid_modes,
                "dof_names": list(self.dof_names), "modes": [m.as_dict() for m in self.modes]}


def eigen(M: np.ndarray, K: np.ndarray):
    """Generalized symmetric eigenproblem. Returns (omega^2 clipped, Phi mass-normalised, n_rigid)."""
    lam, phi = linalg.eigh(K, M)
    scale = max(abs(lam).max(), 1e-300)
    rigid = lam < RIGID_TOL * scale
    lam = np.where(rigid, 0.0, lam)
    return lam, phi, int(rigid.sum())


def _loa_directions(tx: Transmission) -> dict[str, np.ndarray]:
    """In-plane line-of-action direction of each gear: that of its first mesh (the paper's
    'along the line of action'); gears without a mesh use X."""
    out = {}
    for m in tx.meshes:
        l = mesh_geometry(tx, m).l
        for g in m.gears:
            out.setdefault(g, l[:2] / np.linalg.norm(l[:2]))
    return out


def modal_analysis(tx: Transmission) -> ModalResult:
    """Natural frequencies, shapes and classification of a train (eq. 30, §4)."""
    M = assemble_mass(tx)
    Ksb = assemble_support(tx)
    Km = {m.name: mesh_stiffness_matrix(tx, m) for m in tx.meshes}
    K = Ksb + sum(Km.values(), np.zeros_like(M))
    lam, phi, n_rigid = eigen(M, 0.5 * (K + K.T))
    loa = _loa_directions(tx)
    modes = []
    for k in range(lam.size):
        v = phi[:, k]
        ke = {kind: 0.0 for kind in KINDS}
        for g in tx.gears:
            idx = gear_dofs(tx, g.name)
            mvec = np.diag(M)[idx]
            x = v[idx]
            d = loa.get(g.name, np.array([1.0, 0.0]))
            along = x[0] * d[0] + x[1] * d[1]
            normal = -x[0] * d[1] + x[1] * d[0]
            ke["bending_along_loa"] += mvec[0] * along ** 2
            ke["bending_normal_loa"] += mvec[0] * normal ** 2
            ke["axial"] += mvec[2] * x[2] ** 2
            ke["rocking"] += mvec[3] * x[3] ** 2 + mvec[4] * x[4] ** 2
            ke["torsion"] += mvec[5] * x[5] ** 2
        total = sum(ke.values())
        ke = {kk: float(vv / total) for kk, vv in ke.items()}
        rigid = k < n_rigid
        se = {}
        if not rigid:
            U = float(v @ K @ v)
            se = {f"mesh:{name}": float(v @ Km_ @ v / U) for name, Km_ in Km.items()}
            se["shafts"] = float(v @ Ksb @ v / U)
        kind = "rigid" if rigid else max(ke, key=ke.get)
        f = 0.0 if rigid else float(np.sqrt(lam[k]) / (2 * np.pi))
        modes.append(Mode(index=k + 1, frequency_hz=f, kind=kind, kinetic_shares=ke,
                          strain_shares=se, shape=v.copy()))
    return ModalResult(modes=tuple(modes), dof_names=dof_names(tx), rigid_modes=n_rigid)


def format_table(result: ModalResult) -> str:
    """Plain-text table: index, frequency, kind, largest kinetic and strain shares."""
    lines = [f"{'mode':>4} {'f [Hz]':>10}  {'kind':<19} {'KE share':>8}  strain energy"]
    for m in result.modes:
        share = m.kinetic_shares.get(m.kind, 1.0) if m.kind != "rigid" else 1.0
        se = ", ".join(f"{k} {v:.0%}" for k, v in sorted(m.strain_shares.items(),
                                                         key=lambda kv: -kv[1]) if v >= 0.05)
        lines.append(f"{m.index:>4} {m.frequency_hz:>10.1f}  {m.kind:<19} {share:>8.0%}  {se}")
    lines.append(f"rigid modes: {result.rigid_modes}")
    return "\n".join(lines)
