"""Kinematics of a fixed-centre train: layout, speed ratios, common period, mesh geometry.

- Layout: gear centres in the global X-Y plane follow from each mesh's centre-line angle and
  centre distance (sum of operating pitch radii); gears on one shaft share a centre.
- Speed ratios are exact fractions: gear j of an external mesh turns at -Z_i/Z_j times gear i;
  gears on one shaft turn together. The common period (docs/model.md §5) is the smallest number of
  reference revolutions after which every gear has made a whole number of revolutions.
- Mesh geometry (docs/model.md §2): centre-line unit vector e, t = z x e, line of action l, the
  direction p of the normal contact force and q of the contact line.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from ..core.errors import Problem, SpecError
from .description import Mesh, Transmission

Z_AXIS = np.array([0.0, 0.0, 1.0])
# A centre distance within this relative tolerance of the sum of the standard pitch radii is the
# standard one; any other is an operating centre distance of profile-shifted gears.
CENTRE_DISTANCE_RTOL = 1e-6


def operating_geometry(tx: Transmission, mesh: Mesh) -> tuple[float, float, float]:
    """(r_wi, r_wj, alpha_wt): operating pitch radii [m] and transverse operating pressure angle
    [rad] of a mesh (docs/description.md, ``centre_distance``).

    Without ``centre_distance``, or with one within CENTRE_DISTANCE_RTOL of the standard
    r_i + r_j, the standard pitch radii and pressure angle. Otherwise the gears are profile
    shifted: the line of action stays tangent to both base circles, so
    cos(alpha_wt) = (r_bi + r_bj) / a' and r_w = r_b / cos(alpha_wt) (r_wi + r_wj = a').
    """
    gi, gj = tx.gear(mesh.gears[0]), tx.gear(mesh.gears[1])
    standard = gi.pitch_radius + gj.pitch_radius
    a = mesh.centre_distance
    if a is None or abs(a - standard) <= CENTRE_DISTANCE_RTOL * standard:
        return gi.pitch_radius, gj.pitch_radius, gi.transverse_pressure_angle
    c = (gi.base_radius + gj.base_radius) / a
    return gi.base_radius / c, gj.base_radius / c, math.acos(min(c, 1.0))


def speed_ratios(tx: Transmission) -> dict[str, Fraction]:
    """Revolutions of each gear per revolution of the reference gear, signed (eq. 29's fixed
    ratios). A train whose meshes give a gear two different speeds raises SpecError."""
    ratio = {tx.reference: Fraction(1)}
    shaft_of = {seat.gear: s.name for s in tx.shafts for seat in s.gears}
    on_shaft = {s.name: [seat.gear for seat in s.gears] for s in tx.shafts}
    teeth = {g.name: g.teeth for g in tx.gears}
    stack = [tx.reference]
    problems = []
    while stack:
        a = stack.pop()
        links = [(b, ratio[a]) for b in on_shaft.get(shaft_of.get(a), []) if b != a]
        for m in tx.meshes:
            if a in m.gears:
                b = m.gears[1] if m.gears[0] == a else m.gears[0]
                links.append((b, -ratio[a] * Fraction(teeth[a], teeth[b])))
        for b, rb in links:
            if b not in ratio:
                ratio[b] = rb
                stack.append(b)
            elif ratio[b] != rb:
                problems.append(Problem(f"gears.{b}", "kinematically locked train: two paths give "
                                        "different speeds", (str(ratio[b]), str(rb))))
    if problems:
        raise SpecError(problems)
    return ratio


def common_period_revs(ratios: dict[str, Fraction]) -> int:
    """Smallest N with N * ratio integer for every gear (34 for a 27/34 pair)."""
    n = 1
    for r in ratios.values():
        n = n * r.denominator // math.gcd(n, r.denominator)
    return n


def layout(tx: Transmission) -> dict[str, np.ndarray]:
    """Gear centres (x, y) [m], the reference gear at the origin.

    Raises SpecError when a loop of meshes does not close (centre distance or angles inconsistent).
    """
    shaft_of = {seat.gear: s.name for s in tx.shafts for seat in s.gears}
    on_shaft = {s.name: [seat.gear for seat in s.gears] for s in tx.shafts}
    radius = {g.name: g.pitch_radius for g in tx.gears}
    distance = {m.name: sum(operating_geometry(tx, m)[:2]) for m in tx.meshes
                if all(g in radius for g in m.gears)}
    pos = {tx.reference: np.zeros(2)}
    stack = [tx.reference]
    problems = []
    tol = 1e-6 * max(radius.values(), default=1.0)
    while stack:
        a = stack.pop()
        links = [(b, pos[a], "shaft " + str(shaft_of.get(a)))
                 for b in on_shaft.get(shaft_of.get(a), []) if b != a]
        for k, m in enumerate(tx.meshes):
            if a in m.gears and all(g in radius for g in m.gears):
                sign = 1.0 if m.gears[0] == a else -1.0
                b = m.gears[1] if sign > 0 else m.gears[0]
                e = np.array([math.cos(math.radians(m.angle_deg)), math.sin(math.radians(m.angle_deg))])
                links.append((b, pos[a] + sign * distance[m.name] * e, f"meshes[{k}]"))
        for b, pb, via in links:
            if b not in pos:
                pos[b] = pb
                stack.append(b)
            elif np.linalg.norm(pos[b] - pb) > tol:
                problems.append(Problem(f"{via}.angle_deg", f"loop does not close: gear {b!r} "
                                        f"placed {np.linalg.norm(pos[b] - pb):.3g} m apart by two "
                                        "paths (centre distances or angles inconsistent)",
                                        [round(float(v), 9) for v in pb]))
    if problems:
        raise SpecError(problems)
    return pos


@dataclass(frozen=True)
class MeshGeometry:
    """Unit vectors and radii of one mesh (docs/model.md §2).

    e : centre line from gear i to gear j; t = z x e; l : transverse line of action;
    p : direction of the contact normal, p = cos(beta_b) l - sin(beta_b) z;
    q : direction of the contact line across the face, q = sin(beta_b) l + cos(beta_b) z. r_i, r_j : pitch radii [m] (the contact
    points u_i = r_i e + s q, u_j = -r_j e + s q); transverse pressure angle [rad];
    base helix angle [rad] (signed as gear i's helix).
    """

    e: np.ndarray
    t: np.ndarray
    l: np.ndarray
    p: np.ndarray
    q: np.ndarray
    r_i: float
    r_j: float
    pressure_angle: float
    base_helix_angle: float


def mesh_geometry(tx: Transmission, mesh: Mesh) -> MeshGeometry:
    gi = tx.gear(mesh.gears[0])
    a = math.radians(mesh.angle_deg)
    e = np.array([math.cos(a), math.sin(a), 0.0])
    t = np.cross(Z_AXIS, e)
    r_i, r_j, phi = operating_geometry(tx, mesh)
    l = math.cos(phi) * t + mesh.flank * math.sin(phi) * e
    # beta_b > 0 is a right-hand gear i: its tooth trace at the pitch point runs along
    # sin(beta) t + cos(beta) z, the contact line along sin(beta_b) l + cos(beta_b) z in the plane
    # of action, and the contact normal is perpendicular to it (docs/description.md, "Hand").
    psi = gi.base_helix_angle
    p = math.cos(psi) * l - math.sin(psi) * Z_AXIS
    q = math.sin(psi) * l + math.cos(psi) * Z_AXIS
    return MeshGeometry(e=e, t=t, l=l, p=p, q=q, r_i=r_i, r_j=r_j,
                        pressure_angle=phi, base_helix_angle=psi)


def loaded_flanks(tx: Transmission, torque: float = 1.0) -> dict[str, int | None]:
    """The loaded flank (``flank`` = +1 or -1) of every mesh for a driving torque on the
    reference gear (docs/description.md, "Hand, flank and axial thrust").

    A mesh's loaded flank is +1 when its driving gear drives it with a counterclockwise (+z)
    torque. The torque enters at the reference gear; at every external mesh its sense reverses
    (the driven gear receives the mesh's torque, which has the sense of the reaction on the
    driver), and gears on one shaft pass on the sense they received. A mesh reached from both
    sides by a loop of meshes keeps the sense of the first path (None when torque is 0).

    Parameters
    ----------
    torque : float
        Torque on the reference gear about +z [N m]; only its sign matters.
    """
    if torque == 0:
        return {m.name: None for m in tx.meshes}
    on_shaft = {s.name: [seat.gear for seat in s.gears] for s in tx.shafts}
    shaft_of = {seat.gear: s.name for s in tx.shafts for seat in s.gears}
    sense = {tx.reference: 1 if torque > 0 else -1}
    flank: dict[str, int | None] = {}
    queue = [tx.reference]
    while queue:
        a = queue.pop(0)
        for b in on_shaft.get(shaft_of.get(a), []):
            if b not in sense:
                sense[b] = sense[a]
                queue.append(b)
        for m in tx.meshes:
            if a in m.gears and m.name not in flank:
                b = m.gears[1] if m.gears[0] == a else m.gears[0]
                flank[m.name] = sense[a]
                if b not in sense:
                    sense[b] = -sense[a]
                    queue.append(b)
    return {m.name: flank.get(m.name) for m in tx.meshes}
