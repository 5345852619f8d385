"""Transmission description: frozen dataclasses and their validation.

A transmission is gears, shafts (each carrying gears, on bearings) and meshes (pairs of gears).
Everything is SI (m, kg, N, Pa, s, rad); angles are given in degrees where the field name says
``_deg``. Users write it by hand in TOML (see :mod:`gearbox.description_io`, docs/description.md)
or build it in Python; :func:`transmission_from_dict` turns a plain dict into a
:class:`Transmission`, collecting *every* problem (path, rule, value) before raising one
:class:`~gearbox.errors.SpecError`.

This module is data and rules only: no file access, no numerics beyond derived geometry.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from .errors import Problem, SpecError

SHAFT_TERMS = ("bending", "rocking", "coupling", "axial", "torsion")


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
        reading that reproduces the paper's tables (MODEL.md §7). [deg]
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
    """A bearing on a shaft: three translational stiffnesses along global X, Y, Z (eq. 17).

    Attributes
    ----------
    position : float
        Axial position along the shaft from its start. [m]
    stiffness : tuple of 3 float
        (K_b1, K_b2, K_b3) along X, Y and the shaft axis Z; 0 = free in that direction. [N/m]
    """

    position: float
    stiffness: tuple = (1e11, 1e11, 0.0)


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
    model : {"fe", "paper"}
        "fe": Euler-beam finite elements with the bearing springs assembled, condensed onto the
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
    excitation : dict
        Position-varying contact length, offset and STE (see :mod:`gearbox.excitation`).
    """

    name: str
    gears: tuple
    angle_deg: float
    stiffness_per_length: float
    contact_length: float
    offset: float = 0.0
    flank: int = 1
    damping: float = 1e-5
    excitation: dict = field(default_factory=dict)

    @property
    def mean_stiffness(self) -> float:
        """k = K Gamma along the line of action. [N/m]"""
        return self.stiffness_per_length * self.contact_length


@dataclass(frozen=True)
class Transmission:
    """A whole fixed-centre external gear train.

    ``reference_gear`` is the gear whose angle theta drives every mesh function and whose speed is
    the input speed (default: the first gear).
    """

    name: str
    gears: tuple
    shafts: tuple
    meshes: tuple
    reference_gear: str = ""
    description: str = ""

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


# ---------------------------------------------------------------------------------------------
# reading from a plain dict, collecting every problem
# ---------------------------------------------------------------------------------------------
class _Reader:
    """Takes typed fields out of a dict and records a Problem for each bad one."""

    def __init__(self, problems: list):
        self.problems = problems

    def bad(self, path, rule, value):
        self.problems.append(Problem(path, rule, value))

    def table(self, d, path, allowed):
        if not isinstance(d, dict):
            self.bad(path, "must be a table", d)
            return {}
        for key in d:
            if key not in allowed:
                self.bad(f"{path}.{key}", "unknown field (allowed: " + ", ".join(allowed) + ")", d[key])
        return d

    def number(self, d, key, path, *, default=..., positive=False, non_negative=False,
               optional=False, lo=None, hi=None):
        p = f"{path}.{key}"
        if key not in d:
            if optional:
                return None
            if default is ...:
                self.bad(p, "is required", None)
                return None
            return default
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.bad(p, "must be a number", v)
            return None
        v = float(v)
        if not math.isfinite(v):
            self.bad(p, "must be finite", v)
            return None
        if positive and v <= 0:
            self.bad(p, "must be > 0", v)
            return None
        if non_negative and v < 0:
            self.bad(p, "must be >= 0", v)
            return None
        if lo is not None and v < lo or hi is not None and v > hi:
            self.bad(p, f"must lie in [{lo}, {hi}]", v)
            return None
        return v

    def integer(self, d, key, path, *, minimum=None, default=...):
        p = f"{path}.{key}"
        if key not in d:
            if default is ...:
                self.bad(p, "is required", None)
                return None
            return default
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, int):
            self.bad(p, "must be an integer", v)
            return None
        if minimum is not None and v < minimum:
            self.bad(p, f"must be >= {minimum}", v)
            return None
        return v

    def string(self, d, key, path, *, default=..., choices=None):
        p = f"{path}.{key}"
        if key not in d:
            if default is ...:
                self.bad(p, "is required", None)
                return None
            return default
        v = d[key]
        if not isinstance(v, str) or not v:
            self.bad(p, "must be a non-empty string", v)
            return None
        if choices and v not in choices:
            self.bad(p, "must be one of " + ", ".join(choices), v)
            return None
        return v

    def array(self, d, key, path):
        v = d.get(key, [])
        if not isinstance(v, list):
            self.bad(f"{path}.{key}", "must be an array of tables", v)
            return []
        return v


_GEAR_KEYS = ("name", "teeth", "face_width", "helix_angle_deg", "pressure_angle_deg", "module",
              "base_diameter", "blank_diameter", "blank_thickness", "bore_diameter", "density",
              "mass", "diametral_inertia", "polar_inertia")
_SHAFT_KEYS = ("name", "length", "outer_diameter", "inner_diameter", "area", "second_moment",
               "youngs_modulus", "shear_modulus", "gears", "bearings", "model", "torsion",
               "stiffness_scale")
_MESH_KEYS = ("name", "gears", "angle_deg", "stiffness_per_length", "stiffness", "contact_length",
              "offset", "flank", "damping", "excitation")


def _read_gear(r: _Reader, d, path) -> Gear | None:
    d = r.table(d, path, _GEAR_KEYS)
    name = r.string(d, "name", path)
    teeth = r.integer(d, "teeth", path, minimum=5)
    width = r.number(d, "face_width", path, positive=True)
    helix = r.number(d, "helix_angle_deg", path, default=0.0, lo=-60.0, hi=60.0)
    alpha = r.number(d, "pressure_angle_deg", path, default=20.0, lo=0.0, hi=45.0)
    module = r.number(d, "module", path, optional=True, positive=True)
    base = r.number(d, "base_diameter", path, optional=True, positive=True)
    if (module is None) == (base is None) and "module" not in d and "base_diameter" not in d:
        r.bad(path, "needs exactly one of module or base_diameter", None)
    elif "module" in d and "base_diameter" in d:
        r.bad(path, "needs exactly one of module or base_diameter, got both",
              (d["module"], d["base_diameter"]))
    kw = {}
    for key in ("blank_diameter", "blank_thickness", "mass", "diametral_inertia", "polar_inertia"):
        kw[key] = r.number(d, key, path, optional=True, positive=True)
    bore = r.number(d, "bore_diameter", path, default=0.0, non_negative=True)
    density = r.number(d, "density", path, default=7850.0, positive=True)
    if None in (name, teeth, width, helix, alpha, bore, density):
        return None
    g = Gear(name=name, teeth=teeth, face_width=width, helix_angle_deg=helix,
             pressure_angle_deg=alpha, module=module, base_diameter=base, bore_diameter=bore,
             density=density, **kw)
    if module is None and base is None:
        return None
    blank = g.blank_diameter if g.blank_diameter is not None else 2 * g.pitch_radius
    if bore >= blank:
        r.bad(f"{path}.bore_diameter", f"must be smaller than the blank diameter {blank:.6g} m", bore)
        return None
    return g


def _read_shaft(r: _Reader, d, path) -> Shaft | None:
    d = r.table(d, path, _SHAFT_KEYS)
    name = r.string(d, "name", path)
    length = r.number(d, "length", path, positive=True)
    od = r.number(d, "outer_diameter", path, optional=True, positive=True)
    idia = r.number(d, "inner_diameter", path, default=0.0, non_negative=True)
    area = r.number(d, "area", path, optional=True, positive=True)
    second = r.number(d, "second_moment", path, optional=True, positive=True)
    if od is None and (area is None or second is None) and "outer_diameter" not in d:
        r.bad(path, "needs outer_diameter, or both area and second_moment", None)
    if od is not None and idia is not None and idia >= od:
        r.bad(f"{path}.inner_diameter", f"must be smaller than outer_diameter {od}", idia)
    E = r.number(d, "youngs_modulus", path, default=2.07e11, positive=True)
    G = r.number(d, "shear_modulus", path, default=7.96e10, positive=True)
    model = r.string(d, "model", path, default="fe", choices=("fe", "paper"))
    torsion = d.get("torsion", False)
    if not isinstance(torsion, bool):
        r.bad(f"{path}.torsion", "must be true or false", torsion)
        torsion = False
    scale = d.get("stiffness_scale", {})
    scale = r.table(scale, f"{path}.stiffness_scale", SHAFT_TERMS)
    clean_scale = {}
    for key in scale:
        if key in SHAFT_TERMS:
            v = r.number(scale, key, f"{path}.stiffness_scale", positive=True)
            if v is not None:
                clean_scale[key] = v
    seats = []
    for k, sd in enumerate(r.array(d, "gears", path)):
        sp = f"{path}.gears[{k}]"
        sd = r.table(sd, sp, ("gear", "position"))
        gname = r.string(sd, "gear", sp)
        pos = r.number(sd, "position", sp, non_negative=True)
        if length is not None and pos is not None and pos > length:
            r.bad(f"{sp}.position", f"gear outside its shaft: must be <= length {length} m", pos)
            pos = None
        if gname is not None and pos is not None:
            seats.append(GearSeat(gname, pos))
    if not d.get("gears"):
        r.bad(f"{path}.gears", "a shaft must carry at least one gear", d.get("gears"))
    bearings = []
    for k, bd in enumerate(r.array(d, "bearings", path)):
        bp = f"{path}.bearings[{k}]"
        bd = r.table(bd, bp, ("position", "stiffness"))
        pos = r.number(bd, "position", bp, non_negative=True)
        if length is not None and pos is not None and pos > length:
            r.bad(f"{bp}.position", f"bearing outside its shaft: must be <= length {length} m", pos)
            pos = None
        st = bd.get("stiffness", [1e11, 1e11, 0.0])
        ok = isinstance(st, list) and len(st) == 3 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x >= 0
            for x in st)
        if not ok:
            r.bad(f"{bp}.stiffness", "must be 3 finite numbers >= 0 [N/m] (X, Y, axial)", st)
        elif st[0] <= 0 or st[1] <= 0:
            r.bad(f"{bp}.stiffness", "radial stiffnesses (X, Y) must be > 0", st)
            ok = False
        if pos is not None and ok:
            bearings.append(Bearing(pos, tuple(float(x) for x in st)))
    n_bearings = len(r.array(d, "bearings", path))
    if n_bearings < 2 and model == "fe" and n_bearings == len(bearings):
        r.bad(f"{path}.bearings", "needs at least two bearings (a shaft on one bearing is a "
              "mechanism)", n_bearings)
    if model == "paper":
        if len(d.get("gears") or []) != 1 or n_bearings != 2:
            r.bad(f"{path}.model", "'paper' (eq. 19) needs exactly one gear between two bearings",
                  f"{len(d.get('gears') or [])} gear(s), {n_bearings} bearing(s)")
        elif len(seats) == 1 and len(bearings) == 2:
            lo, hi = sorted(b.position for b in bearings)
            if not lo < seats[0].position < hi:
                r.bad(f"{path}.gears[0].position", f"'paper' model needs the gear strictly between "
                      f"the bearings ({lo}, {hi}) m", seats[0].position)
    if None in (name, length, E, G, model):
        return None
    return Shaft(name=name, length=length, gears=tuple(seats), bearings=tuple(bearings),
                 outer_diameter=od, inner_diameter=idia or 0.0, area=area, second_moment=second,
                 youngs_modulus=E, shear_modulus=G, model=model, torsion=torsion,
                 stiffness_scale=clean_scale)


def _read_mesh(r: _Reader, d, path) -> Mesh | None:
    d = r.table(d, path, _MESH_KEYS)
    name = r.string(d, "name", path, default=None) if "name" in d else None
    gears = d.get("gears")
    if not (isinstance(gears, list) and len(gears) == 2 and all(isinstance(g, str) for g in gears)):
        r.bad(f"{path}.gears", "must be a list of two gear names", gears)
        gears = None
    elif gears[0] == gears[1]:
        r.bad(f"{path}.gears", "a gear cannot mesh with itself", gears)
        gears = None
    angle = r.number(d, "angle_deg", path, default=0.0)
    gamma = r.number(d, "contact_length", path, positive=True)
    if ("stiffness_per_length" in d) == ("stiffness" in d):
        r.bad(path, "needs exactly one of stiffness_per_length [N/m^2] or stiffness [N/m]",
              {k: d.get(k) for k in ("stiffness_per_length", "stiffness")})
        K = None
    elif "stiffness" in d:
        k = r.number(d, "stiffness", path, positive=True)
        K = k / gamma if k is not None and gamma is not None else None
    else:
        K = r.number(d, "stiffness_per_length", path, positive=True)
    h = r.number(d, "offset", path, default=0.0)
    flank = d.get("flank", 1)
    if flank not in (1, -1) or isinstance(flank, bool):
        r.bad(f"{path}.flank", "must be +1 or -1", flank)
        flank = None
    cd = r.number(d, "damping", path, default=1e-5, non_negative=True)
    exc = d.get("excitation", {})
    if not isinstance(exc, dict):
        r.bad(f"{path}.excitation", "must be a table", exc)
        exc = {}
    if None in (gears, angle, gamma, K, h, flank, cd):
        return None
    return Mesh(name=name or f"{gears[0]}-{gears[1]}", gears=tuple(gears), angle_deg=angle,
                stiffness_per_length=K, contact_length=gamma, offset=h, flank=flank, damping=cd,
                excitation=exc)


def transmission_from_dict(data: dict[str, Any], source: str = "") -> Transmission:
    """Build and validate a :class:`Transmission` from a plain dict (e.g. parsed TOML).

    Raises
    ------
    SpecError
        Listing every problem found, each with its field path, rule and value.
    """
    problems: list = []
    r = _Reader(problems)
    data = r.table(data, "transmission" if not source else source,
                   ("name", "description", "reference_gear", "gears", "shafts", "meshes", "units"))
    gears = [g for k, gd in enumerate(r.array(data, "gears", "gears"[:0] or "")) if
             (g := _read_gear(r, gd, f"gears[{k}]")) is not None]
    shafts = [s for k, sd in enumerate(r.array(data, "shafts", "")) if
              (s := _read_shaft(r, sd, f"shafts[{k}]")) is not None]
    meshes = [m for k, md in enumerate(r.array(data, "meshes", "")) if
              (m := _read_mesh(r, md, f"meshes[{k}]")) is not None]
    if not data.get("gears"):
        r.bad("gears", "at least one gear is required", data.get("gears"))
    _check_names(r, "gears", [g.name for g in gears])
    _check_names(r, "shafts", [s.name for s in shafts])
    _check_names(r, "meshes", [m.name for m in meshes])
    name = data.get("name", "transmission")
    if not isinstance(name, str):
        r.bad("name", "must be a string", name)
        name = "transmission"
    ref = data.get("reference_gear", "")
    tx = Transmission(name=name, gears=tuple(gears), shafts=tuple(shafts), meshes=tuple(meshes),
                      reference_gear=ref if isinstance(ref, str) else "",
                      description=str(data.get("description", "")))
    if not problems:
        problems.extend(check_transmission(tx))
    if problems:
        raise SpecError(problems)
    return tx


def _check_names(r: _Reader, what: str, names):
    seen = set()
    for k, n in enumerate(names):
        if n in seen:
            r.bad(f"{what}[{k}].name", "duplicate name", n)
        seen.add(n)


def check_transmission(tx: Transmission) -> list:
    """Cross-element rules: references, fit of meshing gears, connectivity. Returns Problems."""
    out = []
    names = {g.name: g for g in tx.gears}
    if tx.reference_gear and tx.reference_gear not in names:
        out.append(Problem("reference_gear", "unknown gear", tx.reference_gear))
    seated: dict[str, str] = {}
    for si, s in enumerate(tx.shafts):
        for k, seat in enumerate(s.gears):
            p = f"shafts[{si}].gears[{k}].gear"
            if seat.gear not in names:
                out.append(Problem(p, "unknown gear", seat.gear))
            elif seat.gear in seated:
                out.append(Problem(p, f"gear already sits on shaft {seated[seat.gear]!r}", seat.gear))
            else:
                seated[seat.gear] = s.name
        if s.model == "fe" and len({b.position for b in s.bearings}) < len(s.bearings):
            out.append(Problem(f"shafts[{si}].bearings", "two bearings at the same position",
                               [b.position for b in s.bearings]))
    for gi, g in enumerate(tx.gears):
        if g.name not in seated:
            out.append(Problem(f"gears[{gi}]", "gear on no shaft", g.name))
    pairs = set()
    for mi, m in enumerate(tx.meshes):
        p = f"meshes[{mi}]"
        if any(g not in names for g in m.gears):
            out.extend(Problem(f"{p}.gears", "unknown gear", g) for g in m.gears if g not in names)
            continue
        key = frozenset(m.gears)
        if key in pairs:
            out.append(Problem(f"{p}.gears", "duplicate mesh between the same gears", list(m.gears)))
        pairs.add(key)
        gi, gj = names[m.gears[0]], names[m.gears[1]]
        if seated.get(gi.name) is not None and seated.get(gi.name) == seated.get(gj.name):
            out.append(Problem(f"{p}.gears", "meshing gears sit on the same shaft", list(m.gears)))
        if abs(gi.helix_angle_deg + gj.helix_angle_deg) > 1e-9:
            out.append(Problem(f"{p}.gears", "external helical gears need equal helix angles of "
                               "opposite hand (beta_i = -beta_j)",
                               (gi.helix_angle_deg, gj.helix_angle_deg)))
        if abs(gi.pressure_angle_deg - gj.pressure_angle_deg) > 1e-9:
            out.append(Problem(f"{p}.gears", "meshing gears need the same pressure angle",
                               (gi.pressure_angle_deg, gj.pressure_angle_deg)))
        if gi.module is not None and gj.module is not None and \
                abs(gi.module - gj.module) > 1e-9 * gi.module:
            out.append(Problem(f"{p}.gears", "meshing gears need the same module",
                               (gi.module, gj.module)))
        elif abs(gi.base_radius / gi.teeth - gj.base_radius / gj.teeth) > \
                1e-3 * gi.base_radius / gi.teeth:
            out.append(Problem(f"{p}.gears", "base pitch differs between the gears (base radius / "
                               "teeth must agree within 0.1 %)",
                               (gi.base_radius / gi.teeth, gj.base_radius / gj.teeth)))
    out.extend(_check_layout(tx))
    # connectivity: gears joined by meshes and shafts must form one train
    if not out and tx.gears:
        adj = {g.name: set() for g in tx.gears}
        for m in tx.meshes:
            adj[m.gears[0]].add(m.gears[1])
            adj[m.gears[1]].add(m.gears[0])
        for s in tx.shafts:
            gs = [seat.gear for seat in s.gears]
            for a in gs:
                adj[a].update(b for b in gs if b != a)
        seen, stack = set(), [tx.gears[0].name]
        while stack:
            n = stack.pop()
            if n not in seen:
                seen.add(n)
                stack.extend(adj[n] - seen)
        missing = [g.name for g in tx.gears if g.name not in seen]
        if missing:
            out.append(Problem("meshes", "disconnected train: gears not connected to "
                               f"{tx.gears[0].name!r} by meshes or shafts", missing))
    return out


def _check_layout(tx: Transmission) -> list:
    """Gear centres from the mesh angles and centre distances must close every loop."""
    from .kinematics import layout  # local: kinematics imports this module

    try:
        layout(tx)
    except SpecError as err:
        return list(err.problems)
    return []
