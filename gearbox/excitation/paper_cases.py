"""The excitation cases I-IV of the paper's Table 5 (configuration 1, 27/34 spur pair).

The paper took contact length and STE from a contact program (LDP) and shows them only as plots
(Figs. 8-9, no amplitudes), so these cases are a representative, documented stand-in with the
same spectral structure (docs/model.md §6); only resonance locations and the qualitative LTI/LTV
claims can be compared with the paper, not amplitudes.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.errors import Problem, SpecError
from ..core.fourier import FourierSeries
from .functions import gear_shaft_terms, modulated, modulation_series
from .patterns import contact_length_cycle_coefficients, cycle_series
from .types import GearErrors, MeshExcitation, MeshFunctions, MeshKinematics

CASES = ("I", "II", "III", "IV")
# which functions carry shaft orders and sidebands: (stiffness, STE)
_PERIODIC = {"I": (False, False), "II": (False, True), "III": (True, False), "IV": (True, True)}


def paper_case(case: str, kin: MeshKinematics, mesh_harmonics: int = 3,
               shaft_harmonics: int = 4, stiffness_variation: float = 0.2,
               ste_peak_to_peak: float = 5e-6, indexing_error: float = 10e-6,
               modulation_depth: float = 0.1, contact_length_shaft_variation: float = 0.05,
               phase_j: float = math.pi / 3) -> MeshExcitation:
    """Representative excitation of Table 5's case I, II, III or IV.

    Mesh part (all cases): the involute one/two-pair contact-length pattern of
    ``kin.contact_ratio`` (for config. 1, 35.3 mm / 19.84 mm = 1.779), truncated to
    ``mesh_harmonics`` mesh orders and scaled about ``kin.nominal_contact_length`` to a
    peak-to-peak of ``stiffness_variation`` times the mean (default 20 %); the STE has the
    same shape with opposite sign (loaded STE is largest where the stiffness is lowest) and
    ``ste_peak_to_peak`` (default 5 um, i.e. about 2 um at mesh order 1), mean 0.

    Shaft part: a cumulative pitch (indexing) error on each gear with harmonics
    a_m = indexing_error / m, m = 1..shaft_harmonics (default 10 um at shaft order 1), phase 0
    on gear i and ``phase_j`` on gear j. Where a function is "periodic with shaft orders":
    the STE gains the pitch terms a_m cos(pressure angle) cos(m theta_g + phi) (shaft orders)
    and its mesh part is amplitude-modulated with depth ``modulation_depth`` per gear
    (sidebands n f_m +- m f_s, eq. 38); the contact length gains the same modulation and
    shaft-order terms of ``contact_length_shaft_variation`` times the mean per gear (the
    contact-length spectrum of Fig. 8 shows f_s from an indexing error).

    - I: Gamma and e only at the mesh frequency f_m (mesh order 1 alone: "only the mesh harmonic
      term such as cos(2 pi f_m t)", §6.2.1), so the LTI excitation kbar e has no 2 f_m, 3 f_m
      and no superharmonic peak, while the LTV product a0 e creates them.
    - II: e periodic (mesh harmonics up to n_m, shaft orders, sidebands); Gamma only at f_m.
    - III: e only at f_m; Gamma periodic (mesh harmonics, shaft orders, sidebands).
    - IV: both periodic.
    The f_m component is the same in every case (the first harmonic of the n_m-truncated
    pattern), so the cases differ only by what they add to it.

    Parameters
    ----------
    case : {"I", "II", "III", "IV"}
    kin : MeshKinematics
        The mesh (the paper's is 27/34, spur; any mesh is accepted).
    mesh_harmonics : int
        n_m >= 1.
    shaft_harmonics : int
        n_s >= 1.

    Returns
    -------
    MeshExcitation
        ``model="series"``, period ``kin.period_revs``.
    """
    problems = []
    if case not in CASES:
        problems.append(Problem("case", "must be one of " + ", ".join(CASES), case))
    for name, v in (("mesh_harmonics", mesh_harmonics), ("shaft_harmonics", shaft_harmonics)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            problems.append(Problem(name, "must be an integer >= 1", v))
    for name, v, ok in (("stiffness_variation", stiffness_variation, lambda x: 0 <= x < 1),
                        ("ste_peak_to_peak", ste_peak_to_peak, lambda x: x >= 0),
                        ("indexing_error", indexing_error, lambda x: x >= 0),
                        ("modulation_depth", modulation_depth, lambda x: 0 <= x < 0.5),
                        ("contact_length_shaft_variation", contact_length_shaft_variation,
                         lambda x: 0 <= x < 0.25)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and ok(v)):
            problems.append(Problem(name, "out of range", v))
    if problems:
        raise SpecError(problems)

    N, mean = kin.period_revs, kin.nominal_contact_length
    c = contact_length_cycle_coefficients(kin, mesh_harmonics)
    c[0] = 0.0
    # peak-to-peak of the truncated pattern, sampled finely over one mesh cycle
    tau = np.arange(2048) / 2048
    n = np.arange(c.size)
    shape = 2.0 * np.real(np.exp(2j * np.pi * np.outer(tau, n)) @ c)
    pp = float(shape.max() - shape.min())
    gamma_fluct = cycle_series(c / pp, kin.mesh_order, N)  # unit peak-to-peak
    gamma_mesh = gamma_fluct.scaled(stiffness_variation * mean) + mean
    ste_mesh = gamma_fluct.scaled(-ste_peak_to_peak)

    harmonics = range(1, shaft_harmonics + 1)
    err = {g: GearErrors(indexing=tuple((m, indexing_error / m, ph) for m in harmonics),
                         modulation_depth=modulation_depth)
           for g, ph in (("i", 0.0), ("j", phase_j))}
    unit = {g: GearErrors(indexing=e.indexing, modulation_depth=1.0) for g, e in err.items()}
    modulation = modulation_series(err["i"], "i", kin) + modulation_series(err["j"], "j", kin)
    stiffness_periodic, ste_periodic = _PERIODIC[case]

    if not stiffness_periodic:
        gamma_mesh = gamma_mesh.restricted([0, kin.mesh_order])
    if not ste_periodic:
        ste_mesh = ste_mesh.restricted([0, kin.mesh_order])
    gamma = gamma_mesh
    if stiffness_periodic and indexing_error > 0:
        shaft = (modulation_series(unit["i"], "i", kin) + modulation_series(unit["j"], "j", kin))
        gamma = modulated(gamma_mesh, modulation) + shaft.scaled(
            contact_length_shaft_variation * mean)
    ste = ste_mesh
    if ste_periodic:
        ste = (modulated(ste_mesh, modulation) + gear_shaft_terms(err["i"], "i", kin)
               + gear_shaft_terms(err["j"], "j", kin))
    functions = MeshFunctions(gamma.pruned(), FourierSeries.constant(kin.nominal_offset, N),
                              ste.pruned())
    return MeshExcitation.from_series(functions, path=f"paper_case[{case}]")
