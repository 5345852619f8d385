"""Speed-dependent modes with gyroscopic coupling and the Campbell (interference) diagram.

At a constant input (reference-gear) speed Omega [rad/s] the mean undamped train is

    M q'' + Omega G1 q' + K q = 0,

with G1 the skew gyroscopic matrix of every gear disc and FE shaft element, each shaft at its
own speed r_s Omega (:mod:`gearbox.model.rotor`). In the mass-normalised undamped modes
q = Phi eta (Phi^T M Phi = I, Phi^T K Phi = Lambda) and with q = eta e^{i omega t} this is
(Lambda - omega^2 + omega H) eta = 0, H = i Omega Phi^T G1 Phi Hermitian; with u = Lambda^1/2 eta
and v = omega eta it is the Hermitian eigenproblem

    omega [u; v] = [[0, Lambda^1/2], [Lambda^1/2, H]] [u; v],

whose positive eigenvalues are the whirl frequencies (real: a gyroscopic conservative system
is stable). The basis is truncated to the lowest elastic modes (``basis``); the truncation
error is that of a modal projection of G1 and is checked against the full basis in the tests.

Whirl: with X, Y the complex amplitudes of x and y (and of theta_y, -theta_x) of a node, the
orbit turns with +Z when -Im(conj(X) Y) > 0. The whirl index of a mode is
sum_s sign(r_s) sum_nodes -2 Im(conj(X) Y) / sum (|X|^2 + |Y|^2) in [-1, 1]: +1 pure forward
whirl (with the spin of each shaft), -1 pure backward, 0 planar (torsion, axial, straight-line
bending).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model.assembly import mesh_base_orders
from ..model.description import Transmission
from ..model.kinematics import speed_ratios
from ..model.rotor import RotorModel, build_rotor, rotor_split

#: |whirl index| below which a mode is called planar
WHIRL_THRESHOLD = 0.2
RPM = 2.0 * math.pi / 60.0


def whirl_label(index: float) -> str:
    """"forward", "backward" or "planar" from a whirl index."""
    if index > WHIRL_THRESHOLD:
        return "forward"
    if index < -WHIRL_THRESHOLD:
        return "backward"
    return "planar"


def whirl_pairs(rotor: RotorModel):
    """(ix, iy, sign) index arrays: per node (x, y) and (theta_y, -theta_x), with the sign of
    that shaft's spin."""
    ix, iy, sx, sy, sg = [], [], [], [], []
    for s in rotor.shafts:
        sgn = 1.0 if s.speed_ratio >= 0 else -1.0
        for row in s.dofs:
            ix += [row[0], row[4]]
            iy += [row[1], row[3]]
            sy += [1.0, -1.0]
            sg += [sgn, sgn]
    return np.array(ix), np.array(iy), np.array(sy), np.array(sg)


def whirl_index(shapes: np.ndarray, pairs) -> np.ndarray:
    """Whirl index of complex mode shapes (n, k) -> (k,) in [-1, 1] (see the module doc)."""
    ix, iy, sy, sg = pairs
    X, Y = shapes[ix], shapes[iy] * sy[:, None]
    num = (-2.0 * np.imag(np.conj(X) * Y) * sg[:, None]).sum(0)
    den = (np.abs(X) ** 2 + np.abs(Y) ** 2).sum(0)
    return num / np.maximum(den, 1e-300)


@dataclass(frozen=True)
class GyroscopicModes:
    """Modal basis of a train and its gyroscopic matrix, ready for any speed.

    Attributes
    ----------
    omega : ndarray (nb,)
        Natural frequencies at rest of the basis modes [rad/s].
    shapes : ndarray (n, nb)
        Mass-normalised undamped shapes.
    G1m : ndarray (nb, nb)
        Phi^T G1 Phi per unit input speed [-], skew-symmetric.
    pairs : tuple
        Whirl DOF pairs (see :func:`whirl_pairs`).
    dof_names : tuple
    """

    omega: np.ndarray
    shapes: np.ndarray
    G1m: np.ndarray
    pairs: tuple
    dof_names: tuple = ()

    @classmethod
    def of(cls, M, K, G1, pairs, basis: int | None = None, dof_names=()):
        """Basis of the ``basis`` lowest elastic modes of (M, K) (all when None)."""
        split = rotor_split(M, K, dof_names or None)
        phi = split.elastic
        w = np.sqrt(split.elastic_omega2)
        if basis is not None:
            phi, w = phi[:, :basis], w[:basis]
        return cls(w, phi, phi.T @ G1 @ phi, pairs, tuple(dof_names))

    def at(self, speed: float, n_modes: int | None = None, shapes: bool = False):
        """Whirl frequencies [Hz] and whirl indices at input speed ``speed`` [rad/s], ascending.

        At exactly zero speed the whirl of degenerate pairs is that of the limit speed -> 0+.
        Returns (frequencies_hz, whirl_index[, complex shapes (n, k)]).
        """
        nb = self.omega.size
        n_modes = nb if n_modes is None else min(n_modes, nb)
        s = speed if speed != 0.0 else 1e-6 * max(float(self.omega[-1]), 1.0)
        A = np.zeros((2 * nb, 2 * nb), dtype=complex)
        A[:nb, nb:] = np.diag(self.omega)
        A[nb:, :nb] = np.diag(self.omega)
        A[nb:, nb:] = 1j * s * self.G1m
        lam, V = np.linalg.eigh(A)
        pos = np.flatnonzero(lam > 0)[:n_modes]
        w = lam[pos]
        eta = V[:nb, pos] / self.omega[:, None]
        q = self.shapes @ eta
        # at rest the frequencies are the basis's own (the tiny speed only picks the whirl)
        f = (w if speed != 0.0 else self.omega[:pos.size]) / (2 * np.pi)
        # the pairs carry each shaft's sense per unit input speed; a negative input reverses it
        wi = whirl_index(q, self.pairs) * (-1.0 if speed < 0 else 1.0)
        return (f, wi, q) if shapes else (f, wi)


@dataclass(frozen=True)
class CampbellResult:
    """Natural frequencies against input speed, excitation lines and their crossings.

    Attributes
    ----------
    speeds_rpm : ndarray (ns,)
        Input (reference-gear) speeds [rpm].
    frequencies_hz : ndarray (ns, k)
        Whirl frequencies, ascending at each speed (branch k = k-th lowest).
    whirl : ndarray (ns, k)
        Whirl indices (+1 forward, -1 backward, 0 planar).
    lines : tuple of dict
        ``{"name", "kind" ("mesh"|"shaft"), "order"}``: f = order * speed / 60 [Hz] with order in
        events per input revolution.
    crossings : tuple of dict
        ``{"speed_rpm", "frequency_hz", "mode", "whirl", "line", "order"}``, by speed.
    basis : int
        Undamped modes in the reduction basis.
    """

    speeds_rpm: np.ndarray
    frequencies_hz: np.ndarray
    whirl: np.ndarray
    lines: tuple
    crossings: tuple
    basis: int
    name: str = ""
    meta: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"name": self.name, "speeds_rpm": self.speeds_rpm.tolist(),
                "frequencies_hz": self.frequencies_hz.tolist(), "whirl_index": self.whirl.tolist(),
                "lines": list(self.lines), "crossings": list(self.crossings), "basis": self.basis,
                **self.meta}

    def csv_text(self) -> str:
        """One row per speed: speed, then f and whirl index of each mode branch."""
        k = self.frequencies_hz.shape[1]
        head = ["speed_rpm"] + [f"f{j + 1}_hz" for j in range(k)] + [f"whirl{j + 1}" for j in range(k)]
        rows = [",".join(head)]
        for s, f, w in zip(self.speeds_rpm, self.frequencies_hz, self.whirl):
            rows.append(",".join([f"{s:.6g}"] + [f"{x:.8g}" for x in f] + [f"{x:.4f}" for x in w]))
        return "\n".join(rows) + "\n"

    def crossings_csv_text(self) -> str:
        rows = ["speed_rpm,frequency_hz,mode,whirl,line,order"]
        rows += [f"{c['speed_rpm']:.6g},{c['frequency_hz']:.8g},{c['mode']},{c['whirl']},"
                 f"{c['line']},{c['order']:.8g}" for c in self.crossings]
        return "\n".join(rows) + "\n"

    def plot(self, ax=None):
        """Campbell diagram (:func:`gearbox.plot.campbell.draw_campbell`); returns the axes."""
        from ..plot.campbell import draw_campbell
        return draw_campbell(self, ax)


def excitation_lines(tx: Transmission, mesh_harmonics: int = 3) -> tuple:
    """Mesh orders 1..mesh_harmonics of every mesh and shaft order 1 of every shaft that carries
    a meshing gear, in events per input revolution (eq. 38's base orders)."""
    ratios = speed_ratios(tx)
    lines = []
    for m in tx.meshes:
        base = mesh_base_orders(tx)[m.name]
        mesh_order = base["mesh"] / base["period_revs"]
        for h in range(1, mesh_harmonics + 1):
            lines.append({"name": f"{m.name} mesh order {h}", "kind": "mesh",
                          "order": h * mesh_order})
    seen = set()
    for m in tx.meshes:
        for g in m.gears:
            s = tx.shaft_of(g)
            if s.name not in seen:
                seen.add(s.name)
                lines.append({"name": f"{s.name} shaft order 1", "kind": "shaft",
                              "order": abs(float(ratios[g]))})
    return tuple(lines)


def find_crossings(speeds_rpm, freqs, whirl, lines) -> tuple:
    """Where each mode branch meets each excitation line (linear between grid speeds)."""
    out = []
    for line in lines:
        d = freqs - line["order"] * speeds_rpm[:, None] / 60.0
        for k in range(freqs.shape[1]):
            dk = d[:, k]
            for i in np.flatnonzero(np.sign(dk[:-1]) * np.sign(dk[1:]) < 0):
                t = dk[i] / (dk[i] - dk[i + 1])
                s = speeds_rpm[i] + t * (speeds_rpm[i + 1] - speeds_rpm[i])
                j = i if t < 0.5 else i + 1
                out.append({"speed_rpm": float(s), "frequency_hz": float(line["order"] * s / 60.0),
                            "mode": k + 1, "whirl": whirl_label(float(whirl[j, k])),
                            "line": line["name"], "order": float(line["order"])})
    return tuple(sorted(out, key=lambda c: (c["speed_rpm"], c["mode"])))


def gyroscopic_modes(tx: Transmission, n_modes: int = 12, basis: int | None = None,
                     element_length: float | None = None) -> GyroscopicModes:
    """Modal basis of a train (with or without FE shafts) for speed-dependent modes.

    basis: number of undamped modes kept (default max(3 n_modes, 30), all when fewer).
    """
    rotor = build_rotor(tx, element_length)
    nb = basis if basis is not None else max(3 * n_modes, 30)
    return GyroscopicModes.of(rotor.M, rotor.K, rotor.G1, whirl_pairs(rotor), nb,
                              rotor.dof_names)


def campbell(tx: Transmission, speed_from_rpm: float, speed_to_rpm: float, points: int = 200,
             n_modes: int = 12, basis: int | None = None, mesh_harmonics: int = 3,
             element_length: float | None = None, progress=None) -> CampbellResult:
    """Campbell diagram of a train between two input speeds [rpm].

    Parameters
    ----------
    tx : Transmission
    speed_from_rpm, speed_to_rpm : float
        Input (reference-gear) speed range [rpm].
    points : int
        Speeds on an even grid.
    n_modes : int
        Mode branches reported (lowest whirl frequencies).
    basis : int, optional
        Undamped modes in the reduction basis (default max(3 n_modes, 30)).
    mesh_harmonics : int
        Mesh-order lines 1..mesh_harmonics of every mesh.
    progress : callable, optional
        ``progress(done, points)``, called after each speed.
    """
    gm = gyroscopic_modes(tx, n_modes, basis, element_length)
    speeds = np.linspace(speed_from_rpm, speed_to_rpm, points)
    k = min(n_modes, gm.omega.size)
    F = np.empty((points, k))
    Wi = np.empty((points, k))
    for i, s in enumerate(speeds):
        F[i], Wi[i] = gm.at(s * RPM, k)
        if progress is not None:
            progress(i + 1, points)
    lines = excitation_lines(tx, mesh_harmonics)
    return CampbellResult(speeds, F, Wi, lines, find_crossings(speeds, F, Wi, lines),
                          gm.omega.size, tx.name)
