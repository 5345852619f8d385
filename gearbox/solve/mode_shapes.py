"""Mode shapes along each shaft and the share of kinetic energy carried by each gear.

For a train with FE shafts (:mod:`gearbox.model.rotor`) every shaft node's six DOFs; for a
massless shaft ("fe", "paper") only its gears' nodes. Shapes are the mass-normalised undamped
modes of eq. 30, scaled so that the largest translation of the mode is 1 (rotations in the
same scale: "1 m" and rad).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.assembly import DOF_LABELS, gear_mass_matrix
from ..model.description import Transmission
from .rotor_modes import rotor_modal_analysis


@dataclass(frozen=True)
class ShaftModeShape:
    """One mode along the shafts.

    Attributes
    ----------
    index, frequency_hz, kind : as in :class:`gearbox.solve.modes.Mode`
    shafts : dict
        Shaft name -> {"position": [m], "x", "y", "z", "theta_x", "theta_y", "theta_z": lists
        (NaN where a DOF is not modelled), "gears": {gear: position [m]}}.
    gear_energy : dict
        Gear name -> its disc's share of the mode's kinetic energy (the rest is in the shafts).
    """

    index: int
    frequency_hz: float
    kind: str
    shafts: dict
    gear_energy: dict

    def as_dict(self) -> dict:
        return {"index": self.index, "frequency_hz": self.frequency_hz, "kind": self.kind,
                "shafts": self.shafts, "gear_energy": self.gear_energy}


def mode_shapes(tx: Transmission, modes=None, element_length: float | None = None) -> list:
    """Shapes along every shaft of the modes numbered ``modes`` as in ``gearbox modes`` (1-based,
    rigid modes first; default the first six elastic modes)."""
    rm = rotor_modal_analysis(tx, element_length)
    res, rotor = rm.result, rm.rotor
    n_r = res.rigid_modes
    picks = (list(range(n_r + 1, min(n_r + 6, len(res.modes)) + 1)) if modes is None
             else list(modes))
    M = rotor.M
    out = []
    for j in picks:
        if not n_r < j <= len(res.modes):
            rigid = "mode 1 is" if n_r == 1 else f"modes 1-{n_r} are"
            raise IndexError(f"mode {j}: {rigid} rigid, modes {n_r + 1}-{len(res.modes)} "
                             f"elastic")
        m = res.modes[j - 1]
        phi = m.shape
        trans = [row[:3] for s in rotor.shafts for row in s.dofs]
        scale = max(float(np.abs(phi[np.concatenate(trans)]).max()), 1e-300)
        v = phi / scale
        total = float(v @ M @ v)
        gear_energy = {}
        for g in tx.gears:
            idx = rotor.gear_dofs[g.name]
            vg = v[idx]
            gear_energy[g.name] = float(vg @ gear_mass_matrix(g) @ vg / total)
        shafts = {}
        for s, nodes in zip(tx.shafts, rotor.shafts):
            d = {"position": nodes.positions.tolist()}
            for k, lab in enumerate(DOF_LABELS):
                col = nodes.dofs[:, k]
                d[lab] = [float(v[i]) if i >= 0 else float("nan") for i in col]
            d["gears"] = {seat.gear: seat.position for seat in s.gears}
            shafts[s.name] = d
        out.append(ShaftModeShape(j, m.frequency_hz, m.kind, shafts,
                                  gear_energy))
    return out


def shapes_csv_text(shapes) -> str:
    """Long table: mode, frequency, shaft, node position, six DOFs."""
    rows = ["mode,frequency_hz,shaft,position_m," + ",".join(DOF_LABELS)]
    for sh in shapes:
        for name, d in sh.shafts.items():
            for k, z in enumerate(d["position"]):
                vals = ",".join(f"{d[lab][k]:.8g}" for lab in DOF_LABELS)
                rows.append(f"{sh.index},{sh.frequency_hz:.8g},{name},{z:.6g},{vals}")
    return "\n".join(rows) + "\n"
