"""Displacements at the shaft nodes of a Craig-Bampton system, and the time derivatives they need.

A train with ``"timoshenko"`` shafts is solved on its gears' DOFs q_b plus each shaft's kept
fixed-interface modes eta (:mod:`gearbox.model.reduction`): q_full = T q. The displacement of a
node inside a shaft follows from T directly, u_i = Psi q_b + Phi eta (the mode-displacement
recovery), but that misses the static part of every truncated mode, and at a node on a stiff
bearing, where u_i is small, it is far off: 0.3 % at mesh frequencies of 135-270 Hz, 3 % at
0.46-0.92 kHz and 12 % at 4-8 kHz for the bearing forces of examples/spur_pair_shafts.toml
(cut-off 20 kHz, against the unreduced model). The equation of motion of the interior nodes
themselves (no force acts there; the meshes act on the gears) is exact,

    M_i: q_full'' + C_i: q_full' + K_ii u_i + K_ib u_b = 0
    =>  u_i = Psi u_b - K_ii^-1 (M_i: q_full'' + C_i: q_full'),      Psi = -K_ii^-1 K_ib,

(C the support damping: bearing dampers at their nodes, Rayleigh damping of the shafts), and
with the velocities and accelerations taken from the reduced solution, q_full = T q, it
recovers the nodes with every truncated mode's static part included (the mode-acceleration
method of structural dynamics): 3.5e-6, 9e-5 and 2 % there, the last limited by the reduced
response itself near its resonances. With the gyroscopic term Omega G1 q_full' of the
spinning shaft elements (when the system has it) the relation gains Omega B_g q', so a node is
u = A q + B_1 q' + B_2 q'' + Omega B_g q', and its velocity (a bearing damper's force)
u' = A q' + B_1 q'' + B_2 q''' + Omega B_g q''. Without B_g the bearing forces across the line
of action of the example (small, mostly gyroscopic) were 8e-4 off at 1 kHz.

In a steady state the derivatives come exactly from the harmonics ((i k w0)^p Q_k); in the
time domain from the equations of motion (:func:`accelerations`) and their time derivative at
constant speed (:func:`jerks`). Pure numerics, no I/O.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..core.fourier import FourierSeries
from ..model.system import LTVSystem
from ..transient.integrators import CoefficientTable, mesh_rows

__all__ = ["node_rows", "accelerations", "jerks"]


def node_rows(reduction, dofs, gyroscopic: bool = False) -> tuple:
    """(A, B_1, B_2, B_g), each (len(dofs), n_r): u_full[dofs] = A q + B_1 q' + B_2 q''
    + Omega B_g q' (mode acceleration; B_g zero unless ``gyroscopic``).

    ``reduction`` is the :class:`gearbox.model.reduction.ReducedRotor` of the system (its
    ``T`` and full ``rotor``); ``dofs`` are indices into the full model's DOFs. A DOF of the
    boundary (a gear seat) is a coordinate of the reduced system: A picks it, the B are zero.
    """
    rotor, T = reduction.rotor, reduction.T
    n = rotor.n_dof
    dofs = np.asarray(dofs, dtype=np.int64)
    boundary = np.concatenate([np.asarray(v) for v in rotor.gear_dofs.values()])
    interior = np.setdiff1d(np.arange(n), boundary)
    A, B1, B2, Bg = (np.zeros((dofs.size, T.shape[1])) for _ in range(4))
    at = {int(d): j for j, d in enumerate(interior)}
    inside = np.array([int(d) in at for d in dofs], dtype=bool)
    A[~inside] = T[dofs[~inside]]
    if inside.any():
        local = np.array([at[int(d)] for d in dofs[inside]])
        static = T.copy()
        static[:, len(boundary):] = 0.0          # T's gear columns: [I; Psi]
        A[inside] = static[dofs[inside]]
        K_ii = rotor.K_support[np.ix_(interior, interior)]
        # numpy only (no scipy), as the reduction itself
        B2[inside] = -np.linalg.solve(K_ii, rotor.M[interior] @ T)[local]
        C = getattr(rotor, "C_support", None)
        if C is not None and np.any(C[interior]):
            B1[inside] = -np.linalg.solve(K_ii, C[interior] @ T)[local]
        if gyroscopic and np.any(rotor.G1[interior]):
            Bg[inside] = -np.linalg.solve(K_ii, rotor.G1[interior] @ T)[local]
    return A, B1, B2, Bg


def accelerations(system: LTVSystem, theta, q, qdot, speed_hz: float | None = None) -> np.ndarray:
    """q'' (n_dof, n_t) of the equations of motion (eq. 29) at states (q, q') and angles theta
    [rad], with the system's own STE and no other force:

        M q'' = - K_support q - (C_support + Omega G1) q' - sum_m W_m^T S_m(theta) (z_m - [e_m; 0]),
        z_m = W_m q + c_d W_m q',

    the right-hand side of the time steppers (:func:`gearbox.transient.integrators.ltv_rhs`)
    evaluated for many states at once; ``speed_hz`` (Omega = 2 pi speed_hz) is needed for a
    system with a gyroscopic term. [m/s^2, rad/s^2]
    """
    theta = np.atleast_1d(np.asarray(theta, dtype=float))
    q, qdot = np.atleast_2d(q), np.atleast_2d(qdot)
    force = _support_force(system, speed_hz, q, qdot)
    if system.meshes:
        W, cd = mesh_rows(system)
        vals = CoefficientTable(system.meshes).values(theta)         # (n_t, n_mesh, 6)
        force -= W.T @ _S_times(vals, W @ q + cd[:, None] * (W @ qdot), vals[..., 3].T)
    return np.linalg.solve(np.asarray(system.M, dtype=float), force)


def jerks(system: LTVSystem, theta, speed_hz: float, q, qdot, qddot) -> np.ndarray:
    """The time derivative of :func:`accelerations` at a constant reference speed [Hz]
    (theta' = Omega = 2 pi speed_hz), from states (q, q', q''), shape (n_dof, n_t):

        M q3 = - K_support q' - (C_support + Omega G1) q''
               - sum_m W_m^T [S_m (z_m' - [e_m' theta'; 0]) + theta' dS_m/dtheta (z_m - [e_m; 0])]

    (q3 the third derivative), the mesh functions differentiated term by term (exact Fourier
    series). [m/s^3, rad/s^3]
    """
    theta = np.atleast_1d(np.asarray(theta, dtype=float))
    q, qdot, qddot = np.atleast_2d(q), np.atleast_2d(qdot), np.atleast_2d(qddot)
    force = _support_force(system, speed_hz, qdot, qddot)
    if system.meshes:
        W, cd = mesh_rows(system)
        rate = 2.0 * np.pi * float(speed_hz)
        vals = CoefficientTable(system.meshes).values(theta)
        slopes = CoefficientTable([replace(m, a0=_d(m.a0), a1=_d(m.a1), a2=_d(m.a2),
                                           ste=_d(m.ste)) for m in system.meshes]).values(theta)
        z = W @ q + cd[:, None] * (W @ qdot)
        zd = W @ qdot + cd[:, None] * (W @ qddot)
        g = _S_times(vals, zd, rate * slopes[..., 3].T) \
            + rate * _S_times(slopes, z, vals[..., 3].T)
        force -= W.T @ g
    return np.linalg.solve(np.asarray(system.M, dtype=float), force)


def _support_force(system: LTVSystem, speed_hz, x, xdot) -> np.ndarray:
    """- K_support x - (C_support + Omega G1) x': the constant part of the equations of motion
    (of q, q' in :func:`accelerations`, of their derivatives q', q'' in :func:`jerks`)."""
    force = -np.asarray(system.K_support, dtype=float) @ x
    if system.C_support is not None:
        force -= np.asarray(system.C_support, dtype=float) @ xdot
    force -= _gyroscopic(system, speed_hz) @ xdot
    return force


def _gyroscopic(system: LTVSystem, speed_hz) -> np.ndarray:
    """Omega G1 of the system at the speed, zeros without a gyroscopic term."""
    if not system.has_gyroscopic:
        return np.zeros_like(np.asarray(system.M, dtype=float))
    if speed_hz is None:
        raise ValueError("the system has a gyroscopic term: the accelerations need the speed")
    return system.gyroscopic(speed_hz)


def _d(fs: FourierSeries) -> FourierSeries:
    """d f / d theta as a Fourier series [units per rad]."""
    return FourierSeries(fs.orders, 1j * fs.orders / fs.period_revs * fs.coefficients,
                         fs.period_revs)


def _S_times(vals: np.ndarray, z: np.ndarray, e: np.ndarray) -> np.ndarray:
    """S (z - [e; 0]) for every mesh, S = [[a0, a1], [a1, a2]] from the table values
    (n_t, n_mesh, 6), z (2 n_mesh, n_t), e (n_mesh, n_t). Shape (2 n_mesh, n_t)."""
    a0, a1, a2 = (vals[..., c].T for c in range(3))              # (n_mesh, n_t)
    d = z[0::2] - e
    g = np.empty_like(z)
    g[0::2] = a0 * d + a1 * z[1::2]
    g[1::2] = a1 * d + a2 * z[1::2]
    return g
