"""The linear time-varying equations of motion of a train, in low-rank form (eq. 29).

    M q'' + C(theta) q' + K(theta) q = F_ste(theta) + Q(t),      theta = integral of Omega dt

with, for each mesh m (eq. 15 in the closed form of docs/model.md §2),

    K_m(theta) = W_m^T S_m(theta) W_m,   S_m = [[a0, a1], [a1, a2]],   W_m = [w0; w1]  (2 x n)
    C(theta)   = sum_m c_d,m K_m(theta)                                  (eq. 21)
    F_ste      = sum_m W_m^T [a0 e, a1 e]^T                              (eq. 11)
    K(theta)   = K_support + sum_m K_m(theta)                            (eqs. 22-29)
    C(theta)  += C_support, constant: bearing dampers and Rayleigh support damping
    C(theta)  += Omega G1 with Omega the reference speed [rad/s]: gyroscopic coupling of the
                 spinning gears (and shafts), skew-symmetric, linear in the speed

so the whole time variation has rank 2 per mesh. theta is the angle of the reference gear [rad];
the coefficient functions are :class:`~gearbox.core.fourier.FourierSeries` over the train's common
period. This module holds the data and evaluates it; solvers live in their own modules.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..core.fourier import FourierSeries


@dataclass(frozen=True)
class MeshTerm:
    """One mesh's contribution to the LTV system.

    Attributes
    ----------
    name : str
    W : ndarray, shape (2, n)
        Rows w0, w1: the spring compression at contact-line coordinate s is (w0 + s w1) q [m].
    a0, a1, a2 : FourierSeries
        K*Gamma [N/m], K*Gamma*h [N], K*(Gamma*h**2 + Gamma**3/12) [N m].
    ste : FourierSeries
        Static transmission error e(theta) along the line of action [m]; positive e compresses.
    damping : float
        c_d [s], mesh damping proportional to the mesh stiffness (eq. 21).
    sources : (float, FourierSeries, FourierSeries) or None
        (K [N/m^2], Gamma [m], h [m]) that a0, a1, a2 were formed from (eq. 15), so that a
        solver can evaluate Gamma and h and form a0, a1, a2 pointwise (a2 as a series has
        about three times the orders of Gamma); None when a0, a1, a2 are given directly.
    """

    name: str
    W: np.ndarray
    a0: FourierSeries
    a1: FourierSeries
    a2: FourierSeries
    ste: FourierSeries
    damping: float = 0.0
    sources: tuple | None = None

    def S(self, theta: float) -> np.ndarray:
        """2x2 stiffness coefficient matrix at angle theta [N/m, N, N m]."""
        a0, a1, a2 = float(self.a0(theta)), float(self.a1(theta)), float(self.a2(theta))
        return np.array([[a0, a1], [a1, a2]])

    def S_mean(self) -> np.ndarray:
        return np.array([[self.a0.mean, self.a1.mean], [self.a1.mean, self.a2.mean]])

    def force_coefficients(self) -> tuple[FourierSeries, FourierSeries]:
        """(a0*e, a1*e): generalized STE force per unit w0 and w1 [N, N m]."""
        return self.a0 * self.ste, self.a1 * self.ste


@dataclass(frozen=True)
class LTVSystem:
    """Assembled equations of motion of a train at constant mean speed.

    Attributes
    ----------
    dof_names : tuple of str
        ``"<gear>.<x|y|z|theta_x|theta_y|theta_z>"``, 6 per gear in gear order.
    M : ndarray (n, n)
        Mass matrix [kg, kg m^2] (eqs. 16, 28).
    K_support : ndarray (n, n)
        Shaft and bearing stiffness, constant (eqs. 17-20, 26-27) [N/m, N, N m].
    C_support : ndarray (n, n) or None
        Constant damping of the shafts and bearings (bearing dampers, Rayleigh support damping;
        docs/model.md, "Damping") [N s/m, N s, N m s]; None: none. It must not damp the rigid-body
        modes (the periodic solvers check).
    G1 : ndarray (n, n) or None
        Gyroscopic matrix per unit reference speed [kg m^2] (skew-symmetric; each body's spin
        ratio included): the term Omega G1 q' of the equations of motion at reference speed
        Omega [rad/s] (docs/model.md §3). None: no gyroscopic term (the paper's model).
    meshes : tuple of MeshTerm
    period_revs : int
        Reference-gear revolutions in the common period of all mesh functions.
    speed_ratios : ndarray (n_gears,)
        Revolutions of each gear per revolution of the reference gear (sign: sense of rotation).
    """

    dof_names: tuple
    M: np.ndarray
    K_support: np.ndarray
    meshes: tuple
    period_revs: int = 1
    speed_ratios: np.ndarray = field(default_factory=lambda: np.ones(1))
    gear_names: tuple = ()
    reference_gear: str = ""
    C_support: np.ndarray | None = None
    G1: np.ndarray | None = None

    @property
    def n_dof(self) -> int:
        return self.M.shape[0]

    def dof_index(self, name: str) -> int:
        try:
            return self.dof_names.index(name)
        except ValueError:
            raise KeyError(f"unknown DOF {name!r}; known: {', '.join(self.dof_names)}") from None

    def time_averaged(self) -> "LTVSystem":
        """The LTI model (paper §6): each mesh's stiffness coefficients a0, a1, a2 replaced by
        their means over the period, the STE kept, so the excitation is kbar e(theta).

        The means of the coefficients, not the coefficients of the mean contact length
        (mean(Gamma^3) != mean(Gamma)^3). The one LTI averaging of the library.
        """
        N = self.period_revs
        meshes = tuple(replace(m, a0=FourierSeries.constant(m.a0.mean, N),
                               a1=FourierSeries.constant(m.a1.mean, N),
                               a2=FourierSeries.constant(m.a2.mean, N), sources=None)
                       for m in self.meshes)
        return replace(self, meshes=meshes)

    def mean_stiffness(self) -> np.ndarray:
        K = self.K_support.copy()
        for m in self.meshes:
            K += m.W.T @ m.S_mean() @ m.W
        return K

    def support_damping(self) -> np.ndarray:
        """C_support as an (n, n) array (zeros when the system has none)."""
        if self.C_support is None:
            return np.zeros_like(self.M, dtype=float)
        return np.asarray(self.C_support, dtype=float)

    @property
    def has_gyroscopic(self) -> bool:
        return self.G1 is not None and bool(np.any(self.G1))

    def gyroscopic(self, speed_hz: float) -> np.ndarray:
        """Omega G1 at a reference speed [Hz] (Omega = 2 pi speed_hz) [N s/m, N s, N m s]."""
        if self.G1 is None:
            return np.zeros_like(self.M, dtype=float)
        return (2.0 * np.pi * float(speed_hz)) * np.asarray(self.G1, dtype=float)

    def mean_damping(self) -> np.ndarray:
        """C_support + sum_m c_d,m W_m^T mean(S_m) W_m (eq. 21 averaged)."""
        C = self.support_damping().copy()
        for m in self.meshes:
            C += m.damping * (m.W.T @ m.S_mean() @ m.W)
        return C

    def stiffness(self, theta: float) -> np.ndarray:
        K = self.K_support.copy()
        for m in self.meshes:
            K += m.W.T @ m.S(theta) @ m.W
        return K

    def damping(self, theta: float) -> np.ndarray:
        C = self.support_damping().copy()
        for m in self.meshes:
            C += m.damping * (m.W.T @ m.S(theta) @ m.W)
        return C

    def ste_force(self, theta: float) -> np.ndarray:
        F = np.zeros(self.n_dof)
        for m in self.meshes:
            e = float(m.ste(theta))
            F += m.W.T @ (m.S(theta)[:, 0] * e)
        return F

    def mesh_compression(self, q: np.ndarray, theta: float) -> np.ndarray:
        """Dynamic transmission error of each mesh at mid contact line, minus STE [m]."""
        return np.array([m.W[0] @ q - float(m.ste(theta)) for m in self.meshes])
