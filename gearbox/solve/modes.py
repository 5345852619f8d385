"""LTI eigen-analysis of a train and the paper's mode identification (eq. 30, §4).

(K - omega^2 M) phi = 0 with the mean stiffness K = K_m,o + K_sb. Rigid modes (free rotation of
each torsionally independent train, unsupported axial motion) come out as exact zeros: they are
the null space of K, found by :func:`gearbox.model.modal.modal_split` (the split every analysis
uses); an indefinite K is an error, never a rigid mode. Each mode is
classified by its kinetic-energy shares (torsion, bending along / normal to the line of action,
rocking, axial) and by the strain-energy share of each mesh and of the shafts.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model.assembly import dof_names
from ..model.settings import ModelSettings, build
from ..model.kinematics import mesh_geometry
from ..model.modal import modal_split
from ..model.description import Transmission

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
    """Natural frequencies, shapes and classification of a train (eq. 30, §4).

    A train with a ``"timoshenko"`` shaft keeps its shaft nodes (``dof_names`` then name them;
    :func:`gearbox.solve.rotor_modes.rotor_modal_analysis`).
    """
    if any(s.model == "timoshenko" for s in tx.shafts):
        from .rotor_modes import rotor_modal_analysis
        return rotor_modal_analysis(tx).result
    # the one mean system of every command: the time average of the description's own mesh
    # functions (LTVSystem.time_averaged; docs/description.md, "One mean system")
    system = build(tx, ModelSettings(model="LTI"))
    M, Ksb = system.M, system.K_support
    # per mesh only W (2 x n) and S (2 x 2): its strain energy is (W v)^T S (W v)
    Ws = {t.name: (t.W, t.S_mean()) for t in system.meshes}
    K = system.mean_stiffness()
    split = modal_split(M, K, dof_names(tx))
    lam, phi, n_rigid = split.omega2, split.shapes, split.n_rigid
    loa = _loa_directions(tx)
    mdiag = np.diag(M)
    energies = {}
    for name, (W, S) in Ws.items():
        Wp = W @ phi
        energies[f"mesh:{name}"] = ((S @ Wp) * Wp).sum(0)
    energies["shafts"] = ((Ksb @ phi) * phi).sum(0)
    total_U = ((K @ phi) * phi).sum(0)
    # kinetic-energy shares, vectorised over modes: (gear, dof, mode)
    ng = len(tx.gears)
    P = phi.reshape(ng, 6, -1)
    m6 = mdiag.reshape(ng, 6)
    D = np.array([loa.get(g.name, np.array([1.0, 0.0])) for g in tx.gears])      # (ng, 2)
    along = D[:, 0, None] * P[:, 0] + D[:, 1, None] * P[:, 1]
    normal = -D[:, 1, None] * P[:, 0] + D[:, 0, None] * P[:, 1]
    ke_all = {"torsion": (m6[:, 5, None] * P[:, 5] ** 2).sum(0),
              "bending_along_loa": (m6[:, 0, None] * along ** 2).sum(0),
              "bending_normal_loa": (m6[:, 0, None] * normal ** 2).sum(0),
              "rocking": (m6[:, 3, None] * P[:, 3] ** 2 + m6[:, 4, None] * P[:, 4] ** 2).sum(0),
              "axial": (m6[:, 2, None] * P[:, 2] ** 2).sum(0)}
    total_T = sum(ke_all.values())
    modes = []
    for k in range(lam.size):
        ke = {kind: float(ke_all[kind][k] / total_T[k]) for kind in KINDS}
        rigid = k < n_rigid
        se = {} if rigid else {name: float(e[k] / total_U[k]) for name, e in energies.items()}
        kind = "rigid" if rigid else max(ke, key=ke.get)
        f = 0.0 if rigid else float(np.sqrt(lam[k]) / (2 * np.pi))
        modes.append(Mode(index=k + 1, frequency_hz=f, kind=kind, kinetic_shares=ke,
                          strain_shares=se, shape=phi[:, k].copy()))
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
