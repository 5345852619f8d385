"""Validation of transmission descriptions: a plain dict (parsed TOML) to a Transmission.

Every problem is collected, each with its field path, the rule it breaks and the value, before
one :class:`~gearbox.core.errors.SpecError` is raised (FMPy's validate_fmu style): per-field rules
first, then cross-element rules (references, fit of meshing gears, layout loops, connectivity).
"""
from __future__ import annotations

import math
from typing import Any

from ..core.errors import Problem, SpecError
from .description import SHAFT_TERMS, Bearing, Gear, GearSeat, Mesh, Shaft, Transmission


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

    _MISSING = object()

    def _present(self, d, key, p, default):
        """The value of ``key``, or its default, or _MISSING after reporting it required."""
        if key in d:
            return d[key]
        if default is ...:
            self.bad(p, "is required", None)
            return self._MISSING
        return default

    def number(self, d, key, path, *, default=..., positive=False, non_negative=False,
               optional=False, lo=None, hi=None):
        p = f"{path}.{key}"
        if key not in d:
            if optional:
                return None
            v = self._present(d, key, p, default)
            return None if v is self._MISSING else v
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
            v = self._present(d, key, p, default)
            return None if v is self._MISSING else v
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
            v = self._present(d, key, p, default)
            return None if v is self._MISSING else v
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
            self.bad(f"{path}.{key}" if path else key, "must be an array of tables", v)
            return []
        return v


_GEAR_KEYS = ("name", "teeth", "face_width", "helix_angle_deg", "pressure_angle_deg", "module",
              "base_diameter", "blank_diameter", "blank_thickness", "bore_diameter", "density",
              "mass", "diametral_inertia", "polar_inertia")
_SHAFT_KEYS = ("name", "length", "outer_diameter", "inner_diameter", "area", "second_moment",
               "youngs_modulus", "shear_modulus", "gears", "bearings", "model", "torsion",
               "stiffness_scale", "density", "element_length", "shear_factor")
_MESH_KEYS = ("name", "gears", "angle_deg", "stiffness_per_length", "stiffness", "contact_length",
              "offset", "flank", "damping", "excitation", "centre_distance")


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
    model = r.string(d, "model", path, default="fe", choices=("fe", "paper", "timoshenko"))
    fe_kw = {"density": r.number(d, "density", path, default=7850.0, positive=True),
             "element_length": r.number(d, "element_length", path, optional=True, positive=True),
             "shear_factor": r.number(d, "shear_factor", path, optional=True, positive=True,
                                      lo=0.0, hi=1.0)}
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
    if n_bearings < 2 and model in ("fe", "timoshenko") and n_bearings == len(bearings):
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
                 stiffness_scale=clean_scale, **fe_kw)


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
    centre = r.number(d, "centre_distance", path, optional=True, positive=True)
    exc = d.get("excitation", {})
    if not isinstance(exc, dict):
        r.bad(f"{path}.excitation", "must be a table", exc)
        exc = {}
    if None in (gears, angle, gamma, K, h, flank, cd):
        return None
    return Mesh(name=name or f"{gears[0]}-{gears[1]}", gears=tuple(gears), angle_deg=angle,
                stiffness_per_length=K, contact_length=gamma, offset=h, flank=flank, damping=cd,
                excitation=exc, centre_distance=centre)


def transmission_from_dict(data: dict[str, Any], source: str = "") -> Transmission:
    """Build and validate a :class:`Transmission` from a plain dict (e.g. parsed TOML).

    Raises
    ------
    SpecError
        Listing every problem found, each with its field path, rule and value.
    """
    problems: list = []
    r = _Reader(problems)
    data = r.table(data, source or "transmission",
                   ("name", "description", "reference_gear", "gears", "shafts", "meshes", "units"))
    gears = [g for k, gd in enumerate(r.array(data, "gears", "")) if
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
        if m.centre_distance is not None:
            fit = gi.pitch_radius + gj.pitch_radius
            if abs(m.centre_distance - fit) > 1e-6 * fit:
                out.append(Problem(f"{p}.centre_distance", f"gears do not fit: the sum of their "
                                   f"operating pitch radii is {fit:.9g} m", m.centre_distance))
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
