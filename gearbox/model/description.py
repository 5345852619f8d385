"""Transmission description: frozen dataclasses and their validation.

A transmission is gears, shafts (each carrying gears, on bearings) and meshes (pairs of gears).
Everything is SI (m, kg, N, Pa, s, rad); angles are given in degrees where the field name says
``_deg``. Users write it by hand in TOML (see :mod:`gearbox.io.description_file`, docs/description.md)
or build it in Python; :func:`gearbox.model.validation.transmission_from_dict` turns a plain dict into
a :class:`Transmission`, collecting *every* problem before raising one SpecError.

This module is data only: no file access, no numerics beyond derived geometry.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..excitation.types import MeshExcitation

SHAFT_TERMS = ("bending", "rocking", "coupling", "axial", "torsion")
# Bounds checked at load time (docs/description.md, "Limits"): beyond them a description is not
# a gear train but a way to make the numerics overflow or the work grow without end.
MAX_TEETH = 1000
MAX_NAME_LENGTH = 200


# ---------------------------------------------------------------------------------------------
# elements
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Gear:
    """A rigid external spur or helical gear (6 DOF, eq. 13).

    Attributes
    ----------
    name : str
    teeth : int
        Number of teeth Z.
    face_width : float
        Face width b. [m]
    helix_angle_deg : float
        Reference helix angle beta; positive right hand, negative left hand, 0 spur. [deg]
    pressure_angle_deg : float
        Normal pressure angle alpha_n. 0 makes the moment arm equal to the pitch radius, the
        reading that reproduces the paper's tables (docs/model.md §7). [deg]
    module : float or None
        Normal module m_n; pitch diameter m_n Z / cos(beta). [m]
    base_diameter : float or None
        Base (moment-arm) diameter, instead of ``module``. [m]
    blank_diameter, blank_thickness, bore_diameter : float or None
        Disc blank for the inertia of eq. (16); defaults: pitch diameter, face width, 0. [m]
    density : float
        Blank density. [kg/m^3]
    mass, diametral_inertia, polar_inertia : float or None
        Explicit m [kg], J_d [kg m^2] and J_p [kg m^2]; override the blank where given.
    """

    name: str
    teeth: int
    face_width: float
    helix_angle_deg: float = 0.0
    pressure_angle_deg: float = 20.0
    module: float | None = None
    base_diameter: float | None = None
    blank_diameter: float | None = None
    blank_thickness: float | None = None
    bore_diameter: float = 0.0
    density: float = 7850.0
    mass: float | None = None
    diametral_inertia: float | None = None
    polar_inertia: float | None = None

    # derived geometry ----------------------------------------------------------------------
    @property
    def helix_angle(self) -> float:
        """Reference helix angle beta. [rad]"""
        return math.radians(self.helix_angle_deg)

    @property
    def transverse_pressure_angle(self) -> float:
        """alpha_t = atan(tan alpha_n / cos beta). [rad]"""
        return math.atan(math.tan(math.radians(self.pressure_angle_deg)) / math.cos(self.helix_angle))

    @property
    def base_helix_angle(self) -> float:
        """beta_b = atan(tan beta cos alpha_t), signed like beta. [rad]"""
        return math.atan(math.tan(self.helix_angle) * math.cos(self.transverse_pressure_angle))

    @property
    def pitch_radius(self) -> float:
        """Operating pitch radius (standard centre distance, no profile shift). [m]"""
        if self.module is not None:
            return self.module * self.teeth / (2.0 * math.cos(self.helix_angle))
        return self.base_radius / math.cos(self.transverse_pressure_angle)

    @property
    def base_radius(self) -> float:
        """Moment arm of the mesh force about the gear axis. [m]"""
        if self.base_diameter is not None:
            return 0.5 * self.base_diameter
        return self.pitch_radius * math.cos(self.transverse_pressure_angle)

    @property
    def transverse_module(self) -> float:
        """Pitch diameter over teeth. [m]"""
        return 2.0 * self.pitch_radius / self.teeth

    def inertia(self) -> tuple[float, float, float]:
        """(m, J_d, J_p) of eq. (16): disc blank unless given explicitly. [kg, kg m^2, kg m^2]"""
        R = 0.5 * (self.blank_diameter if self.blank_diameter is not None else 2 * self.pitch_radius)
        Ri = 0.5 * self.bore_diameter
        t = self.blank_thickness if self.blank_thickness is not None else self.face_width
        m = self.density * math.pi * (R * R - Ri * Ri) * t
        J_d = m * (3.0 * (R * R + Ri * Ri) + t * t) / 12.0
        J_p = 0.5 * m * (R * R + Ri * Ri)
        return (self.mass if self.mass is not None else m,
                self.diametral_inertia if self.diametral_inertia is not None else J_d,
                self.polar_inertia if self.polar_inertia is not None else J_p)


@dataclass(frozen=True)
class Bearing:
    """A bearing on a shaft: three translational springs along global X, Y, Z (eq. 17), each with
    a viscous damper in parallel.

    Attributes
    ----------
    position : float
        Axial position along the shaft from its start. [m]
    stiffness : tuple of 3 float
        (K_b1, K_b2, K_b3) along X, Y and the shaft axis Z; 0 = free in that direction. [N/m]
    damping : tuple of 3 float
        (c_b1, c_b2, c_b3) along X, Y, Z: the bearing's force is K_b u + c_b u' with u the
        shaft's displacement at the bearing (docs/model.md, "Damping"). [N s/m]
    """

    position: float
    stiffness: tuple = (1e11, 1e11, 0.0)
    damping: tuple = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class GearSeat:
    """Where a gear sits on its shaft: axial position from the shaft start. [m]"""

    gear: str
    position: float


@dataclass(frozen=True)
class Shaft:
    """A massless Euler-Bernoulli shaft carrying gears, on bearings (eqs. 17-20, 26-27).

    Attributes
    ----------
    name : str
    length : float
        Shaft length; bearings and gears sit at positions in [0, length]. [m]
    outer_diameter, inner_diameter : float
        Tube section; ``area`` and ``second_moment`` may be given instead. [m]
    area, second_moment : float or None
        Section area [m^2] and second moment of area [m^4] (override the diameters).
    youngs_modulus, shear_modulus : float
        E and G. [Pa]
    gears : tuple of GearSeat
    bearings : tuple of Bearing
    model : {"fe", "paper", "timoshenko"}
        "timoshenko": Timoshenko beam elements with distributed mass, rotary and polar inertia,
        the shaft nodes kept (:mod:`gearbox.model.rotor`; modes and Campbell diagram only).
        "fe": massless Euler-beam finite elements with the bearing springs assembled, condensed onto the
        gear nodes (exact for a massless Euler beam; needed for several gears, eq. 26-27).
        "paper": the closed form of eq. (19) in series with eq. (17) through eq. (20); one gear
        between two bearings only; axial stiffness A E / (a + b) as printed.
    torsion : bool
        Couple the gears of this shaft in torsion through G J (False: each gear is torsionally
        independent of the shaft, as the paper's examples assume).
    stiffness_scale : dict
        Calibration factors per term of the condensed shaft matrix: bending (X,X; Y,Y),
        rocking (theta_x, theta_y), coupling (X-theta_y, Y-theta_x), axial (Z), torsion. A scale
        other than 1 is a calibration against measurement or FEM and is reported as such.
    density : float
        Shaft material density ("timoshenko" only). [kg/m^3]
    element_length : float or None
        Largest finite-element length ("timoshenko"); default length / 20. [m]
    shear_factor : float or None
        Shear correction factor kappa ("timoshenko"); default Cowper's for the tube section. [-]
    """

    name: str
    length: float
    gears: tuple
    bearings: tuple
    outer_diameter: float | None = None
    inner_diameter: float = 0.0
    area: float | None = None
    second_moment: float | None = None
    youngs_modulus: float = 2.07e11
    shear_modulus: float = 7.96e10
    model: str = "fe"
    torsion: bool = False
    stiffness_scale: dict = field(default_factory=dict)
    density: float = 7850.0
    element_length: float | None = None
    shear_factor: float | None = None

    @property
    def section_area(self) -> float:
        """A. [m^2]"""
        if self.area is not None:
            return self.area
        return math.pi / 4.0 * (self.outer_diameter ** 2 - self.inner_diameter ** 2)

    @property
    def section_second_moment(self) -> float:
        """I about a diameter. [m^4]"""
        if self.second_moment is not None:
            return self.second_moment
        return math.pi / 64.0 * (self.outer_diameter ** 4 - self.inner_diameter ** 4)

    @property
    def polar_second_moment(self) -> float:
        """J = 2 I for a round section. [m^4]"""
        return 2.0 * self.section_second_moment

    def scale(self, term: str) -> float:
        return float(self.stiffness_scale.get(term, 1.0))


@dataclass(frozen=True)
class Mesh:
    """A mesh between two external gears (eqs. 2-15, 21).

    Attributes
    ----------
    name : str
    gears : tuple of 2 str
        (i, j). The centre line runs from gear i to gear j.
    angle_deg : float
        Direction of the centre line from i to j, from global X about Z. [deg]
    stiffness_per_length : float
        K, mesh stiffness per unit contact length. [N/m^2]
    contact_length : float
        Mean contact length Gamma (LTI value). [m]
    offset : float
        Mean offset h of the contact line centre across the face. [m]
    flank : int
        +1 or -1: picks the line of action l = cos(a) t + flank sin(a) e (sense of torque).
    damping : float
        c_d, C_m = c_d K_m (eq. 21). [s]
    excitation : MeshExcitation
        Position-varying contact length, offset and STE, parsed and validated when the
        description is loaded (:mod:`gearbox.excitation.schema`, docs/excitation.md).
    centre_distance : float or None
        Centre distance as built [m]; when given it must equal the sum of the operating pitch
        radii (the layout uses that sum).
    """

    name: str
    gears: tuple
    angle_deg: float
    stiffness_per_length: float
    contact_length: float
    offset: float = 0.0
    flank: int = 1
    damping: float = 1e-5
    excitation: MeshExcitation = field(default_factory=MeshExcitation.constant)
    centre_distance: float | None = None

    def __post_init__(self):
        if not isinstance(self.excitation, MeshExcitation):
            raise TypeError("Mesh.excitation must be a MeshExcitation (parse a dict with "
                            "gearbox.excitation.schema.excitation_from_dict)")

    @property
    def mean_stiffness(self) -> float:
        """k = K Gamma along the line of action. [N/m]"""
        return self.stiffness_per_length * self.contact_length


@dataclass(frozen=True)
class SupportDamping:
    """Rayleigh damping of the support structure: C = alpha M_e + beta K_support.

    M_e is the mass matrix with the rigid-body modes projected out (a free train's rotation is
    not damped) and K_support the shaft and bearing stiffness (eqs. 17-20, 26-27). A mode of
    frequency omega whose strain energy lies in the shafts and bearings gets the damping ratio
    zeta = alpha / (2 omega) + beta omega / 2; a mode that also strains the meshes gets the
    alpha term and the beta term weighted by the support's share of its strain energy.

    Attributes
    ----------
    alpha : float
        Mass-proportional coefficient. [1/s]
    beta : float
        Stiffness-proportional coefficient. [s]
    """

    alpha: float = 0.0
    beta: float = 0.0

    @classmethod
    def from_ratios(cls, ratios, frequencies_hz) -> "SupportDamping":
        """alpha and beta that give damping ratios zeta_1, zeta_2 at f_1, f_2 [Hz]:
        alpha = 2 w1 w2 (z1 w2 - z2 w1) / (w2^2 - w1^2), beta = 2 (z2 w2 - z1 w1) / (w2^2 - w1^2)."""
        (z1, z2), (f1, f2) = ratios, frequencies_hz
        w1, w2 = 2 * math.pi * f1, 2 * math.pi * f2
        d = w2 * w2 - w1 * w1
        return cls(alpha=2 * w1 * w2 * (z1 * w2 - z2 * w1) / d, beta=2 * (z2 * w2 - z1 * w1) / d)

    def ratio(self, frequency_hz):
        """zeta at a frequency for strain energy all in the support [-]."""
        w = 2 * math.pi * frequency_hz
        return self.alpha / (2 * w) + self.beta * w / 2

    @property
    def active(self) -> bool:
        return self.alpha > 0 or self.beta > 0


@dataclass(frozen=True)
class Transmission:
    """A whole fixed-centre external gear train.

    ``reference_gear`` is the gear whose angle theta drives every mesh function and whose speed is
    the input speed (default: the first gear). ``support_damping``: Rayleigh damping of the
    shafts and bearings, in addition to the bearings' dampers and the meshes' c_d.
    """

    name: str
    gears: tuple
    shafts: tuple
    meshes: tuple
    reference_gear: str = ""
    description: str = ""
    support_damping: SupportDamping = field(default_factory=SupportDamping)

    def gear(self, name: str) -> Gear:
        for g in self.gears:
            if g.name == name:
                return g
        raise KeyError(name)

    @property
    def reference(self) -> str:
        return self.reference_gear or self.gears[0].name

    @property
    def gear_names(self) -> tuple:
        return tuple(g.name for g in self.gears)

    def shaft_of(self, gear: str) -> Shaft:
        for s in self.shafts:
            if any(seat.gear == gear for seat in s.gears):
                return s
        raise KeyError(gear)
