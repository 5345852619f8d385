"""LTI eigen-analysis of a train and the paper's mode identification (eq. 30, §4).

(K - omega^2 M) phi = 0 with the mean stiffness K = K_m,o + K_sb. Rigid modes (free rotation of
each torsionally independent train, unsupported axial motion) come out as exact zeros: they are
the null space of K, found by :func:`gearbox.model.modal.modal_split` (the split every analysis
uses); an indefinite K is an error, never a rigid mode. Each mode is
classified by its kinetic-energy shares (torsion, bending along / normal to the line of action,
rocking, axial) and by the strain-energy share of each mesh, of the shafts and of the bearings;
its ``label`` names the element that stores most of the strain energy when one does (a mode
with 76 % of its strain energy in a mesh is a mesh mode, whatever its motion looks like).

"Along / normal to the line of action" of a gear is taken from its first mesh; an idler with
two lines of action has one direction per mesh, so each mode also carries, per mesh, the
kinetic-energy share of its two gears' motion along that mesh's line of action
(``mesh_loa_shares``), which is unambiguous.
"""
from __future__ import annotations

import numpy as np

from ..model.assembly import dof_names
from ..model.description import Transmission
from ..model.kinematics import mesh_geometry
from ..model.modal import modal_split
from ..model.settings import ModelSettings, build
from .modal_result import KINDS, ModalResult, Mode, modal_damping_ratios
from .rotor_modes import rotor_modal_analysis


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
    support = ((Ksb @ phi) * phi).sum(0)
    energies["bearings"] = _bearing_energy(tx, phi)
    energies["shafts"] = support - energies["bearings"]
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
    per_mesh = _mesh_loa_energy(tx, P, m6)
    zeta = modal_damping_ratios(system.mean_damping(), phi, np.where(np.arange(lam.size) < n_rigid,
                                                                     0.0, lam))
    modes = []
    for k in range(lam.size):
        ke = {kind: float(ke_all[kind][k] / total_T[k]) for kind in KINDS}
        rigid = k < n_rigid
        se = {} if rigid else {name: float(e[k] / total_U[k]) for name, e in energies.items()}
        kind = "rigid" if rigid else max(ke, key=ke.get)
        f = 0.0 if rigid else float(np.sqrt(lam[k]) / (2 * np.pi))
        modes.append(Mode(index=k + 1, frequency_hz=f, kind=kind, kinetic_shares=ke,
                          strain_shares=se, shape=phi[:, k].copy(), label=_label(kind, se),
                          mesh_loa_shares={n: float(v[k] / total_T[k])
                                           for n, v in per_mesh.items()},
                          damping_ratio=float(zeta[k])))
    return ModalResult(modes=tuple(modes), dof_names=dof_names(tx), rigid_modes=n_rigid)


def _bearing_energy(tx: Transmission, phi: np.ndarray) -> np.ndarray:
    """Strain energy (as q^T K q) of every bearing spring in each mode: R^2 / k of the bearing
    forces R (:func:`gearbox.solve.outputs.bearing_force_rows`) in each stiff direction."""
    from .outputs import bearing_force_rows
    total = np.zeros(phi.shape[1])
    for s in tx.shafts:
        rows = bearing_force_rows(tx, s)
        for b, R in zip(s.bearings, rows):
            for d in range(3):
                if b.stiffness[d] > 0:
                    total += (R[d] @ phi) ** 2 / b.stiffness[d]
    return total


def _mesh_loa_energy(tx: Transmission, P: np.ndarray, m6: np.ndarray) -> dict:
    """Kinetic energy of each mesh's two gears moving along that mesh's in-plane line of
    action, (mode,) per mesh."""
    out = {}
    for m in tx.meshes:
        l = mesh_geometry(tx, m).l
        d = l[:2] / np.linalg.norm(l[:2])
        e = 0.0
        for g in m.gears:
            i = tx.gear_names.index(g)
            e = e + m6[i, 0] * (d[0] * P[i, 0] + d[1] * P[i, 1]) ** 2
        out[m.name] = e
    return out


def _label(kind: str, strain: dict) -> str:
    """The mode's name: the element holding at least half of the strain energy ("mesh mode
    (m1)", "shaft mode", "bearing mode", else "mixed mode"), then the dominant motion."""
    if kind == "rigid":
        return "rigid"
    name, share = max(strain.items(), key=lambda kv: kv[1]) if strain else ("", 0.0)
    motion = kind.replace("_", " ")
    if share < 0.5:
        return f"mixed mode: {motion} motion"
    where = (f"mesh mode ({name[len('mesh:'):]})" if name.startswith("mesh:")
             else {"shafts": "shaft mode", "bearings": "bearing mode"}.get(name, name))
    return f"{where}: {motion} motion, {share:.0%} of the strain energy"


def format_table(result: ModalResult) -> str:
    """Plain-text table: index, frequency, kind, largest kinetic and strain shares."""
    lines = [f"{'mode':>4} {'f [Hz]':>10} {'zeta [%]':>8}  {'motion (kinetic energy)':<19} "
             f"{'KE share':>8}  strain energy"]
    for m in result.modes:
        share = m.kinetic_shares.get(m.kind, 1.0) if m.kind != "rigid" else 1.0
        se = ", ".join(f"{k} {v:.0%}" for k, v in sorted(m.strain_shares.items(),
                                                         key=lambda kv: -kv[1]) if v >= 0.05)
        tag = f"  -> {m.label.split(':')[0]}" if m.kind != "rigid" else ""
        zeta = f"{100 * m.damping_ratio:8.3f}" if m.kind != "rigid" else f"{'':8}"
        lines.append(f"{m.index:>4} {m.frequency_hz:>10.1f} {zeta}  {m.kind:<19} {share:>8.0%}  "
                     f"{se}{tag}")
    lines.append(f"rigid modes: {result.rigid_modes}")
    return "\n".join(lines)
