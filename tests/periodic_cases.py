"""Hand-built LTV systems for the periodic-solver tests (no dependence on the assembly module).

- :func:`gear_pair`: two rigid 6-DOF spur gears on flexible supports joined by one mesh along Y
  (centres on X), docs/model.md §2 rows w0 = [p, r1 e x p, -p, r2 e x p], w1 = [0, z x p, 0, -z x p];
  no support in theta_z, so the counter-rotation of the pair is a rigid mode shared by W.
- :func:`oscillator`: one DOF, y'' + c(t) y' + k(t) y = f(t), as a one-mesh system.
"""
from __future__ import annotations

from math import gcd

import numpy as np

from gearbox.core.fourier import FourierSeries
from gearbox.model.system import LTVSystem, MeshTerm


def gear_pair(teeth=(4, 6), contact_variation=0.15, shaft_variation=0.0, ste=1e-6,
              ste_shaft=0.0, damping=1e-5, offset=0.0, K=2.56e7, contact_length=0.0353):
    """12-DOF pair with time-varying contact length Gamma(theta) and STE e(theta)."""
    Z1, Z2 = teeth
    g = gcd(Z1, Z2)
    N = Z2 // g                          # common period in pinion revolutions
    mesh, s1, s2 = Z1 * Z2 // g, Z2 // g, Z1 // g
    r1, r2 = 0.0335 / 2, 0.0422 / 2
    m1, m2 = 0.137, 0.218
    M = np.diag([m1, m1, m1, m1 * r1 ** 2 / 4, m1 * r1 ** 2 / 4, m1 * r1 ** 2 / 2,
                 m2, m2, m2, m2 * r2 ** 2 / 4, m2 * r2 ** 2 / 4, m2 * r2 ** 2 / 2])
    # support: bending X/Y, axial Z, rocking theta_x/theta_y, nothing in theta_z
    Ks = np.diag([9.88e6, 9.88e6, 3.25e8, 9.0e3, 9.0e3, 0.0,
                  7.5e6, 7.5e6, 3.25e8, 1.2e4, 1.2e4, 0.0])
    Ks[0, 4] = Ks[4, 0] = 1.0e4          # a bending/rocking coupling (eq. 19 K_sBR)
    e, p, z = np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])
    w0 = np.concatenate([p, r1 * np.cross(e, p), -p, r2 * np.cross(e, p)])
    w1 = np.concatenate([np.zeros(3), np.cross(z, p), np.zeros(3), -np.cross(z, p)])
    W = np.array([w0, w1])
    G = FourierSeries.from_cosines([(mesh, contact_variation * contact_length, 0.3),
                                    (2 * mesh, 0.3 * contact_variation * contact_length, -1.0),
                                    (s1, shaft_variation * contact_length, 0.7)],
                                   N, mean=contact_length).pruned()
    h = FourierSeries.constant(offset, N)
    a0 = G * K
    a1 = (G * h) * K
    a2 = (G * h * h + G * G * G * (1.0 / 12.0)) * K
    e_fs = FourierSeries.from_cosines([(mesh, ste, 0.0), (2 * mesh, 0.25 * ste, 0.5),
                                       (s2, ste_shaft, -0.4)], N, mean=0.2 * ste).pruned()
    term = MeshTerm("mesh", W, a0.pruned(), a1.pruned(), a2.pruned(), e_fs, damping)
    names = tuple(f"{gname}.{d}" for gname in ("pinion", "gear")
                  for d in ("x", "y", "z", "theta_x", "theta_y", "theta_z"))
    system = LTVSystem(names, M, Ks, (term,), period_revs=N,
                       speed_ratios=np.array([1.0, -Z1 / Z2]), gear_names=("pinion", "gear"),
                       reference_gear="pinion")
    return system, {"mesh": mesh, "shaft": (s1, s2), "period_revs": N}


def oscillator(mass=1.0, stiffness=1.0e4, modulation=0.2, damping=1e-4, force=1.0,
               force_order=1, stiffness_order=1, period_revs=1):
    """y'' m + c_d k(t) y' + k(t) y = f(t), k = stiffness (1 + modulation cos(order theta/N))."""
    N = period_revs
    k = FourierSeries.from_cosines([(stiffness_order, modulation * stiffness, 0.0)], N,
                                   mean=stiffness).pruned()
    zero = FourierSeries.zero(N)
    # a0 e must equal the force: e = f / k is not a finite series, so the force is external
    term = MeshTerm("spring", np.array([[1.0], [0.0]]), k, zero, zero, zero, damping)
    system = LTVSystem(("y",), np.array([[mass]]), np.zeros((1, 1)), (term,), period_revs=N)
    f = FourierSeries.from_cosines([(force_order, force, 0.2)], N)
    return system, {"y": f}
