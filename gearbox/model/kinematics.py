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
                links.append((b, pos[a] + sign * (radius[a] + radius[b]) * e, f"meshes[{k}]"))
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
    gi, gj = tx.gear(mesh.gears[0]), tx.gear(mesh.gears[1])
    a = math.radians(mesh.angle_deg)
    e = np.array([math.cos(a), math.sin(a), 0.0])
    t = np.cross(Z_AXIS, e)
    phi = gi.transverse_pressure_angle
    l = math.cos(phi) * t + mesh.flank * math.sin(phi) * e
    # beta_b > 0 is a right-hand gear i: its tooth trace at the pitch point runs along
    # sin(beta) t + cos(beta) z, the contact line along sin(beta_b) l + cos(beta_b) z in the plane
    # of action, and the contact normal is perpendicular to it (docs/description.md, "Hand").
    psi = gi.base_helix_angle
    p = math.cos(psi) * l - math.sin(psi) * Z_AXIS
    q = math.sin(psi) * l + math.cos(psi) * Z_AXIS
    return MeshGeometry(e=e, t=t, l=l, p=p, q=q, r_i=gi.pitch_radius, r_j=gj.pitch_radius,
                        pressure_angle=phi, base_helix_angle=psi)
