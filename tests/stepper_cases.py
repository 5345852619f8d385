"""Hand-built LTV systems for the stepper tests and benchmark.

- ``one_dof``: a mass on a mesh spring (W = [[1], [0]]) with optional support spring, so that
  closed forms apply (free vibration, receptance, Mathieu-type pumping).
- ``gear_pair``: two 6-DOF gears like the paper's configuration 1 (27/34 teeth, masses 0.137 and
  0.218 kg, shafts 9.88e6 N/m, axial 3.25e8 N/m, mesh k = 9.04e5 N/m along Y, centres on X;
  docs/model.md §7), with time-varying a0, a1, a2 and STE at mesh and shaft orders.
"""
from __future__ import annotations

import numpy as np

from gearbox.core.fourier import FourierSeries
from gearbox.model.system import LTVSystem, MeshTerm

N_PAIR = 34                                  # common period of 27/34 [pinion revs]
MESH_ORDER = 27 * N_PAIR                     # base order of the mesh frequency


def one_dof(mass=1.0, k_mesh=1e6, k_support=0.0, damping=0.0, a0_terms=(), ste_terms=(),
            period_revs=1):
    """1-DOF system: m q'' + c_d a0 q' + (k_s + a0(theta)) q = a0 e(theta) + torque."""
    a0 = FourierSeries.from_cosines(list(a0_terms), period_revs, mean=k_mesh)
    e = FourierSeries.from_cosines(list(ste_terms), period_revs)
    mesh = MeshTerm("mesh", np.array([[1.0], [0.0]]), a0, FourierSeries.zero(period_revs),
                    FourierSeries.zero(period_revs), e, damping)
    return LTVSystem(("g.theta_z",), np.array([[mass]]), np.array([[k_support]]), (mesh,),
                     period_revs, np.ones(1), ("g",), "g")


def gear_pair(damping=1e-5, variation=1.0, ste_amplitude=1e-6, rocking_scale=0.0644):
    """12-DOF spur pair; ``variation`` scales the time-varying part of a0, a1, a2 (0 = LTI)."""
    E, rho, d, L, t = 2.07e11, 7850.0, 0.02, 0.1992, 0.01984
    radii = (0.0335 / 2, 0.0422 / 2)
    I = np.pi * d ** 4 / 64
    a = b = L / 2
    k_bend = 3 * E * I * (a + b) * ((a - b) ** 2 + a * b) / (a ** 3 * b ** 3)
    k_rock = 3 * E * I * (a + b) / (a * b) * rocking_scale
    k_axial = np.pi * d ** 2 / 4 * E / (a + b)
    masses, blocks = [], []
    for R in radii:
        m = rho * np.pi * R ** 2 * t
        Jd, Jp = m * (3 * R ** 2 + t ** 2) / 12, m * R ** 2 / 2
        masses += [m, m, m, Jd, Jd, Jp]
        blocks.append(np.diag([k_bend, k_bend, k_axial, k_rock, k_rock, 0.0]))
    M = np.diag(masses)
    Ks = np.zeros((12, 12))
    Ks[:6, :6], Ks[6:, 6:] = blocks
    r1, r2 = radii
    # line of action +Y, contact line along Z (docs/model.md §2 with e = X, phi = 0, spur)
    w0 = np.zeros(12)
    w0[[1, 5, 7, 11]] = [1.0, r1, -1.0, r2]
    w1 = np.zeros(12)
    w1[[3, 9]] = [-1.0, 1.0]
    K, G = 2.56e7, 0.0353
    mo, s1, s2 = MESH_ORDER, N_PAIR, 27            # mesh, pinion shaft, gear shaft base orders
    v = variation
    Gamma = FourierSeries.from_cosines([(mo, 0.25 * G * v, 0.3), (2 * mo, 0.06 * G * v, -1.0),
                                        (3 * mo, 0.02 * G * v, 2.0), (mo + s1, 0.02 * G * v, 0.5),
                                        (mo - s1, 0.015 * G * v, 1.1)], N_PAIR, mean=G)
    offset = FourierSeries.from_cosines([(mo, 0.002 * v, -0.4), (s2, 0.0005 * v, 0.2)], N_PAIR)
    a0 = Gamma.scaled(K)
    a1 = (Gamma * offset).scaled(K)
    a2 = (Gamma * offset * offset + Gamma * Gamma * Gamma * (1 / 12)).scaled(K)
    ste = FourierSeries.from_cosines([(mo, ste_amplitude, 0.0), (2 * mo, 0.3 * ste_amplitude, 1.0),
                                      (3 * mo, 0.1 * ste_amplitude, -0.5),
                                      (s1, 0.5 * ste_amplitude, 0.7),
                                      (s2, 0.3 * ste_amplitude, -0.2)], N_PAIR)
    mesh = MeshTerm("mesh", np.vstack([w0, w1]), a0, a1, a2, ste, damping)
    names = tuple(f"{g}.{lab}" for g in ("pinion", "gear")
                  for lab in ("x", "y", "z", "theta_x", "theta_y", "theta_z"))
    return LTVSystem(names, M, Ks, (mesh,), N_PAIR, np.array([1.0, -27 / 34]),
                     ("pinion", "gear"), "pinion")
