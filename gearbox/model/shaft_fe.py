"""Timoshenko beam finite elements of a rotating shaft: stiffness, mass, gyroscopic matrices.

Each element has two nodes with the DOFs ``[x, y, z, theta_x, theta_y, theta_z]`` of
:mod:`gearbox.model.assembly` (Z along the shaft). Bending in x-z uses (x, theta_y) with
theta_y the section rotation (= dx/dz without shear), in y-z (y, theta_x) with theta_x = -dy/dz
(right-hand rotations), axial z and torsion theta_z. The bending part is the shear-deformable
element with the cubic interpolation that satisfies the static Timoshenko equations exactly
(Friedman & Kosmatka, Comput. Struct. 47, 1993; Nelson, J. Mech. Des. 102, 1980), so the
stiffness is exact for a static load and the consistent translational and rotary mass follow
from the same shape functions. The gyroscopic matrix is that of a thin slice spinning about Z,
rho I_p Omega (theta_x theta_y' - theta_y theta_x') per unit length, integrated with the rotation
shape functions. docs/model.md §3.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

# element DOF positions of the two bending planes, axial and torsion inside a 12-vector
XZ = (0, 4, 6, 10)          # x1, theta_y1, x2, theta_y2
YZ = (1, 3, 7, 9)           # y1, theta_x1, y2, theta_x2
AX = (2, 8)
TZ = (5, 11)
# theta_x = -dy/dz: the y-z plane in the standard (w, dw/dz) convention is (y, -theta_x)
_SYZ = np.array([1.0, -1.0, 1.0, -1.0])


@lru_cache(maxsize=1)
def _gauss() -> tuple:
    """5-point Gauss-Legendre nodes and weights on [-1, 1], exact for degree 9 (products of
    cubics); made on first use (numpy.polynomial is not imported with gearbox)."""
    return np.polynomial.legendre.leggauss(5)


@dataclass(frozen=True)
class Section:
    """A round shaft section and material.

    Attributes
    ----------
    E, G : float
        Young's and shear modulus. [Pa]
    rho : float
        Density. [kg/m^3]
    A, I : float
        Area [m^2] and second moment about a diameter [m^4]; the polar second moment is 2 I.
    kappa : float
        Shear correction factor (0 < kappa <= 1); ``math.inf`` gives the Euler-Bernoulli beam.
    """

    E: float
    G: float
    rho: float
    A: float
    I: float
    kappa: float

    @property
    def Ip(self) -> float:
        """Polar second moment of area 2 I. [m^4]"""
        return 2.0 * self.I


def cowper_shear_factor(outer_diameter: float, inner_diameter: float, poisson: float) -> float:
    """Shear correction factor of a tube, Cowper (J. Appl. Mech. 33, 1966), Table 1.

    kappa = 6 (1 + nu) (1 + m^2)^2 / [(7 + 6 nu)(1 + m^2)^2 + (20 + 12 nu) m^2], m = d_i / d_o;
    solid section (m = 0): 6 (1 + nu) / (7 + 6 nu), 0.886 for nu = 0.3.
    """
    m2 = (inner_diameter / outer_diameter) ** 2
    nu = poisson
    return 6 * (1 + nu) * (1 + m2) ** 2 / ((7 + 6 * nu) * (1 + m2) ** 2 + (20 + 12 * nu) * m2)


def shear_parameter(L: float, sec: Section) -> float:
    """Phi = 12 E I / (kappa G A L^2): 0 for an Euler beam. [-]"""
    if math.isinf(sec.kappa):
        return 0.0
    return 12.0 * sec.E * sec.I / (sec.kappa * sec.G * sec.A * L * L)


def _shape_functions(xi: np.ndarray, L: float, phi: float):
    """Displacement N (4, nq) and section-rotation Nr (4, nq) of the Timoshenko element on
    [w1, theta1, w2, theta2] with theta = dw/dz - shear strain (Friedman & Kosmatka 1993)."""
    c = 1.0 / (1.0 + phi)
    x2, x3 = xi * xi, xi ** 3
    N = c * np.array([2 * x3 - 3 * x2 - phi * xi + 1 + phi,
                      L * (x3 - (2 + phi / 2) * x2 + (1 + phi / 2) * xi),
                      -2 * x3 + 3 * x2 + phi * xi,
                      L * (x3 - (1 - phi / 2) * x2 - phi / 2 * xi)])
    Nr = c * np.array([6.0 / L * (x2 - xi),
                       3 * x2 - (4 + phi) * xi + 1 + phi,
                       -6.0 / L * (x2 - xi),
                       3 * x2 - (2 - phi) * xi])
    return N, Nr


def _plane_matrices(L: float, sec: Section):
    """4 x 4 bending stiffness, translational mass, rotary mass and the rotation integral
    int Nr^T Nr dz of one plane in the standard (w, dw/dz) convention."""
    phi = shear_parameter(L, sec)
    EI = sec.E * sec.I
    k = EI / ((1 + phi) * L ** 3) * np.array([
        [12, 6 * L, -12, 6 * L],
        [6 * L, (4 + phi) * L * L, -6 * L, (2 - phi) * L * L],
        [-12, -6 * L, 12, -6 * L],
        [6 * L, (2 - phi) * L * L, -6 * L, (4 + phi) * L * L]])
    gx, gw = _gauss()
    xi = 0.5 * (gx + 1.0)
    w = 0.5 * L * gw
    N, Nr = _shape_functions(xi, L, phi)
    mt = sec.rho * sec.A * (N * w) @ N.T
    rr = (Nr * w) @ Nr.T
    # exact symmetry (quadrature rounding would leave 1e-20 asymmetries)
    return k, 0.5 * (mt + mt.T), 0.5 * (rr + rr.T)


@lru_cache(maxsize=256)
def element_matrices(L: float, sec: Section, torsion: bool = True):
    """Stiffness K, mass M and unit-speed gyroscopic matrix G1 of one element (12 x 12).

    The equations of motion are M q'' + Omega G1 q' + K q = f with Omega the shaft's spin about
    +Z [rad/s]; G1 is skew-symmetric. ``torsion=False`` leaves theta_z without stiffness and
    inertia (the shaft does not carry torque between its gears, as in the paper's examples).

    Returns
    -------
    K [N/m, N, N m], M [kg, kg m, kg m^2], G1 [kg m^2] : ndarray (12, 12)
    """
    kb, mt, rr = _plane_matrices(L, sec)
    K = np.zeros((12, 12))
    M = np.zeros((12, 12))
    s = np.outer(_SYZ, _SYZ)
    mr = sec.rho * sec.I * rr
    for idx, sign in ((XZ, 1.0), (YZ, s)):
        ix = np.ix_(idx, idx)
        K[ix] += kb * sign
        M[ix] += (mt + mr) * sign
    bar = np.array([[1.0, -1.0], [-1.0, 1.0]])
    cons = np.array([[2.0, 1.0], [1.0, 2.0]]) / 6.0
    K[np.ix_(AX, AX)] += sec.E * sec.A / L * bar
    M[np.ix_(AX, AX)] += sec.rho * sec.A * L * cons
    if torsion:
        K[np.ix_(TZ, TZ)] += sec.G * sec.Ip / L * bar
        M[np.ix_(TZ, TZ)] += sec.rho * sec.Ip * L * cons
    # theta_y = Nr q_xz, theta_x = -Nr (s q_yz): the virtual work of the spin moments
    # rho Ip Omega (theta_y', -theta_x') on (theta_x, theta_y) gives G1 = rho Ip (Ax^T Ay - Ay^T Ax)
    G1 = np.zeros((12, 12))
    cross = sec.rho * sec.Ip * rr      # int Nr^T Nr dz times rho Ip
    # Ax^T Ay = -(s Nr)^T Nr -> rows YZ, columns XZ
    block = -(_SYZ[:, None] * cross)
    G1[np.ix_(YZ, XZ)] += block
    G1[np.ix_(XZ, YZ)] -= block.T
    # cached (a meshed span repeats one element): hand out read-only arrays
    for a in (K, M, G1):
        a.flags.writeable = False
    return K, M, G1


def disc_gyroscopic(polar_inertia: float) -> np.ndarray:
    """Unit-speed gyroscopic matrix of a rigid disc on its node's 6 DOFs (6 x 6) [kg m^2].

    The spin axis of a disc tilted by (theta_x, theta_y) points along (theta_y, -theta_x, 1), so
    dH/dt adds J_p Omega theta_y' to the theta_x equation and -J_p Omega theta_x' to theta_y.
    """
    G = np.zeros((6, 6))
    G[3, 4] = polar_inertia
    G[4, 3] = -polar_inertia
    return G


def mesh_positions(stations, length: float, element_length: float) -> np.ndarray:
    """Node positions along a shaft: its ends and every station (gear seat, bearing), each span
    between neighbours cut into the fewest equal elements no longer than ``element_length``. [m]"""
    pts = sorted({0.0, float(length)} | {float(z) for z in stations})
    out = [pts[0]]
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(1, math.ceil((b - a) / element_length - 1e-9))
        out.extend(a + (b - a) * np.arange(1, n + 1) / n)
    return np.array(out)


def shaft_matrices(positions: np.ndarray, sec: Section, torsion: bool = True):
    """Assembled K, M, G1 of a shaft meshed at ``positions`` (6 DOFs per node, node order).

    Bearings and gears are added by the caller at their nodes.
    """
    n = 6 * positions.size
    K, M, G1 = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
    for e, L in enumerate(np.diff(positions)):
        ke, me, ge = element_matrices(float(L), sec, torsion)
        sl = slice(6 * e, 6 * e + 12)
        K[sl, sl] += ke
        M[sl, sl] += me
        G1[sl, sl] += ge
    return K, M, G1
