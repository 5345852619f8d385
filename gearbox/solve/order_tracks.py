"""Outputs against speed: r.m.s. and order tracks of named outputs (paper §6, Figs. 16-17).

For each speed the harmonic balance gives the harmonics of the response rows the outputs need
(:mod:`gearbox.solve.outputs`), batched over speeds exactly as
:func:`gearbox.solve.harmonic_balance.response_rms` does for one DOF; the outputs' harmonics then
follow by exact convolution. An *order track* is the r.m.s. of one order of an output against
speed, sqrt(2) |Y_k| [output unit]: over all orders the squares sum to the square of the total
r.m.s. The tracked orders are named after the excitation: the mesh harmonics (n-th mesh
harmonic, ``"2x mesh"``) and the shaft orders of each gear (``"1x pinion"``). Pure numerics: no I/O.
"""
from __future__ import annotations

import numpy as np

from ..core.errors import SolverError
from ..model.description import Transmission
from .galerkin import force_matrix, rigid_coordinates, solve_reduced
from .outputs import convolve_outputs, term_rows, unloading
from .periodic import Prepared, two_sided

__all__ = ["named_orders", "output_map"]


def named_orders(tx: Transmission, mesh_orders: int = 4, shaft_orders: int = 2,
                 system=None) -> tuple:
    """((label, base order), ...): mesh harmonics 1..mesh_orders of every mesh (``"2x mesh"``,
    with the mesh's name when the train has several) and shaft orders 1..shaft_orders of every
    gear (``"1x pinion"``), without repeats (the first name is kept). With ``system`` the
    mesh harmonics go up to the highest one its excitation contains, if that is more."""
    from ..model.assembly import mesh_base_orders
    from ..model.kinematics import common_period_revs, speed_ratios
    ratios = speed_ratios(tx)
    N = common_period_revs(ratios)
    base = mesh_base_orders(tx)
    if system is not None:
        for term in system.meshes:
            o = base[term.name]["mesh"]
            for fs in (term.ste, term.a0):
                if fs.orders.size:
                    mesh_orders = max(mesh_orders, int(fs.orders.max()) // o)
    out, seen = [], set()
    for m in tx.meshes:
        o = base[m.name]["mesh"]
        for n in range(1, mesh_orders + 1):
            if n * o not in seen:
                seen.add(n * o)
                out.append((f"{n}x mesh" + (f" {m.name}" if len(tx.meshes) > 1 else ""),
                            int(n * o)))
    for g in tx.gears:
        s = int(round(abs(float(ratios[g.name])) * N))
        for n in range(1, shaft_orders + 1):
            if n * s not in seen:
                seen.add(n * s)
                out.append((f"{n}x {g.name}", int(n * s)))
    return tuple(out)


def output_map(prep: Prepared, speeds_hz: np.ndarray, H: np.ndarray, outputs, period_revs: int,
               tracked=(), *, tolerance=None, statistics=None, known=None):
    """r.m.s., tracked orders, means and contact-loss flags of outputs at many speeds.

    Parameters
    ----------
    prep : Prepared
        :func:`gearbox.solve.periodic.prepare` of the system solved (LTI: the averaged one).
    speeds_hz : ndarray (n_s,)
    H : ndarray of int
        One-sided harmonic set shared by these speeds.
    outputs : sequence of Output
    period_revs : int
    tracked : sequence of int
        Base orders whose r.m.s. is returned.
    known : dict, optional
        {DOF row: (n_s, 2 |H| - 1) two-sided coefficients} already solved for these speeds and
        this set by :func:`gearbox.solve.harmonic_balance.response_coefficients` for that row
        alone (the same operations as here), used instead of solving a DOF output again.

    Returns
    -------
    dict with ``rms`` (n_s, n_out), ``orders`` (n_s, n_out, n_tracked) r.m.s. per order,
    ``mean`` (n_s, n_out), ``unloading`` (n_s, n_out) largest unloading of each mesh force
    (:func:`gearbox.solve.outputs.unloading`; NaN for other outputs) [output units].
    """
    hs = two_sided(H)
    F_hs = force_matrix(prep, hs)
    w0 = 2.0 * np.pi * speeds_hz / period_revs
    rigid = rigid_coordinates(prep, hs, w0, F_hs)
    R = term_rows(outputs)
    X = np.zeros((w0.size, R.shape[0], hs.size), dtype=complex)
    dof_rms = {}
    r, batched = 0, []
    for i, o in enumerate(outputs):
        if o.kind == "dof":
            # a DOF alone, by the very operations of harmonic_balance.response_rms, so a map of
            # DOFs is bit for bit the one it gives (replays of older logs compare bits)
            j = int(np.flatnonzero(o.terms[0].row)[0])
            if known is not None and j in known:
                q = known[j]
            else:
                q = solve_reduced(prep, hs, w0, prep.elastic[j:j + 1], F_hs, tolerance,
                                  statistics)[:, 0]
                q = q + np.einsum("r,srk->sk", prep.rigid[j], rigid)
            X[:, r] = q
            dof_rms[i] = np.sqrt(np.sum(np.abs(q[:, hs != 0]) ** 2, axis=1))
        else:
            batched.extend(range(r, r + len(o.terms)))
        r += len(o.terms)
    if batched:
        Rb = R[batched]
        Xb = solve_reduced(prep, hs, w0, Rb @ prep.elastic, F_hs, tolerance, statistics)
        X[:, batched] = Xb + np.einsum("or,srk->sok", Rb @ prep.rigid, rigid)
    orders, Y = convolve_outputs(outputs, hs, X, w0, period_revs)
    if not np.all(np.isfinite(Y)):
        raise SolverError("non-finite response in the speed map (undamped resonance)")
    dyn = orders != 0
    rms = np.sqrt(np.sum(np.abs(Y[:, :, dyn]) ** 2, axis=2))
    for i, v in dof_rms.items():
        rms[:, i] = v
    tracked = np.asarray(list(tracked), dtype=np.int64)
    pos = np.searchsorted(orders, tracked)
    have = (pos < orders.size) & (orders[np.minimum(pos, orders.size - 1)] == tracked)
    tracks = np.zeros((speeds_hz.size, len(outputs), tracked.size))
    tracks[:, :, have] = np.sqrt(2.0) * np.abs(Y[:, :, pos[have]])
    one = orders >= 0
    mean = np.real(Y[:, :, orders == 0][:, :, 0])
    unload = np.full((speeds_hz.size, len(outputs)), np.nan)
    for i, o in enumerate(outputs):
        if o.kind == "mesh_force":
            unload[:, i] = unloading(Y[:, i][:, one], orders[one], o.static_load)
    return {"rms": rms, "orders": tracks, "mean": mean, "unloading": unload}
