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

    def plot(self, ax=None):
        """Natural frequencies coloured by mode type (:func:`gearbox.plot.results.draw_modes`);
        draws into ``ax`` or a new figure and returns the axes."""
        from ..plot.results import draw_modes
        return draw_modes(self, ax)

    def as_dict(self) -> dict:
        return {"frequencies_hz": self.frequencies_hz.tolist(), "rigid_modes": self.rigid_modes,
                "dof_names": list(self.dof_names), "modes": [m.as_dict() for m in self.modes]}
