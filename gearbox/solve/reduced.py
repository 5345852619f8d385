"""The reduced 3-DOF model of one gear pair (paper Fig. 4b) and its natural-frequency maps (Fig. 5).

Coordinates x = [y1, y2, p]: the translations of both gears along the line of action and the
dynamic transmission error p = y1 - y2 + r1 theta1 + r2 theta2, with
1/m_e = r1^2/J1 + r2^2/J2 (docs/model.md §4):

    [[m1, 0, 0], [0, m2, 0], [-m_e, m_e, m_e]] x'' + [[k_s, 0, k], [0, k_s, -k], [0, 0, k]] x = 0

For a gear at mid-span with h = 0 this is exact: the line-of-action translations and the torsion
of the 12-DOF model decouple from everything else, so its three modes equal three of the 12.
Fig. 5 plots f_n / f^_n1 against Kbar = k / k_sb, f^_n1 = sqrt(k / m_e) / (2 pi).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.assembly import assemble_support, gear_dofs
from ..model.description import Transmission
from ..model.kinematics import mesh_geometry


@dataclass(frozen=True)
class PairModel:
    """Parameters of the 3-DOF model. [kg, kg, kg m^2, kg m^2, m, m, N/m, N/m]"""

    m1: float
    m2: float
    J1: float
    J2: float
    r1: float
    r2: float
    k: float
    k_s1: float
    k_s2: float

    @property
    def equivalent_mass(self) -> float:
        """m_e with 1/m_e = r1^2/J1 + r2^2/J2. [kg]"""
        return 1.0 / (self.r1 ** 2 / self.J1 + self.r2 ** 2 / self.J2)

    @property
    def torsional_estimate_hz(self) -> float:
        """f^_n1 = sqrt(k / m_e) / (2 pi), the pure torsional estimate. [Hz]"""
        return float(np.sqrt(self.k / self.equivalent_mass) / (2 * np.pi))

    def matrices(self):
        me = self.equivalent_mass
        M = np.array([[self.m1, 0, 0], [0, self.m2, 0], [-me, me, me]])
        K = np.array([[self.k_s1, 0, self.k], [0, self.k_s2, -self.k], [0, 0, self.k]])
        return M, K

    def natural_frequencies_hz(self) -> np.ndarray:
        """The three natural frequencies, ascending. [Hz]"""
        M, K = self.matrices()
        from scipy import linalg  # here: importing gearbox costs no scipy
        lam = linalg.eigvals(K, M)
        return np.sort(np.sqrt(np.abs(lam.real))) / (2 * np.pi)


def pair_model(tx: Transmission, mesh_name: str | None = None) -> PairModel:
    """Extract the 3-DOF parameters of one mesh of a train from its assembled matrices."""
    mesh = tx.meshes[0] if mesh_name is None else next(m for m in tx.meshes if m.name == mesh_name)
    geo = mesh_geometry(tx, mesh)
    Ksb = assemble_support(tx)
    gi, gj = tx.gear(mesh.gears[0]), tx.gear(mesh.gears[1])

    def ks(name):
        idx = gear_dofs(tx, name)[:3]
        return float(geo.p @ Ksb[np.ix_(idx, idx)] @ geo.p)

    m1, _, J1 = gi.inertia()
    m2, _, J2 = gj.inertia()
    return PairModel(m1=m1, m2=m2, J1=J1, J2=J2, r1=gi.base_radius, r2=gj.base_radius,
                     k=mesh.mean_stiffness, k_s1=ks(gi.name), k_s2=ks(gj.name))


def frequency_map(gear_ratio: float, stiffness_ratios) -> np.ndarray:
    """Fig. 5: f_n / f^_n1 of the three modes against Kbar = k / k_sb, shape (n, 3).

    The pair is two disc gears of equal face width and density (m ~ r^2, J = m r^2 / 2) with
    r2 = gear_ratio r1 and the same shaft-bearing stiffness k_sb at both gears. The map is
    dimensionless, so the absolute sizes drop out (here m1 = 1 kg, r1 = 1 m, k = 1 N/m).
    """
    if not gear_ratio >= 1.0:
        raise ValueError(f"gear_ratio must be >= 1, got {gear_ratio}")
    Kbar = np.asarray(stiffness_ratios, dtype=float)
    m1, r1 = 1.0, 1.0
    m2, r2 = gear_ratio ** 2, gear_ratio
    out = np.empty((Kbar.size, 3))
    for n, kb in enumerate(Kbar):
        pm = PairModel(m1=m1, m2=m2, J1=m1 * r1 ** 2 / 2, J2=m2 * r2 ** 2 / 2, r1=r1, r2=r2,
                       k=1.0, k_s1=1.0 / kb, k_s2=1.0 / kb)
        out[n] = pm.natural_frequencies_hz() / pm.torsional_estimate_hz
    return out
