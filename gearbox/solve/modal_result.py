"""The result of an eigen-analysis (eq. 30): the modes of a train and their classification.

Shared by the gear-DOF analysis (:mod:`gearbox.solve.modes`) and the analysis of trains with
shaft nodes (:mod:`gearbox.solve.rotor_modes`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

KINDS = ("torsion", "bending_along_loa", "bending_normal_loa", "rocking", "axial")


@dataclass(frozen=True)
class Mode:
    """One natural mode.

    frequency_hz : natural frequency [Hz] (0 for a rigid mode)
    kind : "rigid" or the dominant kinetic-energy share (one of KINDS)
    kinetic_shares : {kind: share of kinetic energy}, sums to 1
    strain_shares : {"mesh:<name>" | "shafts": share of strain energy}, sums to 1 (empty if rigid)
    shape : mass-normalised mode shape (n_dof,)
    damping_ratio : phi^T C phi / (2 omega) with C the mean damping (meshes' c_d, bearing dampers,
        support damping) [-]: the ratio of the mode when the damping couples the modes little
        (exact for proportional damping); 0 for a rigid mode
    """

    index: int
    frequency_hz: float
    kind: str
    kinetic_shares: dict
    strain_shares: dict
    shape: np.ndarray = field(repr=False)
    label: str = ""
    mesh_loa_shares: dict = field(default_factory=dict)
    damping_ratio: float = 0.0

    def as_dict(self, dof_names=None) -> dict:
        out = {"index": self.index, "frequency_hz": self.frequency_hz, "kind": self.kind,
               "label": self.label, "damping_ratio": self.damping_ratio, "kinetic_shares": self.kinetic_shares,
               "strain_shares": self.strain_shares, "mesh_loa_shares": self.mesh_loa_shares}
        if dof_names is not None:
            out["shape"] = dict(zip(dof_names, self.shape.tolist()))
        return out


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
    def damping_ratios(self) -> np.ndarray:
        """Modal damping ratio of each mode (see :class:`Mode`) [-]."""
        return np.array([m.damping_ratio for m in self.modes])

    @property
    def shapes(self) -> np.ndarray:
        """(n_dof, n_modes) mass-normalised."""
        return np.column_stack([m.shape for m in self.modes])

    def plot(self, ax=None):
        """Natural frequencies coloured by mode type (:func:`gearbox.plot.results.draw_modes`);
        draws into ``ax`` or a new figure and returns the axes."""
        from ..plot.results import draw_modes
        return draw_modes(self, ax)

    def as_dict(self, shapes: bool = True) -> dict:
        """Frequencies, classification and (``shapes``) the mass-normalised shapes by DOF name
        [m/sqrt(kg), rad/sqrt(kg m^2)]."""
        names = list(self.dof_names) if shapes else None
        return {"frequencies_hz": self.frequencies_hz.tolist(), "rigid_modes": self.rigid_modes,
                "dof_names": list(self.dof_names),
                "modes": [m.as_dict(names) for m in self.modes]}

    def plot_shapes(self, modes=None, path=None):
        """Bar charts of mode shapes by gear and DOF
        (:func:`gearbox.plot.results.plot_mode_shapes`); returns the figure."""
        from ..plot.results import plot_mode_shapes
        return plot_mode_shapes(self, modes, path)


def modal_damping_ratios(C: np.ndarray, shapes: np.ndarray, omega2: np.ndarray) -> np.ndarray:
    """phi_k^T C phi_k / (2 omega_k) for mass-normalised shapes (n, modes); 0 where omega = 0."""
    w = np.sqrt(np.maximum(omega2, 0.0))
    d = ((C @ shapes) * shapes).sum(0)
    return np.divide(d, 2.0 * w, out=np.zeros_like(d), where=w > 0)
