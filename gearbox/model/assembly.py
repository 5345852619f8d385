"""Assembly of the inertia, mesh, shaft and bearing matrices of a train (eqs. 13-29).

DOFs: 6 per gear, ``q_i = [x, y, z, theta_x, theta_y, theta_z]`` in global axes, gear order of
the description; Z is every shaft axis. Pure functions returning ndarrays; the global matrices
are scattered with a DOF map. References: Vinayak, Singh & Padmanabhan (1995), equation numbers
at the lines that implement them; docs/model.md §1-4.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.errors import Problem, SpecError
from ..core.fourier import FourierSeries
from .description import Mesh, Shaft, SupportDamping, Transmission
from .kinematics import common_period_revs, mesh_geometry, speed_ratios
from .modal import modal_split
from .shaft_fe import disc_gyroscopic
from .system import LTVSystem, MeshTerm

DOF_LABELS = ("x", "y", "z", "theta_x", "theta_y", "theta_z")
# DOF kinds inside one gear's 6-vector, for the per-term shaft scale factors
_KIND = ("t", "t", "a", "r", "r", "s")


def dof_names(tx: Transmission) -> tuple:
    """``("<gear>.x", "<gear>.y", ..., "<gear>.theta_z", ...)``, 6 per gear."""
    return tuple(f"{g.name}.{lab}" for g in tx.gears for lab in DOF_LABELS)


def gear_dofs(tx: Transmission, gear: str) -> np.ndarray:
    """Global indices of a gear's 6 DOFs."""
    k = tx.gear_names.index(gear)
    return np.arange(6 * k, 6 * k + 6)


# ---------------------------------------------------------------------------------------------
# inertia (eq. 16, 28)
# ---------------------------------------------------------------------------------------------
def gear_mass_matrix(gear) -> np.ndarray:
    """M_i = diag(m, m, m, J_d, J_d, J_p) about the gear centroid (eq. 16). [kg, kg m^2]"""
    m, J_d, J_p = gear.inertia()
    return np.diag([m, m, m, J_d, J_d, J_p])


def assemble_mass(tx: Transmission) -> np.ndarray:
    """Global M = blockdiag(M_i) (eq. 28)."""
    n = 6 * len(tx.gears)
    M = np.zeros((n, n))
    for k, g in enumerate(tx.gears):
        M[6 * k:6 * k + 6, 6 * k:6 * k + 6] = gear_mass_matrix(g)
    return M


# ---------------------------------------------------------------------------------------------
# mesh (eqs. 2-15, 25)
# ---------------------------------------------------------------------------------------------
def mesh_w_rows(tx: Transmission, mesh: Mesh) -> np.ndarray:
    """Rows w0, w1 (2 x n) with spring compression delta(s) = (w0 + s w1) q (eqs. 13-14).

    g_k(s) = [p^T, (u_k(s) x p)^T], u_i = r_i e + s q, u_j = -r_j e + s q, and
    delta = g_i q_i - g_j q_j, so w = [g_i, -g_j] scattered onto the two gears' DOFs.
    """
    geo = mesh_geometry(tx, mesh)
    n = 6 * len(tx.gears)
    W = np.zeros((2, n))
    qxp = np.cross(geo.q, geo.p)
    gi0 = np.concatenate([geo.p, np.cross(geo.r_i * geo.e, geo.p)])
    gj0 = np.concatenate([geo.p, np.cross(-geo.r_j * geo.e, geo.p)])
    g1 = np.concatenate([np.zeros(3), qxp])
    ii, jj = gear_dofs(tx, mesh.gears[0]), gear_dofs(tx, mesh.gears[1])
    W[0, ii], W[0, jj] = gi0, -gj0
    W[1, ii], W[1, jj] = g1, -g1
    return W


def stiffness_coefficients(K: float, contact_length, offset):
    """a0 = K Gamma, a1 = K Gamma h, a2 = K (Gamma h^2 + Gamma^3 / 12) (eq. 15 integrated).

    Works on floats or FourierSeries (products are exact convolutions). [N/m, N, N m]
    """
    G, h = contact_length, offset
    a0 = G * K
    a1 = (G * h) * K
    a2 = (G * h * h + G * G * G * (1.0 / 12.0)) * K
    return a0, a1, a2


def mesh_mean_S(mesh: Mesh, contact_length=None, offset=None) -> np.ndarray:
    """Mean 2x2 coefficient matrix [[a0, a1], [a1, a2]] of a mesh. [N/m, N, N m]"""
    G = mesh.contact_length if contact_length is None else contact_length
    h = mesh.offset if offset is None else offset
    a0, a1, a2 = stiffness_coefficients(mesh.stiffness_per_length, G, h)
    return np.array([[a0, a1], [a1, a2]])


def mesh_stiffness_matrix(tx: Transmission, mesh: Mesh, contact_length=None, offset=None):
    """Mean mesh matrix K_m = W^T [[a0, a1], [a1, a2]] W (eq. 15), n x n. [N/m, N, N m]"""
    W = mesh_w_rows(tx, mesh)
    return W.T @ mesh_mean_S(mesh, contact_length, offset) @ W


# ---------------------------------------------------------------------------------------------
# shafts and bearings (eqs. 17-20, 26-27)
# ---------------------------------------------------------------------------------------------
def beam_element(L: float, E: float, A: float, I: float, GJ: float) -> np.ndarray:
    """12 x 12 Euler-Bernoulli beam element along z, node DOFs [x,y,z,tx,ty,tz] x 2.

    Bending in x-z uses (x, theta_y) with theta_y = dx/dz; in y-z, (y, theta_x) with
    theta_x = -dy/dz (right-hand rotations), hence the sign flips of the y-z block.
    """
    EI = E * I
    kb = EI / L ** 3 * np.array([[12, 6 * L, -12, 6 * L],
                                 [6 * L, 4 * L * L, -6 * L, 2 * L * L],
                                 [-12, -6 * L, 12, -6 * L],
                                 [6 * L, 2 * L * L, -6 * L, 4 * L * L]])
    k = np.zeros((12, 12))
    xz = [0, 4, 6, 10]
    yz = [1, 3, 7, 9]
    k[np.ix_(xz, xz)] += kb
    s = np.array([1, -1, 1, -1])
    k[np.ix_(yz, yz)] += kb * np.outer(s, s)
    ax = [2, 8]
    k[np.ix_(ax, ax)] += E * A / L * np.array([[1, -1], [-1, 1]])
    tz = [5, 11]
    k[np.ix_(tz, tz)] += GJ / L * np.array([[1, -1], [-1, 1]])
    return k


def bearing_matrix(offsets, stiffnesses) -> np.ndarray:
    """K_b = sum_k [I; u~_k] diag(K_b1, K_b2, K_b3) [I, u~_k^T] about the gear centre (eq. 17).

    offsets: axial positions of the bearings relative to the gear [m]; bearing axes = global.
    """
    Kb = np.zeros((6, 6))
    for dz, k in zip(offsets, stiffnesses):
        u = np.array([0.0, 0.0, dz])
        T = np.hstack([np.eye(3), _skew(u).T])     # delta r = x + theta x u
        Kb += T.T @ np.diag(k) @ T
    return Kb


def _skew(u):
    return np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])


def shaft_closed_form(shaft: Shaft, a: float, b: float) -> np.ndarray:
    """Shaft matrix of one gear between two simply supported ends (eq. 19), 6 x 6.

    a: gear to bearing 1 (the bearing at the lower axial position), b: gear to bearing 2 [m].
    The X-theta_y coupling carries the sign of the Euler-beam condensation (+ for a > b); the
    printed sign corresponds to a and b swapped.
    """
    EI = shaft.youngs_modulus * shaft.section_second_moment
    K = np.zeros((6, 6))
    K_sB = 3 * EI * (a + b) * ((a - b) ** 2 + a * b) / (a ** 3 * b ** 3)
    K_sR = 3 * EI * (a + b) / (a * b)
    K_sBR = 3 * EI * (a * a - b * b) / (a * a * b * b)
    K_sT = shaft.section_area * shaft.youngs_modulus / (a + b)
    K[0, 0] = K[1, 1] = K_sB
    K[3, 3] = K[4, 4] = K_sR
    K[0, 4] = K[4, 0] = K_sBR
    K[1, 3] = K[3, 1] = -K_sBR
    K[2, 2] = K_sT
    return K


def series(Ka: np.ndarray, Kb: np.ndarray) -> np.ndarray:
    """Term-by-term series combination (eq. 20), zero where either term is zero."""
    out = np.zeros_like(Ka)
    nz = (Ka != 0) & (Kb != 0)
    out[nz] = 1.0 / (1.0 / Ka[nz] + 1.0 / Kb[nz])
    return out


def shaft_fe_nodes(shaft: Shaft):
    """Euler-beam FE of a massless shaft with its bearing springs, before condensation.

    Nodes at the gear seats and bearings; returns (K (6 n_nodes square) [N/m, N, N m],
    {position [m]: node}, master DOFs (the gear nodes' 6 each, in seat order), the other DOFs
    that take part: a node's theta_z without torsion has no stiffness and is left out).
    Shared by the shaft matrix (:func:`shaft_fe_condensed`) and the bearing forces of
    :mod:`gearbox.solve.outputs`, so both condense the same model.
    """
    pos = sorted({s.position for s in shaft.gears} | {b.position for b in shaft.bearings})
    node = {z: k for k, z in enumerate(pos)}
    n = 6 * len(pos)
    K = np.zeros((n, n))
    E, A, I = shaft.youngs_modulus, shaft.section_area, shaft.section_second_moment
    GJ = shaft.shear_modulus * shaft.polar_second_moment if shaft.torsion else 0.0
    for k in range(len(pos) - 1):
        L = pos[k + 1] - pos[k]
        idx = np.arange(6 * k, 6 * k + 12)
        K[np.ix_(idx, idx)] += beam_element(L, E, A, I, GJ)
    for b in shaft.bearings:
        j = 6 * node[b.position]
        K[j:j + 3, j:j + 3] += np.diag(b.stiffness)
    masters = np.concatenate([np.arange(6 * node[s.position], 6 * node[s.position] + 6)
                              for s in shaft.gears])
    others = np.setdiff1d(np.arange(n), masters)
    if not shaft.torsion:
        # theta_z of nodes that carry no gear has no stiffness at all: not part of the problem
        others = others[others % 6 != 5]
    return K, node, masters, others


def shaft_fe_condensed(shaft: Shaft) -> tuple[list, np.ndarray]:
    """Euler-beam FE of the shaft with bearing springs, condensed onto its gear nodes.

    Returns (gear names in seat order, K (6 n_g x 6 n_g)). This is the exact stiffness of a
    massless Euler shaft, so it also gives the influence coefficients of eqs. (26-27).
    """
    K, _, masters, others = shaft_fe_nodes(shaft)
    if others.size:
        Kii = K[np.ix_(others, others)]
        Kim = K[np.ix_(others, masters)]
        # numpy only: the FMU builds systems at run time and must not need scipy
        Kc = K[np.ix_(masters, masters)] - Kim.T @ np.linalg.solve(Kii, Kim)
    else:
        Kc = K[np.ix_(masters, masters)]
    return [s.gear for s in shaft.gears], 0.5 * (Kc + Kc.T)


def shaft_paper(shaft: Shaft) -> tuple[list, np.ndarray]:
    """One gear between two bearings as the paper does it: eq. (19) in series (eq. 20) with the
    bearing matrix of eq. (17)."""
    seat = shaft.gears[0]
    b1, b2 = sorted(shaft.bearings, key=lambda b: b.position)
    a, b = seat.position - b1.position, b2.position - seat.position
    Ks = shaft_closed_form(shaft, a, b)
    Kb = bearing_matrix([-a, b], [b1.stiffness, b2.stiffness])
    return [seat.gear], series(Ks, Kb)


def apply_scale(shaft: Shaft, K: np.ndarray) -> np.ndarray:
    """Multiply each term of a condensed shaft matrix by its calibration factor."""
    if not shaft.stiffness_scale:
        return K
    kinds = np.array([_KIND[i % 6] for i in range(K.shape[0])])
    S = np.ones_like(K)
    for term, pair in (("bending", ("t", "t")), ("rocking", ("r", "r")), ("axial", ("a", "a")),
                       ("torsion", ("s", "s"))):
        S[np.ix_(kinds == pair[0], kinds == pair[1])] = shaft.scale(term)
    c = shaft.scale("coupling")
    S[np.ix_(kinds == "t", kinds == "r")] = c
    S[np.ix_(kinds == "r", kinds == "t")] = c
    return K * S


def shaft_matrix(shaft: Shaft) -> tuple[list, np.ndarray]:
    """Condensed, calibrated stiffness of one shaft on its bearings onto its gears."""
    if shaft.model == "timoshenko":
        # a shaft with mass has no stiffness-only condensation onto the gears: refuse rather
        # than silently drop its inertia (gearbox.model.rotor keeps its nodes, and
        # gearbox.model.settings.build reduces them by Craig-Bampton)
        raise SpecError([Problem(f"shafts.{shaft.name}.model", "the massless 6-DOF-per-gear "
                                 "assembly (build_system, the paper's reduced 3-DOF pair model) "
                                 "needs the readings 'fe' or 'paper'; a 'timoshenko' shaft keeps "
                                 "its nodes: gearbox.model.settings.build reduces them by "
                                 "Craig-Bampton for the time-varying solvers", shaft.model)])
    gears, K = shaft_paper(shaft) if shaft.model == "paper" else shaft_fe_condensed(shaft)
    return gears, apply_scale(shaft, K)


def assemble_support(tx: Transmission) -> np.ndarray:
    """Global shaft-bearing stiffness K_sb (eqs. 26-27)."""
    n = 6 * len(tx.gears)
    K = np.zeros((n, n))
    for s in tx.shafts:
        gears, Ks = shaft_matrix(s)
        idx = np.concatenate([gear_dofs(tx, g) for g in gears])
        K[np.ix_(idx, idx)] += Ks
    return K


# ---------------------------------------------------------------------------------------------
# bearing displacements and support damping (docs/model.md, "Damping")
# ---------------------------------------------------------------------------------------------
def bearing_displacement_rows(tx: Transmission, shaft: Shaft) -> np.ndarray:
    """Rows U (n_bearings, 3, n_dof): the shaft's displacement at bearing k along global X, Y, Z
    is U[k] q [m], q the gears' DOFs.

    "fe" shafts: the bearing-node displacements of the massless Euler shaft follow from its
    gear-node displacements by the static condensation that gives the shaft matrix
    (:func:`shaft_fe_condensed`, before ``stiffness_scale``). "paper" shafts (eq. 19 in series
    with eq. 17): the bearing spring carries the support force of the gear split by the statics
    of the shaft (:func:`bearing_reaction_rows`), so its deflection is that force over its
    stiffness (0 where the bearing is free).
    """
    n = 6 * len(tx.gears)
    if shaft.model == "paper":
        R = bearing_reaction_rows(tx, shaft)
        k = np.array([b.stiffness for b in shaft.bearings], dtype=float)     # (n_b, 3)
        inv = np.divide(1.0, k, out=np.zeros_like(k), where=k > 0)
        return R * inv[:, :, None]
    K, node, masters, others = shaft_fe_nodes(shaft)
    nn = K.shape[0]
    # node displacements u = T q_masters (massless shaft: no force on the other nodes)
    T = np.zeros((nn, masters.size))
    T[masters, np.arange(masters.size)] = 1.0
    if others.size:
        T[others] = -np.linalg.solve(K[np.ix_(others, others)], K[np.ix_(others, masters)])
    gdofs = np.concatenate([gear_dofs(tx, s.gear) for s in shaft.gears])
    rows = np.zeros((len(shaft.bearings), 3, n))
    for k, b in enumerate(shaft.bearings):
        j = 6 * node[b.position]
        rows[k][:, gdofs] = T[j:j + 3]
    return rows


def bearing_reaction_rows(tx: Transmission, shaft: Shaft) -> np.ndarray:
    """Lever-rule split of a "paper" shaft's support force K_s q onto its two bearings: rows
    (n_bearings, 3, n_dof) of each bearing's spring force along X, Y, Z [N]; the axial force in
    proportion to the bearings' axial stiffnesses."""
    n = 6 * len(tx.gears)
    seat = shaft.gears[0]
    order = sorted(range(len(shaft.bearings)), key=lambda k: shaft.bearings[k].position)
    k1, k2 = order[0], order[-1]
    b1, b2 = shaft.bearings[k1], shaft.bearings[k2]
    a, b = seat.position - b1.position, b2.position - seat.position
    gears, Ks = shaft_matrix(shaft)
    P = np.zeros((6, n))                  # force and moment the gear puts on the shaft: K_s q
    P[:, gear_dofs(tx, seat.gear)] = Ks
    L = a + b
    rows = np.zeros((len(shaft.bearings), 3, n))
    # equilibrium of the massless shaft about the gear centre, bearings at z = -a and z = +b:
    # R1 + R2 = P_f,  sum z_k e_z x R_k = P_m  ->  x: -a R1x + b R2x = My;  y: a R1y - b R2y = Mx
    rows[k1, 0] = (b * P[0] - P[4]) / L
    rows[k2, 0] = (a * P[0] + P[4]) / L
    rows[k1, 1] = (b * P[1] + P[3]) / L
    rows[k2, 1] = (a * P[1] - P[3]) / L
    kz1, kz2 = b1.stiffness[2], b2.stiffness[2]
    if kz1 + kz2 > 0:
        rows[k1, 2] = kz1 / (kz1 + kz2) * P[2]
        rows[k2, 2] = kz2 / (kz1 + kz2) * P[2]
    return rows


def assemble_bearing_damping(tx: Transmission) -> np.ndarray:
    """C_b = sum over bearings of U_k^T diag(c_b) U_k on the gears' DOFs [N s/m, N s, N m s].

    The shafts are massless, so their bearing nodes carry no inertia: the damper is applied on
    the static deflection shape of the shaft (the displacement rows of
    :func:`bearing_displacement_rows`). That is exact to first order in the damping, i.e. while
    c_b omega is small against the bearing and shaft stiffness it acts through; a damper as
    stiff as the spring beside it would also change the shape, which a massless shaft cannot
    show (a Timoshenko shaft keeps its bearing nodes, where the damper is exact).
    """
    n = 6 * len(tx.gears)
    C = np.zeros((n, n))
    for s in tx.shafts:
        gears, Cs = shaft_bearing_damping(tx, s)
        if Cs is not None:
            idx = np.concatenate([gear_dofs(tx, g) for g in gears])
            C[np.ix_(idx, idx)] += Cs
    return 0.5 * (C + C.T)


def shaft_bearing_damping(tx: Transmission, shaft: Shaft):
    """The bearing dampers of one massless shaft on its gears' DOFs, as :func:`shaft_matrix` gives
    its stiffness: (gear names in seat order, sum_k U_k^T diag(c_b) U_k (6 n_g square)), or
    (gears, None) for a shaft without dampers (see :func:`assemble_bearing_damping`)."""
    gears = [seat.gear for seat in shaft.gears]
    c = np.array([b.damping for b in shaft.bearings], dtype=float)
    if not np.any(c > 0):
        return gears, None
    cols = np.concatenate([gear_dofs(tx, g) for g in gears])
    U = bearing_displacement_rows(tx, shaft)[:, :, cols]
    C = np.zeros((cols.size, cols.size))
    for k in range(len(shaft.bearings)):
        C += U[k].T @ (c[k][:, None] * U[k])
    return gears, C


def rayleigh_matrix(sd: SupportDamping, M: np.ndarray, K_support: np.ndarray,
                    rigid_modes) -> np.ndarray:
    """alpha M_e + beta K_support, M_e = M - M R R^T M with R the M-orthonormal rigid-body modes
    of the mean stiffness (a free train's rotation is not damped; K_support has them in its null
    space already). ``rigid_modes()`` gives R, asked only when alpha > 0 (the gear model and the
    model with shaft nodes split their modes differently). [N s/m, N s, N m s]"""
    C = np.zeros_like(M)
    if sd.alpha > 0:
        MR = M @ rigid_modes()
        C += sd.alpha * (M - MR @ MR.T)
    if sd.beta > 0:
        C += sd.beta * K_support
    return 0.5 * (C + C.T)


def assemble_mesh(tx: Transmission) -> np.ndarray:
    """Global mean mesh stiffness K_m,o (eq. 25), scattered block by block: a mesh only touches
    the 12 DOFs of its two gears, which keeps a 200-gear chain cheap."""
    n = 6 * len(tx.gears)
    K = np.zeros((n, n))
    for m in tx.meshes:
        idx = np.concatenate([gear_dofs(tx, m.gears[0]), gear_dofs(tx, m.gears[1])])
        Wl = mesh_w_rows(tx, m)[:, idx]
        K[np.ix_(idx, idx)] += Wl.T @ mesh_mean_S(m) @ Wl
    return K


def assemble_stiffness(tx: Transmission) -> np.ndarray:
    """Mean stiffness K = K_m,o + K_sb of the LTI eigenproblem (eq. 30)."""
    return assemble_mesh(tx) + assemble_support(tx)


# ---------------------------------------------------------------------------------------------
# the LTV system (eq. 29)
# ---------------------------------------------------------------------------------------------
def mesh_terms(tx: Transmission, mesh_functions, period_revs: int, w_rows) -> list:
    """The mesh terms of the LTV system (eqs. 15, 29): each mesh's a0, a1, a2 (eq. 15) and STE
    from its functions ``{mesh name: (Gamma, h, e)}`` (meshes not listed: mean Gamma, h, no
    STE), with the rows ``w_rows(mesh)`` (2 x n) in the system's coordinates."""
    mesh_functions = mesh_functions or {}
    terms = []
    for m in tx.meshes:
        if m.name in mesh_functions:
            G, h, e = mesh_functions[m.name]
        else:
            G = FourierSeries.constant(m.contact_length, period_revs)
            h = FourierSeries.constant(m.offset, period_revs)
            e = FourierSeries.zero(period_revs)
        a0, a1, a2 = stiffness_coefficients(m.stiffness_per_length, G, h)
        terms.append(MeshTerm(name=m.name, W=w_rows(m), a0=a0, a1=a1, a2=a2, ste=e,
                              damping=m.damping, sources=(float(m.stiffness_per_length), G, h)))
    return terms


def assemble_gyroscopic(tx: Transmission) -> np.ndarray:
    """G1 of the gears: each a disc spinning at r_g Omega about Z (r_g its signed speed ratio),
    J_p r_g on (theta_x, theta_y) (:func:`gearbox.model.shaft_fe.disc_gyroscopic`); per unit
    reference speed [kg m^2]. Massless shafts carry no gyroscopic term of their own."""
    ratios = speed_ratios(tx)
    n = 6 * len(tx.gears)
    G = np.zeros((n, n))
    for g in tx.gears:
        idx = gear_dofs(tx, g.name)
        G[np.ix_(idx, idx)] += float(ratios[g.name]) * disc_gyroscopic(g.inertia()[2])
    return G


def build_system(tx: Transmission, mesh_functions: dict | None = None,
                 gyroscopic: bool = False) -> LTVSystem:
    """Assemble the low-rank LTV system of a train (eq. 29).

    Parameters
    ----------
    tx : Transmission
    mesh_functions : dict, optional
        ``{mesh name: (contact_length, offset, ste)}`` as FourierSeries over the common period
        (see :mod:`gearbox.excitation.functions`). Meshes not listed keep their mean Gamma, h and no STE:
        the LTI system.
    gyroscopic : bool
        Include the gears' gyroscopic term Omega G1 q' (:func:`assemble_gyroscopic`); the paper
        leaves it out.
    """
    ratios = speed_ratios(tx)
    N = common_period_revs(ratios)
    terms = mesh_terms(tx, mesh_functions, N, lambda m: mesh_w_rows(tx, m))
    M, K_support, names = assemble_mass(tx), assemble_support(tx), dof_names(tx)
    C = assemble_bearing_damping(tx)
    if tx.support_damping.active:
        K_mean = K_support + sum(t.W.T @ t.S_mean() @ t.W for t in terms)
        C = C + rayleigh_matrix(tx.support_damping, M, K_support,
                                lambda: modal_split(M, K_mean, names).rigid)
    return LTVSystem(dof_names=names, M=M, K_support=K_support,
                     C_support=C if np.any(C) else None,
                     G1=assemble_gyroscopic(tx) if gyroscopic else None,
                     meshes=tuple(terms), period_revs=N,
                     speed_ratios=np.array([float(ratios[g]) for g in tx.gear_names]),
                     gear_names=tx.gear_names, reference_gear=tx.reference)


def mesh_base_orders(tx: Transmission) -> dict[str, dict]:
    """Per mesh: base orders of mesh order 1 and of shaft order 1 of each gear (eq. 38)."""
    ratios = speed_ratios(tx)
    N = common_period_revs(ratios)
    out = {}
    for m in tx.meshes:
        gi, gj = m.gears
        si, sj = abs(ratios[gi]) * N, abs(ratios[gj]) * N
        out[m.name] = {"mesh": int(tx.gear(gi).teeth * si), "shaft_i": int(si), "shaft_j": int(sj),
                       "period_revs": N}
    return out


def contact_ratio(tx: Transmission, mesh: Mesh, addendum_factor: float = 1.0) -> float:
    """Transverse involute contact ratio of standard full-depth teeth (addendum = m_n h_a*).

    Used only by the geometric excitation model; the paper's reading (pressure angle 0) has no
    involute geometry, so there the user gives the contact ratio explicitly.
    """
    gi, gj = tx.gear(mesh.gears[0]), tx.gear(mesh.gears[1])
    phi = gi.transverse_pressure_angle
    if phi <= 0:
        raise ValueError("contact ratio needs a positive pressure angle")
    mn = gi.transverse_module * math.cos(gi.helix_angle)
    def arm(g):
        ra = g.pitch_radius + addendum_factor * mn
        return math.sqrt(ra * ra - g.base_radius ** 2)
    C = gi.pitch_radius + gj.pitch_radius
    path = arm(gi) + arm(gj) - C * math.sin(phi)
    base_pitch = 2 * math.pi * gi.base_radius / gi.teeth
    return path / base_pitch
