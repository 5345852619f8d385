"""From a transmission description and model settings to the equations of motion.

This is the one place where a description's per-mesh ``excitation`` tables become the
FourierSeries of the LTV system (eq. 29), so scripts, the CLI, the FMU and replays all build
the same system from the same inputs:

- ``model = "LTV"``: contact length, offset and STE vary with the reference angle; stiffness
  a0, a1, a2 and the STE force a0 e, a1 e follow (eqs. 11, 15).
- ``model = "LTI"``: the time-averaged mesh stiffness (the means of a0, a1, a2 of the same
  excitation) with the same STE, i.e. excitation kbar e(theta) (paper §6, docs/model.md §6).

``case`` applies one of the paper's Table 5 cases to every mesh instead of the description's
own excitation (see :func:`gearbox.excitation.functions.paper_case`).

A train with a ``"timoshenko"`` shaft (shaft nodes with mass, :mod:`gearbox.model.rotor`) is
reduced by Craig-Bampton onto its gears' 6 DOFs plus the shafts' fixed-interface modes below
``shaft_cutoff_hz`` (:mod:`gearbox.model.reduction`), so every solver gets an LTVSystem with the
gear DOFs first and named as for massless shafts; the shafts' modal coordinates follow.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..core.errors import Problem, SpecError
from ..excitation.functions import mesh_functions, validate_excitation
from ..excitation.paper_cases import paper_case
from ..excitation.types import MeshKinematics
from .assembly import build_system, contact_ratio, mesh_base_orders
from .description import Mesh, Transmission
from .kinematics import operating_geometry
from .reduction import DEFAULT_CUTOFF_HZ, build_reduced_system
from .rotor import has_shaft_nodes

MODELS = ("LTV", "LTI")
CASES = ("I", "II", "III", "IV")


@dataclass(frozen=True)
class ModelSettings:
    """How to turn a description into equations of motion.

    Attributes
    ----------
    model : {"LTV", "LTI"}
    damping : float or None
        c_d [s] for every mesh, overriding the description (None: keep the description's).
    case : {"I", "II", "III", "IV"} or None
        The paper's Table 5 excitation case for every mesh, instead of the description's.
    n_mesh_harmonics, n_shaft_harmonics : int
        Harmonics kept by the paper cases (n_m, n_s of eq. 38).
    stiffness_variation : float
        Peak-to-peak of the paper cases' contact length over a mesh cycle, relative to its mean.
        Default 0.4: a spur pair of contact ratio 1.78 alternates between one and two tooth
        pairs (0.56 for uniform stiffness per unit length; real teeth are stiffer mid-profile,
        so less). The paper's LDP curves (Fig. 8) give no amplitude. With 0.4 and c_d = 1e-5 s
        configuration 1 has its principal parametric instability near 27 f_s = 2 f_n2
        (47.8-49.3 Hz); with 0.2 the damping suppresses it.
    gyroscopic : bool or None
        The gyroscopic term Omega G1 q' of the spinning gears (and shafts) in the equations of
        motion. None (default): on for trains with "timoshenko" shafts (a rotor model, whose
        Campbell diagram has it), off for the massless readings (the paper's model, whose
        published results leave it out).
    shaft_cutoff_hz : float
        Trains with ``"timoshenko"`` shafts: the fixed-interface modes of each shaft below this
        frequency are kept by the Craig-Bampton reduction [Hz]; 0 keeps none (Guyan: the shaft
        mass condensed statically onto the gears), ``inf`` every one (exact, the full FE size).
        Ignored for massless shafts. Default :data:`gearbox.model.reduction.DEFAULT_CUTOFF_HZ`
        (20 kHz; docs/model.md §3 says why).
    """

    model: str = "LTV"
    damping: float | None = None
    case: str | None = None
    n_mesh_harmonics: int = 3
    n_shaft_harmonics: int = 4
    stiffness_variation: float = 0.4
    gyroscopic: bool | None = None
    shaft_cutoff_hz: float = DEFAULT_CUTOFF_HZ

    def problems(self) -> list:
        out = []
        if self.model not in MODELS:
            out.append(Problem("model", "must be LTV or LTI", self.model))
        if self.damping is not None and not (isinstance(self.damping, (int, float))
                                             and math.isfinite(self.damping)
                                             and self.damping >= 0):
            out.append(Problem("damping", "must be a finite number >= 0 [s]", self.damping))
        if self.case is not None and self.case not in CASES:
            out.append(Problem("case", "must be one of I, II, III, IV", self.case))
        for key in ("n_mesh_harmonics", "n_shaft_harmonics"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if "mesh" in key else 0):
                out.append(Problem(key, "must be an integer >= 1" if "mesh" in key
                                   else "must be an integer >= 0", v))
        v = self.stiffness_variation
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v < 1):
            out.append(Problem("stiffness_variation", "must be in [0, 1)", v))
        if self.gyroscopic is not None and not isinstance(self.gyroscopic, bool):
            out.append(Problem("gyroscopic", "must be true, false or unset (auto)",
                               self.gyroscopic))
        v = self.shaft_cutoff_hz
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0:
            out.append(Problem("shaft_cutoff_hz", "must be a number >= 0 [Hz] (inf keeps every "
                               "shaft mode)", v))
        return out

    def gyroscopic_for(self, tx: Transmission) -> bool:
        """Whether the gyroscopic term is in the equations of motion of ``tx``."""
        if self.gyroscopic is not None:
            return self.gyroscopic
        return any(s.model == "timoshenko" for s in tx.shafts)

    def as_dict(self) -> dict:
        return {"model": self.model, "damping": self.damping, "case": self.case,
                "n_mesh_harmonics": self.n_mesh_harmonics,
                "n_shaft_harmonics": self.n_shaft_harmonics,
                "stiffness_variation": self.stiffness_variation, "gyroscopic": self.gyroscopic,
                "shaft_cutoff_hz": self.shaft_cutoff_hz}


def mesh_kinematics(tx: Transmission, mesh: Mesh):
    """The :class:`~gearbox.excitation.functions.MeshKinematics` of one mesh of a train."""

    orders = mesh_base_orders(tx)[mesh.name]
    gi, gj = tx.gear(mesh.gears[0]), tx.gear(mesh.gears[1])
    beta_b = abs(gi.base_helix_angle)
    if gi.transverse_pressure_angle > 0 and gi.module is not None:
        eps = contact_ratio(tx, mesh)
    else:
        # no involute geometry to go by (e.g. the paper's reading, pressure angle 0): the mean
        # contact length of the description fixes the transverse contact ratio
        eps = max(1.0, mesh.contact_length * math.cos(beta_b) / gi.face_width)
    base_pitch = 2 * math.pi * gi.base_radius / gi.teeth
    width = min(gi.face_width, gj.face_width)
    return MeshKinematics(teeth_i=gi.teeth, teeth_j=gj.teeth, shaft_order_i=orders["shaft_i"],
                          shaft_order_j=orders["shaft_j"], period_revs=orders["period_revs"],
                          face_width=width, contact_ratio=eps,
                          nominal_contact_length=mesh.contact_length, nominal_offset=mesh.offset,
                          overlap_ratio=width * math.tan(beta_b) / base_pitch,
                          base_helix_angle=beta_b,
                          pressure_angle=operating_geometry(tx, mesh)[2],
                          name=mesh.name)


def mesh_functions_of(tx: Transmission, settings: ModelSettings, base_dir=None) -> dict:
    """``{mesh name: (Gamma, h, e)}`` FourierSeries for every mesh, per the settings.

    Pure numerics: each mesh holds its typed excitation, read when the description was loaded.
    ``base_dir`` is accepted for callers of earlier versions and not used.
    """
    out, problems = {}, []
    for k, m in enumerate(tx.meshes):
        kin = mesh_kinematics(tx, m)
        if settings.case is not None:
            exc = paper_case(settings.case, kin, mesh_harmonics=settings.n_mesh_harmonics,
                             shaft_harmonics=settings.n_shaft_harmonics,
                             stiffness_variation=settings.stiffness_variation)
        else:
            exc = m.excitation
        probs = validate_excitation(exc, kin)
        if probs:
            problems.extend(probs)
            continue
        try:
            f = mesh_functions(exc, kin)
        except SpecError as err:
            problems.extend(err.problems)
            continue
        series = (f.contact_length, f.offset, f.ste)
        if not all(np.all(np.isfinite(x.coefficients)) for x in series):
            problems.append(Problem(f"meshes[{k}].excitation", "gives non-finite mesh functions "
                                    "(values too large)", m.excitation.model))
            continue
        out[m.name] = series
    if problems:
        raise SpecError(problems)
    return out


def build(tx: Transmission, settings: ModelSettings | None = None, base_dir=None):
    """The LTV (or LTI) system of a train under the given settings (eq. 29).

    Needs no file access: excitation tables are read when the description is loaded
    (:func:`gearbox.model.validation.transmission_from_dict`). ``base_dir`` is accepted for
    callers of earlier versions and not used. With a ``"timoshenko"`` shaft the system is the
    Craig-Bampton reduced one (:class:`gearbox.model.reduction.ReducedSystem`, cut-off
    ``settings.shaft_cutoff_hz``).
    """
    settings = settings or ModelSettings()
    problems = settings.problems()
    if problems:
        raise SpecError(problems)
    if settings.damping is not None:
        tx = replace(tx, meshes=tuple(replace(m, damping=float(settings.damping))
                                      for m in tx.meshes))
    functions = mesh_functions_of(tx, settings)
    if has_shaft_nodes(tx):
        system = build_reduced_system(tx, functions, float(settings.shaft_cutoff_hz),
                                      gyroscopic=settings.gyroscopic_for(tx))
    else:
        system = build_system(tx, functions, gyroscopic=settings.gyroscopic_for(tx))
    if settings.model == "LTI":
        system = system.time_averaged()
    return system
