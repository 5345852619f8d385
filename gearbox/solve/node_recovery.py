"""Displacements at the shaft nodes of a Craig-Bampton system, and the accelerations they need.

A train with ``"timoshenko"`` shafts is solved on its gears' DOFs q_b plus each shaft's kept
fixed-interface modes eta (:mod:`gearbox.model.reduction`): q_full = T q. The displacement of a
node inside a shaft follows from T directly, u_i = Psi q_b + Phi eta (the mode-displacement
recovery), but that misses the static part of every truncated mode, and at a node on a stiff
bearing, where u_i is small, it is far off: 0.3 % at a 270 Hz mesh frequency, 3 % at 918 Hz
and 12 % at 8 kHz for the bearing forces of examples/spur_pair_shafts.toml (cut-off 20 kHz,
against the unreduced model). The equation of motion of the interior nodes themselves (no
force acts there; the meshes act on the gears) is exact,

    M_ii u_i'' + M_ib u_b'' + K_ii u_i + K_ib u_b = 0
    =>  u_i = Psi u_b - K_ii^-1 M_i: q_full'',      Psi = -K_ii^-1 K_ib,

and with the accelerations taken from the reduced solution, q_full'' = T q'', it recovers the
nodes with every truncated mode's static part included (the mode-acceleration method of
structural dynamics): 3.5e-6, 9e-5 and 2 % there, the last limited by the reduced response
itself near its resonances. So a node is u = A q + B q''.
The LTV equations have no damping or gyroscopic term at the shaft nodes; when they do, their
velocity terms belong in the same relation.

In a steady state q'' comes exactly from the harmonics (-(k w0)^2 Q_k); in the time domain from
the equations of motion, :func:`accelerations`. Pure numerics, no I/O.
"""
from __future__ import annotations

import numpy as np

from ..model.system import LTVSystem
from ..transient.integrators import CoefficientTable, mesh_rows

__all__ = ["node_rows", "accelerations"]


def node_rows(reduction, dofs) -> tuple[np.ndarray, np.ndarray]:
    """(A, B), each (len(dofs), n_r): u_full[dofs] = A q + B q'' (mode acceleration).

    ``reduction`` is the :class:`gearbox.model.reduction.ReducedRotor` of the system (its
    ``T`` and full ``rotor``); ``dofs`` are indices into the full model's DOFs. A DOF of the
    boundary (a gear seat) is a coordinate of the reduced system: A picks it, B is zero.
    """
    rotor, T = reduction.rotor, reduction.T
    n = rotor.n_dof
    dofs = np.asarray(dofs, dtype=np.int64)
    boundary = np.concatenate([np.asarray(v) for v in rotor.gear_dofs.values()])
    interior = np.setdiff1d(np.arange(n), boundary)
    A = np.zeros((dofs.size, T.shape[1]))
    B = np.zeros((dofs.size, T.shape[1]))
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
        B[inside] = -np.linalg.solve(K_ii, rotor.M[interior] @ T)[local]
    return A, B


def accelerations(system: LTVSystem, theta, q, qdot) -> np.ndarray:
    """q'' (n_dof, n_t) of the equations of motion (eq. 29) at states (q, q') and angles theta
    [rad], with the system's own STE and no other force:

        M q'' = F_ste(theta) - K_support q - sum_m W_m^T S_m(theta) (W_m q + c_d W_m q' - [e; 0])

    the right-hand side of the time steppers (:func:`gearbox.transient.integrators.ltv_rhs`)
    evaluated for many states at once. [m/s^2, rad/s^2]
    """
    theta = np.atleast_1d(np.asarray(theta, dtype=float))
    q, qdot = np.atleast_2d(q), np.atleast_2d(qdot)
    force = -np.asarray(system.K_support, dtype=float) @ q
    if system.meshes:
        vals = CoefficientTable(system.meshes).values(theta)      # (n_t, n_mesh, 6)
        W, cd = mesh_rows(system)
        z = W @ q + cd[:, None] * (W @ qdot)                     # (2 n_mesh, n_t)
        a0, a1, a2, e = (vals[..., c].T for c in range(4))       # (n_mesh, n_t)
        g = np.empty_like(z)
        g[0::2] = a0 * (z[0::2] - e) + a1 * z[1::2]
        g[1::2] = a1 * (z[0::2] - e) + a2 * z[1::2]
        force -= W.T @ g
    return np.linalg.solve(np.asarray(system.M, dtype=float), force)
