"""Validation of transmission descriptions: a plain dict (parsed TOML) to a Transmission.

Every problem is collected, each with its field path, the rule it breaks and the value, before
one :class:`~gearbox.core.errors.SpecError` is raised (FMPy's validate_fmu style): per-field rules
first, then cross-element rules (references, fit of meshing gears, layout loops, connectivity).
"""
from __future__ import annotations

import math
from typing import Any

from ..core.errors import Problem, SolverError, SpecError
from ..core.fields import FieldReader, is_finite_number
from ..excitation.schema import excitation_from_dict
from ..excitation.types import MeshExcitation
from .description import (MAX_NAME_LENGTH, MAX_TEETH, SHAFT_TERMS, Bearing, Gear, GearSeat, Mesh,
                          Shaft, SupportDamping, Transmission)
from .kinematics import CENTRE_DISTANCE_RTOL, layout

# Bounds of the physical quantities (docs/description.md, "Limits"): wide enough for any real
# transmission, narrow enough that the matrices stay finite and well conditioned in float64.
_MAX_LENGTH = 1000.0            # m: shaft lengths, diameters, face widths, contact lengths
_MIN_LENGTH = 1e-6              # m: smallest diameter, module, face width, contact length
_MIN_SPACING = 1e-6             # m: distinct positions on one shaft (a shorter beam element is
                                #    a numerical accident, not a design)
_MODULUS = (1e6, 1e21)          # Pa: Young's and shear moduli (1e21: the rigid limit)
_DENSITY = (1.0, 1e5)           # kg/m^3
_MASS = (1e-9, 1e9)             # kg
_INERTIA = (1e-15, 1e12)        # kg m^2
_STIFFNESS = 1e20               # N/m, N/m^2: largest mesh and bearing stiffness ("rigid")
_SCALE = (1e-6, 1e6)            # stiffness_scale factors
_BEARING_DAMPING = 1e9          # N s/m: largest bearing damper (zeta ~ 1e3 for a 1 kg gear on
                                #    1e8 N/m: beyond it a damper is a rigid link, not a damper)
_RAYLEIGH_RATIO = 1.0           # largest support damping ratio at a stated frequency

_GEAR_KEYS = ("name", "teeth", "face_width", "helix_angle_deg", "pressure_angle_deg", "module",
              "base_diameter", "blank_diameter", "blank_thickness", "bore_diameter", "density",
              "mass", "diametral_inertia", "polar_inertia")
_SHAFT_KEYS = ("name", "length", "outer_diameter", "inner_diameter", "area", "second_moment",
               "youngs_modulus", "shear_modulus", "gears", "bearings", "model", "torsion",
               "stiffness_scale", "density", "element_length", "shear_factor")
_MESH_KEYS = ("name", "gears", "angle_deg", "stiffness_per_length", "stiffness", "contact_length",
              "offset", "flank", "damping", "excitation", "centre_distance")


def _read_gear(r: FieldReader, d, path) -> Gear | None:
    d = r.table(d, path, _GEAR_KEYS) or {}
    name = r.string(d, "name", path, max_length=MAX_NAME_LENGTH)
    teeth = r.integer(d, "teeth", path, minimum=5, maximum=MAX_TEETH)
    width = r.number(d, "face_width", path, lo=_MIN_LENGTH, hi=_MAX_LENGTH, unit="m")
    helix = r.number(d, "helix_angle_deg", path, default=0.0, lo=-60.0, hi=60.0)
    alpha = r.number(d, "pressure_angle_deg", path, default=20.0, lo=0.0, hi=45.0)
    module = r.number(d, "module", path, default=None, lo=_MIN_LENGTH, hi=_MAX_LENGTH / 1000,
                      unit="m")
    base = r.number(d, "base_diameter", path, default=None, lo=_MIN_LENGTH, hi=_MAX_LENGTH,
                    unit="m")
    if (module is None) == (base is None) and "module" not in d and "base_diameter" not in d:
        r.bad(path, "needs exactly one of module or base_diameter", None)
    elif "module" in d and "base_diameter" in d:
        r.bad(path, "needs exactly one of module or base_diameter, got both",
              (d["module"], d["base_diameter"]))
    kw = {}
    for key, (lo, hi), unit in (("blank_diameter", (_MIN_LENGTH, _MAX_LENGTH), "m"),
                                ("blank_thickness", (_MIN_LENGTH, _MAX_LENGTH), "m"),
                                ("mass", _MASS, "kg"), ("diametral_inertia", _INERTIA, "kg m^2"),
                                ("polar_inertia", _INERTIA, "kg m^2")):
        kw[key] = r.number(d, key, path, default=None, lo=lo, hi=hi, unit=unit)
    bore = r.number(d, "bore_diameter", path, default=0.0, non_negative=True, hi=_MAX_LENGTH,
                    unit="m")
    density = r.number(d, "density", path, default=7850.0, lo=_DENSITY[0], hi=_DENSITY[1],
                       unit="kg/m^3")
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


def _read_shaft(r: FieldReader, d, path) -> Shaft | None:
    d = r.table(d, path, _SHAFT_KEYS) or {}
    name = r.string(d, "name", path, max_length=MAX_NAME_LENGTH)
    length = r.number(d, "length", path, lo=_MIN_LENGTH, hi=_MAX_LENGTH, unit="m")
    od = r.number(d, "outer_diameter", path, default=None, lo=_MIN_LENGTH, hi=_MAX_LENGTH / 10,
                  unit="m")
    idia = r.number(d, "inner_diameter", path, default=0.0, non_negative=True, unit="m")
    area = r.number(d, "area", path, default=None, lo=_MIN_LENGTH ** 2, hi=_MAX_LENGTH,
                    unit="m^2")
    second = r.number(d, "second_moment", path, default=None, lo=_MIN_LENGTH ** 4,
                      hi=_MAX_LENGTH, unit="m^4")
    if od is None and (area is None or second is None) and "outer_diameter" not in d:
        r.bad(path, "needs outer_diameter, or both area and second_moment", None)
    if od is not None and idia is not None and idia >= od:
        r.bad(f"{path}.inner_diameter", f"must be smaller than outer_diameter {od}", idia)
    E = r.number(d, "youngs_modulus", path, default=2.07e11, lo=_MODULUS[0], hi=_MODULUS[1],
                 unit="Pa")
    G = r.number(d, "shear_modulus", path, default=7.96e10, lo=_MODULUS[0], hi=_MODULUS[1],
                 unit="Pa")
    model = r.string(d, "model", path, default="fe", choices=("fe", "paper", "timoshenko"))
    fe_kw = {"density": r.number(d, "density", path, default=7850.0, lo=_DENSITY[0],
                                 hi=_DENSITY[1], unit="kg/m^3"),
             "element_length": r.number(d, "element_length", path, default=None,
                                        lo=_MIN_LENGTH, hi=_MAX_LENGTH, unit="m"),
             "shear_factor": r.number(d, "shear_factor", path, default=None, positive=True,
                                      lo=0.0, hi=1.0)}
    torsion = r.boolean(d, "torsion", path, default=False)
    torsion = bool(torsion)
    scale = d.get("stiffness_scale", {})
    scale = r.table(scale, f"{path}.stiffness_scale", SHAFT_TERMS) or {}
    clean_scale = {}
    for key in scale:
        if key in SHAFT_TERMS:
            v = r.number(scale, key, f"{path}.stiffness_scale", lo=_SCALE[0], hi=_SCALE[1])
            if v is not None:
                clean_scale[key] = v
    seats = []
    seat_items = r.array(d, "gears", path)
    bearing_items = r.array(d, "bearings", path)
    for k, sd in enumerate(seat_items):
        sp = f"{path}.gears[{k}]"
        sd = r.table(sd, sp, ("gear", "position")) or {}
        gname = r.string(sd, "gear", sp)
        pos = r.number(sd, "position", sp, non_negative=True, unit="m")
        if length is not None and pos is not None and pos > length:
            r.bad(f"{sp}.position", f"gear outside its shaft: must be <= length {length} m", pos)
            pos = None
        if gname is not None and pos is not None:
            seats.append(GearSeat(gname, pos))
    if isinstance(d.get("gears"), list) and not seat_items or "gears" not in d:
        r.bad(f"{path}.gears", "a shaft must carry at least one gear", d.get("gears"))
    bearings = []
    for k, bd in enumerate(bearing_items):
        bp = f"{path}.bearings[{k}]"
        bd = r.table(bd, bp, ("position", "stiffness", "damping")) or {}
        pos = r.number(bd, "position", bp, non_negative=True, unit="m")
        if length is not None and pos is not None and pos > length:
            r.bad(f"{bp}.position", f"bearing outside its shaft: must be <= length {length} m", pos)
            pos = None
        st = bd.get("stiffness", [1e11, 1e11, 0.0])
        ok = isinstance(st, list) and len(st) == 3 and all(
            is_finite_number(x) and 0 <= x <= _STIFFNESS for x in st)
        if not ok:
            r.bad(f"{bp}.stiffness", f"must be 3 finite numbers in [0, {_STIFFNESS:g}] [N/m] "
                  "(X, Y, axial)", st)
        elif st[0] <= 0 or st[1] <= 0:
            r.bad(f"{bp}.stiffness", "radial stiffnesses (X, Y) must be > 0", st)
            ok = False
        damp = bd.get("damping", [0.0, 0.0, 0.0])
        if not (isinstance(damp, list) and len(damp) == 3 and all(
                is_finite_number(x) and 0 <= x <= _BEARING_DAMPING for x in damp)):
            r.bad(f"{bp}.damping", f"must be 3 finite numbers in [0, {_BEARING_DAMPING:g}] "
                  "[N s/m] (X, Y, axial)", damp)
            ok = False
        elif ok and any(c > 0 and k == 0 for c, k in zip(damp, st)):
            # the solvers keep the rigid-body modes undamped; a damper without a spring would
            # hold the shaft only by its velocity (it drifts under a static load)
            r.bad(f"{bp}.damping", "a damper needs the bearing's stiffness in its direction "
                  "(> 0); a shaft held by a damper alone drifts", damp)
            ok = False
        if pos is not None and ok:
            bearings.append(Bearing(pos, tuple(float(x) for x in st),
                                    tuple(float(x) for x in damp)))
    spots = sorted({s.position for s in seats} | {b.position for b in bearings})
    close = [(a, b) for a, b in zip(spots, spots[1:]) if b - a < _MIN_SPACING]
    if close:
        r.bad(f"{path}.gears", f"gear seats and bearings must coincide or lie at least "
              f"{_MIN_SPACING:g} m apart", list(close[0]))
    n_bearings = len(bearing_items)
    if n_bearings < 2 and model in ("fe", "timoshenko") and n_bearings == len(bearings):
        r.bad(f"{path}.bearings", "needs at least two bearings (a shaft on one bearing is a "
              "mechanism)", n_bearings)
    if model == "paper":
        if len(seat_items) != 1 or n_bearings != 2:
            r.bad(f"{path}.model", "'paper' (eq. 19) needs exactly one gear between two bearings",
                  f"{len(seat_items)} gear(s), {n_bearings} bearing(s)")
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


def _read_mesh(r: FieldReader, d, path, base_dir=None) -> Mesh | None:
    d = r.table(d, path, _MESH_KEYS) or {}
    name = r.string(d, "name", path, default=None, max_length=MAX_NAME_LENGTH)
    gears = d.get("gears")
    if not (isinstance(gears, list) and len(gears) == 2 and all(isinstance(g, str) for g in gears)):
        r.bad(f"{path}.gears", "must be a list of two gear names", gears)
        gears = None
    elif gears[0] == gears[1]:
        r.bad(f"{path}.gears", "a gear cannot mesh with itself", gears)
        gears = None
    angle = r.number(d, "angle_deg", path, default=0.0, lo=-360.0, hi=360.0)
    gamma = r.number(d, "contact_length", path, lo=_MIN_LENGTH, hi=_MAX_LENGTH, unit="m")
    if ("stiffness_per_length" in d) == ("stiffness" in d):
        r.bad(path, "needs exactly one of stiffness_per_length [N/m^2] or stiffness [N/m]",
              {k: d.get(k) for k in ("stiffness_per_length", "stiffness")})
        K = None
    elif "stiffness" in d:
        k = r.number(d, "stiffness", path, lo=1e-3, hi=_STIFFNESS, unit="N/m")
        K = k / gamma if k is not None and gamma is not None else None
    else:
        K = r.number(d, "stiffness_per_length", path, lo=1e-3, hi=_STIFFNESS, unit="N/m^2")
    h = r.number(d, "offset", path, default=0.0, lo=-_MAX_LENGTH, hi=_MAX_LENGTH, unit="m")
    flank = d.get("flank", 1)
    if isinstance(flank, bool) or flank not in (1, -1):
        r.bad(f"{path}.flank", "must be +1 or -1", flank)
        flank = None
    cd = r.number(d, "damping", path, default=1e-5, non_negative=True, hi=1.0, unit="s")
    centre = r.number(d, "centre_distance", path, default=None, lo=_MIN_LENGTH, hi=_MAX_LENGTH,
                      unit="m")
    if "excitation" in d:
        exc = excitation_from_dict(d["excitation"], f"{path}.excitation", base_dir=base_dir,
                                   reader=r)[0]
    else:
        exc = MeshExcitation.constant(f"{path}.excitation")
    if None in (gears, angle, gamma, K, h, flank, cd, exc):
        return None
    return Mesh(name=name or f"{gears[0]}-{gears[1]}", gears=tuple(gears), angle_deg=angle,
                stiffness_per_length=K, contact_length=gamma, offset=h, flank=flank, damping=cd,
                excitation=exc, centre_distance=centre)


def _read_support_damping(r: FieldReader, d) -> SupportDamping | None:
    """``[support_damping]``: either ``alpha`` [1/s] and ``beta`` [s], or the damping ratios
    ``ratios`` at two frequencies ``frequencies_hz`` [Hz] (docs/description.md)."""
    path = "support_damping"
    d = r.table(d, path, ("alpha", "beta", "ratios", "frequencies_hz"))
    if not d:
        return None
    direct = "alpha" in d or "beta" in d
    by_ratio = "ratios" in d or "frequencies_hz" in d
    if direct and by_ratio:
        r.bad(path, "give alpha and beta, or ratios and frequencies_hz, not both", sorted(d))
        return None
    if direct:
        alpha = r.number(d, "alpha", path, default=0.0, non_negative=True, hi=1e6, unit="1/s")
        beta = r.number(d, "beta", path, default=0.0, non_negative=True, hi=1.0, unit="s")
        return None if None in (alpha, beta) else SupportDamping(alpha, beta)
    ratios, freqs = d.get("ratios"), d.get("frequencies_hz")
    ok = True
    if not (isinstance(ratios, list) and len(ratios) == 2 and all(
            is_finite_number(x) and 0 <= x <= _RAYLEIGH_RATIO for x in ratios)):
        r.bad(f"{path}.ratios", f"must be 2 damping ratios in [0, {_RAYLEIGH_RATIO:g}]", ratios)
        ok = False
    if not (isinstance(freqs, list) and len(freqs) == 2 and all(
            is_finite_number(x) and 0 < x <= 1e6 for x in freqs)):
        r.bad(f"{path}.frequencies_hz", "must be 2 frequencies in (0, 1e6] [Hz]", freqs)
        ok = False
    elif not freqs[0] < freqs[1]:
        r.bad(f"{path}.frequencies_hz", "must be two increasing frequencies [Hz]", freqs)
        ok = False
    if not ok:
        return None
    sd = SupportDamping.from_ratios([float(x) for x in ratios], [float(x) for x in freqs])
    if sd.alpha < 0 or sd.beta < 0:
        # zeta(f) = alpha / (2 w) + beta w / 2 cannot fall faster than 1/f nor rise faster than f
        r.bad(f"{path}.ratios", "give a negative Rayleigh coefficient (alpha = "
              f"{sd.alpha:.4g} 1/s, beta = {sd.beta:.4g} s: negative damping outside the two "
              "frequencies); the ratio at the higher frequency must lie between "
              "zeta_1 f_1 / f_2 and zeta_1 f_2 / f_1", ratios)
        return None
    return sd


def transmission_from_dict(data: dict[str, Any], source: str = "",
                           base_dir: str | None = None) -> Transmission:
    """Build and validate a :class:`Transmission` from a plain dict (e.g. parsed TOML).

    Each mesh's ``excitation`` table is parsed here into a typed
    :class:`~gearbox.excitation.types.MeshExcitation` (CSV tables are read from ``base_dir``, the
    description's folder, or the working directory when None), and checked against the mesh
    kinematics, so a description that validates builds without further file access.

    Raises
    ------
    SpecError
        Listing every problem found, each with its field path, rule and value.
    """
    problems: list = []
    r = FieldReader(problems)
    data = r.table(data, source or "transmission",
                   ("name", "description", "reference_gear", "gears", "shafts", "meshes",
                    "units", "support_damping")) or {}
    gears = [g for k, gd in enumerate(r.array(data, "gears", "")) if
             (g := _read_gear(r, gd, f"gears[{k}]")) is not None]
    shafts = [s for k, sd in enumerate(r.array(data, "shafts", "")) if
              (s := _read_shaft(r, sd, f"shafts[{k}]")) is not None]
    meshes = [m for k, md in enumerate(r.array(data, "meshes", "")) if
              (m := _read_mesh(r, md, f"meshes[{k}]", base_dir)) is not None]
    if not data.get("gears"):
        r.bad("gears", "at least one gear is required", data.get("gears"))
    _check_names(r, "gears", [g.name for g in gears])
    _check_names(r, "shafts", [s.name for s in shafts])
    _check_names(r, "meshes", [m.name for m in meshes])
    name = r.string(data, "name", "", default="transmission", max_length=MAX_NAME_LENGTH)
    ref = r.string(data, "reference_gear", "", default="", max_length=MAX_NAME_LENGTH)
    if not isinstance(data.get("description", ""), str):
        r.bad("description", "must be a string", data.get("description"))
    support = _read_support_damping(r, data.get("support_damping", {}))
    tx = Transmission(name=name or "transmission", gears=tuple(gears), shafts=tuple(shafts),
                      meshes=tuple(meshes), reference_gear=ref if isinstance(ref, str) else "",
                      description=str(data.get("description", "")),
                      support_damping=support or SupportDamping())
    if not problems:
        problems.extend(check_transmission(tx))
    if not problems:
        problems.extend(check_shafts(tx))
    if not problems:
        problems.extend(check_excitations(tx))
    if problems:
        raise SpecError(problems)
    return tx


# Largest base order (harmonic of the common period) of a mesh function: its Fourier series and
# samples are dense up to it, so this bounds the memory of one mesh to some tens of MB.
MAX_BASE_ORDER = 1 << 20


def _highest_base_order(exc, kin) -> int:
    if exc.model == "constant":
        return 0
    if exc.model == "fourier":
        return max((abs(kin.base_order(t.mesh_order, t.shaft_order_i, t.shaft_order_j))
                    for _, f in exc.fourier for t in f.terms), default=0)
    if exc.model == "table":
        return exc.table.max_mesh_order * kin.mesh_order
    if exc.model == "geometric":
        geo = exc.geometric
        shafts = [m for m, _, _ in geo.gear_i.indexing] + [m for m, _, _ in geo.gear_j.indexing]
        return max(geo.max_mesh_order * kin.mesh_order,
                   max(shafts, default=1) * max(kin.shaft_order_i, kin.shaft_order_j))
    return 0


def check_excitations(tx: Transmission) -> list:
    """Excitation rules that need the mesh kinematics (size, table span, relief length,
    Gamma > 0)."""
    from ..excitation.functions import mesh_functions, validate_excitation
    from .settings import mesh_kinematics  # local: settings builds on the validated train

    out = []
    for k, m in enumerate(tx.meshes):
        kin = mesh_kinematics(tx, m)
        top = _highest_base_order(m.excitation, kin)
        if top > MAX_BASE_ORDER:
            out.append(Problem(f"meshes[{k}].excitation", f"needs harmonics up to {top} of the "
                               f"common period ({kin.period_revs} reference revolutions, mesh "
                               f"order 1 = harmonic {kin.mesh_order}); at most {MAX_BASE_ORDER} "
                               "(lower max_mesh_order or the orders, or choose tooth numbers "
                               "with a shorter common period)", top))
            continue
        found = validate_excitation(m.excitation, kin)
        out.extend(found)
        if not found:
            _warn_mean_disagrees(k, m, mesh_functions(m.excitation, kin))
    return out


MEAN_TOLERANCE = 0.01    # relative: contact_length against the excitation's mean contact length


def _warn_mean_disagrees(k: int, m: Mesh, functions) -> None:
    """One mean system: every command uses the time average of the excitation's own contact
    length; a description whose ``contact_length`` says otherwise gets a warning."""
    import warnings

    mean = float(functions.contact_length.mean)
    if abs(mean - m.contact_length) > MEAN_TOLERANCE * m.contact_length:
        warnings.warn(f"meshes[{k}].contact_length: {m.contact_length:.6g} m differs from the "
                      f"mean contact length of its excitation, {mean:.6g} m, by "
                      f"{100 * abs(mean / m.contact_length - 1):.1f} %; every command uses "
                      f"the excitation's mean (docs/description.md, 'One mean system'): set "
                      f"contact_length = {mean:.6g}", UserWarning, stacklevel=4)


def check_shafts(tx: Transmission) -> list:
    """Every shaft's condensed stiffness must be finite and positive semi-definite (a
    stiffness_scale on one term can make it indefinite: that is an error, never a rigid mode)."""
    import numpy as np

    from .assembly import shaft_matrix  # local: the assembly builds on the validated train

    out = []
    if any(s.model == "timoshenko" for s in tx.shafts):
        out.extend(_check_rotor_support(tx))
    for k, s in enumerate(tx.shafts):
        if s.model == "timoshenko":
            continue        # no condensation onto the gears: checked with its nodes above
        path = f"shafts[{k}].stiffness_scale" if s.stiffness_scale else f"shafts[{k}]"
        try:
            with np.errstate(all="ignore"):
                _, K = shaft_matrix(s)
        except (np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError) as err:
            out.append(Problem(f"shafts[{k}]", f"shaft stiffness cannot be condensed ({err})",
                               s.name))
            continue
        if not np.all(np.isfinite(K)):
            out.append(Problem(f"shafts[{k}]", "shaft stiffness is not finite", s.name))
            continue
        lam = np.linalg.eigvalsh(K)
        scale = max(float(np.max(np.abs(lam))), 1e-300)
        if lam[0] < -1e-9 * scale:
            out.append(Problem(path, "makes the shaft stiffness indefinite (a negative "
                               "eigenvalue: no real shaft; a calibration must scale coupled "
                               "terms together)", float(lam[0])))
    return out


def _check_names(r: FieldReader, what: str, names):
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
            # within CENTRE_DISTANCE_RTOL of the standard: standard; otherwise profile-shifted
            # gears whose base circles must stay apart, at an operating pressure angle <= 45 deg
            base = gi.base_radius + gj.base_radius
            standard = gi.pitch_radius + gj.pitch_radius
            a = m.centre_distance
            if abs(a - standard) > CENTRE_DISTANCE_RTOL * standard:
                if a <= base * (1 + 1e-9):
                    out.append(Problem(f"{p}.centre_distance", f"must exceed the sum of the base "
                                       f"radii {base:.9g} m (standard centre distance "
                                       f"{standard:.9g} m)", a))
                elif math.degrees(math.acos(base / a)) > 45.0:
                    out.append(Problem(f"{p}.centre_distance", f"gives an operating pressure "
                                       f"angle of {math.degrees(math.acos(base / a)):.1f} deg "
                                       f"(> 45; standard centre distance {standard:.9g} m)", a))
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


def _check_rotor_support(tx: Transmission) -> list:
    """Shafts with mass keep their FE nodes: their assembled support stiffness must be finite
    and positive semi-definite too."""
    import numpy as np

    from .rotor import build_rotor  # local: the rotor model builds on the validated train

    scaled = [k for k, s in enumerate(tx.shafts) if s.model == "timoshenko" and s.stiffness_scale]
    path = f"shafts[{scaled[0]}].stiffness_scale" if scaled else "shafts"
    try:
        with np.errstate(all="ignore"):
            K = build_rotor(tx).K_support
        if not np.all(np.isfinite(K)):
            return [Problem("shafts", "shaft stiffness is not finite", None)]
        lam = np.linalg.eigvalsh(K)
    except (np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError, SolverError) as err:
        return [Problem("shafts", f"shaft stiffness cannot be assembled ({err})", None)]
    if lam[0] < -1e-9 * max(float(np.max(np.abs(lam))), 1e-300):
        return [Problem(path, "makes the shaft stiffness indefinite (a negative eigenvalue: no "
                        "real shaft; a calibration must scale coupled terms together)",
                        float(lam[0]))]
    return []


def _check_layout(tx: Transmission) -> list:
    """Gear centres from the mesh angles and centre distances must close every loop."""
    try:
        layout(tx)
    except SpecError as err:
        return list(err.problems)
    return []
