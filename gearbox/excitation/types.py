"""Mesh excitation: contact length, contact-line offset and static transmission error of a mesh.

For every mesh i-j the LTV model needs three periodic functions of the reference-gear angle
theta (docs/model.md §2, §5; paper eqs. 11, 15, 38):

- contact length Gamma(theta) [m],
- contact-line offset h(theta) [m] across the face,
- static transmission error e(theta) [m] along the line of action p,

each returned as a :class:`~gearbox.core.fourier.FourierSeries` over the train's common period of
``period_revs`` reference revolutions. The assembly forms a0 = K Gamma, a1 = K Gamma h,
a2 = K (Gamma h**2 + Gamma**3/12) by series products (eq. 15), see
:func:`gearbox.model.assembly.stiffness_coefficients` (the one implementation of eq. 15).

Bookkeeping (eq. 38). One revolution of gear i is ``shaft_order_i`` base orders, one of gear j
``shaft_order_j``; mesh order 1 is ``teeth_i * shaft_order_i`` base orders. A component at mesh
order n and shaft orders m (gear i), m' (gear j) sits at base order n M + m S_i + m' S_j
(sidebands n f_m + m f_si + m' f_sj); a negative combined order folds onto the positive one
(cos is even, the phase changes sign).

Sign and load. Positive e is an approach of the two bodies along p (a compression, the
transmission-error lag of the driven gear): elastic deflection and tip relief increase it.
In this linear model the mean transmitted torque acts only through the load-dependent contact
length and STE (and a static deflection): nothing here depends on load unless the user says so.
The user therefore supplies *loaded* values, as a contact-mechanics program (LDP in the paper)
computes them; the geometric model's ``static_deflection`` is the one way to put the load in.
Note that a0 e with e = (elastic deflection) = W/(K Gamma) is the constant mesh force W: loaded
STE and applied mean load are the same excitation, so do not apply both.

Ways to describe one mesh (:class:`MeshExcitation`, ``model``):

- ``"constant"``: Gamma, h at the nominal values of :class:`MeshKinematics`, e = 0 (LTI).
- ``"fourier"``: cosine terms at (mesh order, shaft order i, shaft order j) for each function.
- ``"table"``: a table against the angle of gear i [deg] over one mesh cycle (360/Z_i deg) or a
  whole number of revolutions of gear i, resampled periodically (linear interpolation on a
  uniform grid, then FFT), harmonics kept up to ``max_mesh_order`` mesh orders.
- ``"geometric"``: built-in involute model, :class:`GeometricExcitation`.
- ``"series"``: precomputed :class:`MeshFunctions` (Python only; used by :func:`paper_case`).

The dict (TOML) form is parsed by :func:`gearbox.excitation.schema.excitation_from_dict`; the
functions are built by :func:`gearbox.excitation.functions.mesh_functions`. This module holds
only the types: it imports nothing of the package.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.errors import Problem, SpecError
from ..core.fields import is_finite_number
from ..core.fourier import FourierSeries

FUNCTION_NAMES = ("contact_length", "offset", "ste")
MODELS = ("constant", "fourier", "table", "geometric", "series")
DEFAULT_MAX_MESH_ORDER = 10
MIN_TABLE_POINTS = 4
# Bounds that keep the work of one mesh finite and stated (docs/excitation.md, "Limits"): the
# mesh functions are dense Fourier series up to max_mesh_order mesh orders over the common period.
MAX_MESH_ORDER = 100
MAX_SHAFT_ORDER = 1000
MAX_TABLE_POINTS = 100_000

_finite = is_finite_number


@dataclass(frozen=True)
class MeshKinematics:
    """Kinematic and geometric data of one mesh i-j that the excitation needs.

    Attributes
    ----------
    teeth_i, teeth_j : int
        Tooth numbers Z_i, Z_j.
    shaft_order_i, shaft_order_j : int
        Base orders of one revolution of gear i and of gear j: |speed ratio| * period_revs.
        Z_i * shaft_order_i must equal Z_j * shaft_order_j (one mesh frequency).
    period_revs : int
        Reference revolutions in the common period of the train.
    face_width : float
        Face width b [m].
    contact_ratio : float
        Transverse (involute) contact ratio eps_alpha [-], >= 1.
    nominal_contact_length : float
        Mean contact length of the description, used by the LTI model and the constant model [m].
    nominal_offset : float
        Mean contact-line offset h [m].
    overlap_ratio : float
        Overlap ratio eps_beta = b tan(beta_b) / p_bt [-]; 0 for spur.
    base_helix_angle : float
        Base helix angle beta_b [rad]; 0 for spur.
    pressure_angle : float
        Transverse working pressure angle [rad]; projects runout (sin) and pitch errors (cos)
        onto the line of action.
    name : str
        Used in error messages.
    """

    teeth_i: int
    teeth_j: int
    shaft_order_i: int
    shaft_order_j: int
    period_revs: int
    face_width: float
    contact_ratio: float
    nominal_contact_length: float
    nominal_offset: float = 0.0
    overlap_ratio: float = 0.0
    base_helix_angle: float = 0.0
    pressure_angle: float = math.radians(20.0)
    name: str = "mesh"

    def __post_init__(self):
        p, bad = self.name, []
        for key in ("teeth_i", "teeth_j", "shaft_order_i", "shaft_order_j", "period_revs"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                bad.append(Problem(f"{p}.{key}", "must be an integer >= 1", v))
        if not bad and self.teeth_i * self.shaft_order_i != self.teeth_j * self.shaft_order_j:
            bad.append(Problem(f"{p}.shaft_order_j", "teeth_i*shaft_order_i must equal "
                               "teeth_j*shaft_order_j (one mesh frequency)",
                               (self.teeth_i * self.shaft_order_i,
                                self.teeth_j * self.shaft_order_j)))
        checks = [("face_width", lambda v: v > 0, "must be > 0 [m]"),
                  ("contact_ratio", lambda v: v >= 1.0, "must be >= 1"),
                  ("nominal_contact_length", lambda v: v > 0, "must be > 0 [m]"),
                  ("nominal_offset", lambda v: True, "must be finite [m]"),
                  ("overlap_ratio", lambda v: v >= 0, "must be >= 0"),
                  ("base_helix_angle", lambda v: 0 <= v < math.pi / 2, "must be in [0, pi/2) rad"),
                  ("pressure_angle", lambda v: 0 <= v < math.pi / 2, "must be in [0, pi/2) rad")]
        for key, ok, rule in checks:
            v = getattr(self, key)
            if not _finite(v) or not ok(float(v)):
                bad.append(Problem(f"{p}.{key}", rule, v))
        if not bad and (self.overlap_ratio > 0) != (self.base_helix_angle > 0):
            bad.append(Problem(f"{p}.overlap_ratio", "must be > 0 exactly when base_helix_angle "
                               "> 0 (helical)", (self.overlap_ratio, self.base_helix_angle)))
        if bad:
            raise SpecError(bad)

    @classmethod
    def for_pair(cls, teeth_i: int, teeth_j: int, face_width: float, contact_ratio: float,
                 nominal_contact_length: float | None = None, **kwargs) -> "MeshKinematics":
        """A single pair with gear i as the reference gear.

        The common period is Z_j/g revolutions of gear i, g = gcd(Z_i, Z_j) (docs/model.md §5):
        27/34 gives 34 revolutions, shaft orders 34 and 27, mesh order 1 = 918 base orders.
        ``nominal_contact_length`` defaults to the geometric mean b eps_alpha / cos(beta_b).
        """
        g = math.gcd(int(teeth_i), int(teeth_j))
        period = int(teeth_j) // g
        if nominal_contact_length is None:
            nominal_contact_length = (face_width * contact_ratio
                                      / math.cos(kwargs.get("base_helix_angle", 0.0)))
        return cls(int(teeth_i), int(teeth_j), period, int(teeth_i) // g, period, face_width,
                   contact_ratio, nominal_contact_length, **kwargs)

    @property
    def mesh_order(self) -> int:
        """Base orders of mesh order 1 (Z_i * shaft_order_i)."""
        return self.teeth_i * self.shaft_order_i

    @property
    def helical(self) -> bool:
        return self.base_helix_angle > 0

    def base_order(self, mesh_order: int = 0, shaft_order_i: int = 0,
                   shaft_order_j: int = 0) -> int:
        """Signed base order of n f_m + m f_si + m' f_sj (eq. 38)."""
        return (mesh_order * self.mesh_order + shaft_order_i * self.shaft_order_i
                + shaft_order_j * self.shaft_order_j)


@dataclass(frozen=True)
class MeshFunctions:
    """The mesh functions of one mesh over the common period.

    Attributes
    ----------
    contact_length : FourierSeries
        Gamma(theta) [m].
    offset : FourierSeries
        h(theta) [m].
    ste : FourierSeries
        e(theta) [m], positive = approach of the bodies along p.
    """

    contact_length: FourierSeries
    offset: FourierSeries
    ste: FourierSeries

    def __post_init__(self):
        periods = {self.contact_length.period_revs, self.offset.period_revs, self.ste.period_revs}
        if len(periods) != 1:
            raise ValueError(f"mesh functions have different periods: {sorted(periods)}")

    @property
    def period_revs(self) -> int:
        return self.contact_length.period_revs


@dataclass(frozen=True)
class FourierTerm:
    """amplitude * cos(omega theta + phase) at omega = n f_m + m f_si + m' f_sj (eq. 38).

    Attributes
    ----------
    amplitude : float
        [m], >= 0.
    phase : float
        [rad], relative to theta = 0.
    mesh_order : int
        n >= 0.
    shaft_order_i, shaft_order_j : int
        m, m' (any sign: sidebands).
    """

    amplitude: float
    phase: float = 0.0
    mesh_order: int = 0
    shaft_order_i: int = 0
    shaft_order_j: int = 0


@dataclass(frozen=True)
class FourierFunction:
    """One mesh function as mean + cosine terms; ``mean=None`` means the default
    (nominal Gamma or h, e = 0)."""

    mean: float | None = None
    terms: tuple = ()


@dataclass(frozen=True, eq=False)
class ExcitationTable:
    """Mesh functions tabulated against the angle of gear i.

    Attributes
    ----------
    angle_deg : ndarray, shape (n,)
        Strictly increasing angle of gear i [deg].
    columns : tuple of (name, ndarray shape (n,))
        Any of ``contact_length``, ``offset``, ``ste`` [m].
    max_mesh_order : int
        Harmonics kept up to this mesh order (for a revolution table: base orders up to
        max_mesh_order mesh orders).
    """

    angle_deg: np.ndarray
    columns: tuple
    max_mesh_order: int = DEFAULT_MAX_MESH_ORDER

    def column(self, name: str):
        return dict(self.columns).get(name)


@dataclass(frozen=True)
class GearErrors:
    """Errors of one gear that repeat once per revolution of that gear.

    Attributes
    ----------
    runout : float
        Radial runout amplitude r_e [m] (half the total indicator reading). Projected on the
        line of action it is an STE term r_e sin(pressure_angle) cos(theta_g + runout_phase)
        at shaft order 1. (The tangential part of an eccentricity is a pitch error: give it as
        ``indexing`` of amplitude r_e at shaft order 1, in quadrature.)
    runout_phase : float
        [rad].
    indexing : tuple of (shaft_order, amplitude, phase)
        Cumulative pitch deviation along the reference circle, sum of a_m cos(m theta_g + phi_m)
        [m], m >= 1. Rotating the gear by a_m/r_p moves the flank along p by
        a_m cos(pressure_angle): that STE term is added.
    modulation_depth : float
        mu in [0, 1): the mesh-order parts (n >= 1) of Gamma and e are multiplied by
        1 + mu * F_p(theta_g) / sum|a_m| (phenomenological load-sharing change with the pitch
        deviation; creates the sidebands n f_m +- m f_s). Needs ``indexing``.
    """

    runout: float = 0.0
    runout_phase: float = 0.0
    indexing: tuple = ()
    modulation_depth: float = 0.0


@dataclass(frozen=True)
class GeometricExcitation:
    """Built-in involute excitation model.

    Contact length (geometric, unloaded): spur Gamma = b * (number of tooth pairs in contact),
    helical Gamma = sum of the lengths of the contact lines inside the contact zone; closed-form
    Fourier coefficients, mean b eps_alpha / cos(beta_b). Mesh-cycle phase: tau = 0 when the
    leading end of a contact line (for spur: a new tooth pair) enters the zone, i.e. at the start
    of a double-pair zone; tau = Z_i theta_i / (2 pi) + mesh_phase / (2 pi).

    Loaded STE (see :func:`~gearbox.excitation.patterns.loaded_ste_pattern`): stiffness uniform
    per unit contact length and every contact line loaded, so the approach is
    e = (static_deflection * Gamma_mean + integral of relief over the contact lines) / Gamma.
    Linear tip relief of ``tip_relief`` on both gears over ``tip_relief_length`` base pitches at
    each end of the path of contact (default: the double-pair zone, min(eps_alpha - 1,
    eps_alpha/2)). For spur gears with 1 < eps_alpha < 2 the STE is static_deflection*eps_alpha
    in the single-pair zone and (static_deflection*eps_alpha + tip_relief)/2 in the double-pair
    zone: flat when the relief equals the single-pair deflection W/(K b) (the classic optimum),
    dipping in the double-pair zones below it, rising there above it. Exact while the relief does
    not exceed the single-pair deflection; beyond that contact is lost near the tips and the
    loaded contact length shrinks, which this model does not follow (give a table from a contact
    program). Its no-load limit is a step of tip_relief/2 in the double-pair zones, where the
    true unloaded error is the triangle min(s_entering, s_leaving) of the same peak.
    Plus a harmonic profile error at mesh order 1 and the once-per-revolution
    :class:`GearErrors` of both gears.

    Attributes
    ----------
    max_mesh_order : int
        Mesh harmonics kept (the patterns have infinitely many).
    mesh_phase : float
        [rad of the mesh cycle].
    static_deflection : float
        W / (K Gamma_mean) [m]: mean deflection under the mean load.
    tip_relief : float
        [m], both gears.
    tip_relief_length : float or None
        [base pitches]; None: the default above.
    profile_error, profile_error_phase : float
        profile_error * cos(mesh cycle angle + phase) added to e [m, rad].
    gear_i, gear_j : GearErrors
    """

    max_mesh_order: int = DEFAULT_MAX_MESH_ORDER
    mesh_phase: float = 0.0
    static_deflection: float = 0.0
    tip_relief: float = 0.0
    tip_relief_length: float | None = None
    profile_error: float = 0.0
    profile_error_phase: float = 0.0
    gear_i: GearErrors = GearErrors()
    gear_j: GearErrors = GearErrors()


@dataclass(frozen=True, eq=False)
class MeshExcitation:
    """How the mesh functions of one mesh are described (see the module docstring).

    Exactly the part named by ``model`` is set: ``fourier`` (dict name -> FourierFunction),
    ``table``, ``geometric`` or ``series``. ``path`` prefixes error messages.
    """

    model: str = "constant"
    fourier: tuple = ()
    table: ExcitationTable | None = None
    geometric: GeometricExcitation | None = None
    series: MeshFunctions | None = None
    path: str = "excitation"

    def __post_init__(self):
        if self.model not in MODELS:
            raise SpecError([Problem(f"{self.path}.model", f"must be one of {', '.join(MODELS)}",
                                     self.model)])
        need = {"table": self.table, "geometric": self.geometric, "series": self.series}
        if self.model in need and need[self.model] is None:
            raise SpecError([Problem(f"{self.path}.{self.model}", "required by the model",
                                     None)])

    @classmethod
    def constant(cls, path: str = "excitation") -> "MeshExcitation":
        return cls("constant", path=path)

    @classmethod
    def from_fourier(cls, contact_length: FourierFunction | None = None,
                     offset: FourierFunction | None = None, ste: FourierFunction | None = None,
                     path: str = "excitation") -> "MeshExcitation":
        parts = tuple((n, f) for n, f in zip(FUNCTION_NAMES, (contact_length, offset, ste))
                      if f is not None)
        return cls("fourier", fourier=parts, path=path)

    @classmethod
    def from_series(cls, functions: MeshFunctions, path: str = "excitation"):
        return cls("series", series=functions, path=path)
