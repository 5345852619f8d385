"""Named outputs of a train: DOFs, mesh DTE and force, bearing forces into the housing.

Every output is a linear map of the state and the excitation with angle-periodic coefficients,

    y(theta, t) = sum_j c_j(theta) r_j . q^(p_j)(t) + d(theta),

``r_j`` a constant row over the DOFs, ``p_j`` the time derivative (0, 1; up to 3 for the shaft
nodes of a reduced system, whose gyroscopic terms also carry a power of the speed), ``c_j`` and
``d``
:class:`~gearbox.core.fourier.FourierSeries` over the common period. So the harmonics of an
output follow exactly from those of the response: Y_n = sum_j sum_m c_j,m (i (n-m) w0)^p r_j
Q_(n-m) + d_n, a finite convolution (no sampling, no aliasing). Names:

- ``<gear>.<x|y|z|theta_x|theta_y|theta_z>``: a DOF [m, rad]; on a reduced system also
  ``<shaft>.mode<k>``, a shaft's mass-normalised fixed-interface modal coordinate [m kg^0.5];
- ``<mesh>.dte``: dynamic transmission error w0 q - e at the contact-line centre [m];
- ``<mesh>.force``: dynamic mesh force a0 (w0 q - e) + a1 w1 q + c_d (a0 w0 q' + a1 w1 q') [N],
  the formula of the time steppers (:func:`gearbox.transient.stepper.mesh_outputs`);
- ``<shaft>.bearing<k>.force_<x|y|z>``: force of bearing k (description order) into the housing,
  along global X, Y, Z [N]: the bearing spring times the shaft's displacement at the bearing, plus
  the bearing damper times its velocity.

Bearing forces. "timoshenko" shafts (shaft nodes with mass, solved on the Craig-Bampton
coordinates of :func:`gearbox.model.settings.build`): the bearing is a spring and a damper at
its node (docs/model.md §3): its force is diag(K_b1, K_b2, K_b3) u + diag(C_b1, C_b2, C_b3) u'
of the node, whose displacement is recovered from the reduced solution through the reduction's
T and the nodes' own equation of motion, u = A q + B_1 q' + B_2 q'' (+ Omega B_g q' with the
gyroscopic term; :mod:`gearbox.solve.node_recovery`: the mode-acceleration recovery, two
orders of magnitude closer to the unreduced model than T q alone at a stiff bearing), so the
output has terms in q'' (and q''' with a damper). "fe" shafts: the bearing-node displacements
of the massless Euler shaft follow
from its gear-node displacements by the same static condensation that gives the shaft matrix
(:func:`gearbox.model.assembly.shaft_fe_condensed`); the shaft's ``stiffness_scale`` factors are
not applied to them (they calibrate terms of the condensed matrix, which has no bearing nodes).
"paper" shafts (eq. 19 in series with eq. 17, one gear between two bearings): the support force
K_sb q of the gear is split between the two bearings by the statics of the shaft (lever rule),
the axial force in proportion to the bearings' axial stiffnesses. Either way the bearing forces
of a static load sum to the support reaction. Pure numerics: no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import Problem, SpecError
from ..core.fourier import FourierSeries
from ..model.assembly import bearing_displacement_rows, bearing_reaction_rows, dof_names
from ..model.description import Shaft, Transmission
from ..model.rotor import FE_MODELS
from ..model.system import LTVSystem
from .node_recovery import accelerations, jerks, node_rows

__all__ = ["OutputTerm", "Output", "OutputHarmonics", "output_names", "define_outputs",
           "steady_outputs", "evaluate_outputs",
           "output_harmonics", "bearing_force_rows", "bearing_damper_rows", "bearing_force_terms",
           "derivatives_needed", "state_derivatives"]

_AXES = ("x", "y", "z")


def dof_unit(name: str) -> str:
    """Unit of a DOF: rad for rotations, m kg^0.5 for a shaft's mass-normalised modal
    coordinate (``<shaft>.mode<k>`` of a reduced system), else m."""
    tail = name.rpartition(".")[2]
    if tail.startswith("theta_"):
        return "rad"
    return "m kg^0.5" if tail.startswith("mode") else "m"


@dataclass(frozen=True, eq=False)
class OutputTerm:
    """c(theta) * Omega^speed_power * (row . q^(derivative)): one term of an output, Omega the
    reference speed [rad/s] (speed_power 1: the gyroscopic term at a shaft node)."""

    coefficient: FourierSeries
    row: np.ndarray
    derivative: int = 0
    speed_power: int = 0


@dataclass(frozen=True, eq=False)
class Output:
    """A named output y = sum of terms + offset(theta).

    Attributes
    ----------
    name, unit : str
    terms : tuple of OutputTerm
    offset : FourierSeries
        The excitation's direct part d(theta) (e.g. -e for the DTE, -a0 e for the force).
    kind : str
        "dof", "dte", "mesh_force" or "bearing_force".
    static_load : float
        Mesh forces: the static load W = mean of a0 e [N] the loaded STE stands for (docs/
        excitation.md, "Load"); the contact force is W + y(t). 0 for other outputs and for an
        STE of zero mean (no load given).
    """

    name: str
    unit: str
    terms: tuple
    offset: FourierSeries
    kind: str = "dof"
    static_load: float = 0.0


def output_names(tx: Transmission | None, system: LTVSystem) -> tuple:
    """Every output name a train offers, DOFs first (no bearing forces without ``tx``)."""
    names = list(system.dof_names)
    for m in system.meshes:
        names += [f"{m.name}.dte", f"{m.name}.force"]
    for s in (tx.shafts if tx is not None else ()):
        for k in range(len(s.bearings)):
            names += [f"{s.name}.bearing{k}.force_{a}" for a in _AXES]
    return tuple(names)


def define_outputs(tx: Transmission | None, system: LTVSystem, names) -> tuple:
    """The :class:`Output` of each name (see the module docstring).

    ``system`` is the system the response is solved with (the time-averaged one for the LTI
    model), so the mesh force uses the same stiffness as the response. Unknown names raise one
    SpecError naming every offender and the known names.
    """
    names = [names] if isinstance(names, str) else list(names)
    known = output_names(tx, system)
    bad = [n for n in names if n not in known]
    if bad or not names:
        raise SpecError([Problem("out", "unknown output (known: " + ", ".join(known) + ")", n)
                         for n in bad or ["<none>"]])
    N, n = system.period_revs, system.n_dof
    one = FourierSeries.constant(1.0, N)
    zero = FourierSeries.zero(N)
    meshes = {m.name: m for m in system.meshes}
    bearings = {}
    out = []
    for name in names:
        if name in system.dof_names:
            row = np.zeros(n)
            row[system.dof_names.index(name)] = 1.0
            out.append(Output(name, dof_unit(name), (OutputTerm(one, row),), zero, "dof"))
            continue
        head, _, tail = name.rpartition(".")
        if head in meshes and tail in ("dte", "force"):
            m = meshes[head]
            w0, w1 = m.W[0], m.W[1]
            if tail == "dte":
                out.append(Output(name, "m", (OutputTerm(one, w0),), -m.ste, "dte"))
            else:
                terms = (OutputTerm(m.a0, w0), OutputTerm(m.a1, w1),
                         OutputTerm(m.a0.scaled(m.damping), w0, 1),
                         OutputTerm(m.a1.scaled(m.damping), w1, 1))
                out.append(Output(name, "N", tuple(t for t in terms if t.coefficient.orders.size
                                                   and np.any(t.coefficient.coefficients != 0)),
                                  -(m.a0 * m.ste), "mesh_force", _static_load(m)))
            continue
        shaft, bearing, comp = name.split(".")
        if shaft not in bearings:
            bearings[shaft] = bearing_force_terms(tx, next(s for s in tx.shafts
                                                           if s.name == shaft), system)
        k, axis = int(bearing[len("bearing"):]), _AXES.index(comp[-1])
        terms = tuple(OutputTerm(one, rows[k][axis], p, sp)
                      for (p, sp), rows in bearings[shaft].items())
        out.append(Output(name, "N", terms, zero, "bearing_force"))
    return tuple(out)


def _static_load(mesh) -> float:
    """Mean of a0 e [N] when the STE has a mean (a loaded STE); 0 for an STE of zero mean
    (an unloaded transmission error, e.g. the paper's cases: its correlation with the contact
    length gives a0 e a small mean that is no load)."""
    e = mesh.ste
    scale = float(np.sum(np.abs(e.coefficients)))
    if not abs(e.mean) > 1e-9 * scale:
        return 0.0
    return float((mesh.a0 * e).mean)


# ---------------------------------------------------------------------------------------------
# bearing forces
# ---------------------------------------------------------------------------------------------
def bearing_force_terms(tx: Transmission, shaft: Shaft, system: LTVSystem | None = None
                        ) -> dict:
    """``{(derivative p, speed power s): rows B (n_bearings, 3, n_dof)}``: the force of each
    bearing of ``shaft`` into the housing along global X, Y, Z is sum Omega^s B[k] q^(p) [N]
    (see the module docstring): spring (0, 0) and damper (1, 0) for massless shafts; for a
    ``"timoshenko"`` shaft also the node recovery's terms in q', q'', the third derivative and
    the gyroscopic ones (s = 1) (:mod:`gearbox.solve.node_recovery`).

    ``system``: the system q belongs to (default the massless one, 6 DOF per gear in gear
    order). A ``"timoshenko"`` shaft needs the Craig-Bampton system of
    :func:`gearbox.model.settings.build` (its reduction recovers the bearing nodes); the rows
    of massless shafts are placed on the system's gear DOFs by name.
    """
    if shaft.model in FE_MODELS:
        return _node_terms(shaft, system)
    terms = {(0, 0): bearing_force_rows(tx, shaft)}
    damper = bearing_damper_rows(tx, shaft)
    if np.any(damper):
        terms[(1, 0)] = damper
    if system is None or tuple(system.dof_names) == dof_names(tx):
        return terms
    # a reduced system: the gear DOFs are among its coordinates, with the same names
    cols = [system.dof_names.index(d) for d in dof_names(tx)]
    out = {}
    for p, rows in terms.items():
        out[p] = np.zeros(rows.shape[:2] + (system.n_dof,))
        out[p][:, :, cols] = rows
    return out


def _node_terms(shaft: Shaft, system) -> dict:
    """diag(K_b) u + diag(C_b) u' of each bearing of a shaft with nodes, with
    u = A q + B_1 q' + B_2 q'' + Omega B_g q' (:func:`gearbox.solve.node_recovery.node_rows`)."""
    red = getattr(system, "reduction", None)
    if red is None:
        raise SpecError([Problem(f"shafts.{shaft.name}.bearings", "bearing forces of a "
                                 "'timoshenko' shaft need the system built by gearbox.model."
                                 "settings.build (its Craig-Bampton reduction recovers the "
                                 "bearing nodes)", shaft.model)])
    nodes = next(s for s in red.rotor.shafts if s.shaft == shaft.name)
    # each bearing's node, as gearbox.model.rotor.build_rotor places its spring and damper
    at = np.concatenate([nodes.dofs[int(np.argmin(np.abs(nodes.positions - b.position)))][:3]
                         for b in shaft.bearings])
    A, B1, B2, Bg = node_rows(red, at, gyroscopic=system.has_gyroscopic)
    k = np.concatenate([np.asarray(b.stiffness, dtype=float) for b in shaft.bearings])[:, None]
    c = np.concatenate([np.asarray(b.damping, dtype=float) for b in shaft.bearings])[:, None]
    shape = (len(shaft.bearings), 3, red.n_dof)
    terms = {(0, 0): k * A, (1, 0): k * B1 + c * A, (2, 0): k * B2 + c * B1, (3, 0): c * B2,
             (1, 1): k * Bg, (2, 1): c * Bg}
    return {key: rows.reshape(shape) for key, rows in terms.items()
            if key in ((0, 0), (2, 0)) or np.any(rows)}


def bearing_force_rows(tx: Transmission, shaft: Shaft) -> np.ndarray:
    """Rows B (n_bearings, 3, n_dof): the spring force of each bearing of a massless (``"fe"``,
    ``"paper"``) shaft into the housing along global X, Y, Z is B[k] q [N] (see the module
    docstring); a ``"timoshenko"`` shaft's: :func:`bearing_force_terms`."""
    _massless_only(shaft)
    if shaft.model == "paper":
        return bearing_reaction_rows(tx, shaft)
    k = np.array([b.stiffness for b in shaft.bearings], dtype=float)
    return bearing_displacement_rows(tx, shaft) * k[:, :, None]


def bearing_damper_rows(tx: Transmission, shaft: Shaft) -> np.ndarray:
    """Rows (n_bearings, 3, n_dof): the damper force of each bearing of a massless shaft is
    this times q' [N]."""
    _massless_only(shaft)
    c = np.array([b.damping for b in shaft.bearings], dtype=float)
    if not np.any(c):
        return np.zeros((len(shaft.bearings), 3, 6 * len(tx.gears)))
    return bearing_displacement_rows(tx, shaft) * c[:, :, None]


def _massless_only(shaft: Shaft) -> None:
    if shaft.model in FE_MODELS:
        raise SpecError([Problem(f"shafts.{shaft.name}.model", "a 'timoshenko' shaft's bearing "
                                 "forces come from its reduced system's node recovery: use "
                                 "bearing_force_terms(tx, shaft, system)", shaft.model)])


# ---------------------------------------------------------------------------------------------
# harmonics of outputs
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class OutputHarmonics:
    """Periodic steady state of outputs: y(t) = Y_0 + 2 Re sum_{k>0} Y_k exp(i k w0 t).

    Attributes
    ----------
    names, units : tuple of str
    orders : ndarray of int (n_k,)
        Base orders, ascending, first 0 (order k = k / period_revs per reference revolution).
    Y : ndarray of complex (n_out, n_k)
    speed_hz : float
    period_revs : int
    kinds : tuple of str
    """

    names: tuple
    units: tuple
    orders: np.ndarray
    Y: np.ndarray
    speed_hz: float
    period_revs: int
    kinds: tuple = ()
    static_loads: tuple = ()

    @property
    def harmonics(self) -> np.ndarray:
        """The base orders (the name a :class:`SteadyState` uses, so drawings take either)."""
        return self.orders

    @property
    def dof_names(self) -> tuple:
        return self.names

    def _index(self, name) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise SpecError([Problem("out", "not among the computed outputs ("
                                     + ", ".join(self.names) + ")", name)]) from None

    @property
    def frequencies_hz(self) -> np.ndarray:
        return self.orders * self.speed_hz / self.period_revs

    def rms(self, name=None):
        """r.m.s. of the dynamic part (orders > 0) of one output, or of all (array)."""
        ms = 2.0 * np.sum(np.abs(self.Y[:, self.orders > 0]) ** 2, axis=1)
        return np.sqrt(ms) if name is None else float(np.sqrt(ms[self._index(name)]))

    def mean(self, name) -> float:
        return float(self.Y[self._index(name), 0].real) if self.orders[0] == 0 else 0.0

    def spectrum(self, name):
        """(frequencies [Hz], single-sided peak amplitudes): |Y_0| at 0 Hz, 2 |Y_k| above."""
        amp = np.where(self.orders == 0, 1.0, 2.0) * np.abs(self.Y[self._index(name)])
        return self.frequencies_hz, amp

    def time_history(self, t=None, *, points_per_period: int = 1024):
        """(t [s], y (n_out, n_t)); default one common period."""
        if t is None:
            T = self.period_revs / self.speed_hz
            t = np.arange(int(points_per_period)) * T / int(points_per_period)
        t = np.asarray(t, dtype=float)
        w0 = 2.0 * np.pi * self.speed_hz / self.period_revs
        weight = np.where(self.orders == 0, 1.0, 2.0)
        return t, np.real((self.Y * weight) @ np.exp(1j * np.multiply.outer(self.orders * w0, t)))

    def contact_loss(self) -> dict:
        """``{mesh force output: (static load [N], largest unloading [N])}`` of every mesh
        whose dynamic force takes away more than its static load W somewhere in the period:
        the contact force W + y(t) changes sign, the teeth separate and the linear model no
        longer holds there."""
        out = {}
        for i, kind in enumerate(self.kinds):
            if kind == "mesh_force" and self.static_loads[i] != 0:
                W = self.static_loads[i]
                unload = unloading(self.Y[i:i + 1], self.orders, W)[0]
                if unload > abs(W):
                    out[self.names[i]] = (abs(W), float(unload))
        return out

    def unloaded(self) -> tuple:
        """Mesh force outputs of meshes without a static load (an STE of zero mean, e.g. the
        paper's cases): contact loss is not judged there."""
        return tuple(n for n, k, W in zip(self.names, self.kinds, self.static_loads)
                     if k == "mesh_force" and W == 0)


def _two_sided_series(fs: FourierSeries):
    k = fs.orders
    c = fs.coefficients
    pos = k > 0
    return np.concatenate([-k[pos][::-1], k]), np.concatenate([np.conj(c[pos][::-1]), c])


def convolve_outputs(outputs, hs: np.ndarray, X: np.ndarray, w0: np.ndarray,
                     period_revs: int = 1):
    """Two-sided harmonics of outputs from the two-sided harmonics of the response rows.

    Parameters
    ----------
    outputs : sequence of Output
    hs : ndarray of int (n_h,)
        Two-sided base orders of the response.
    X : ndarray of complex (n_s, n_rows, n_h)
        Harmonics of ``rows . q`` for every term row of every output, in output/term order.
    w0 : ndarray (n_s,)
        Base angular frequency of each speed [rad/s].

    Returns
    -------
    orders : ndarray of int, two-sided, ascending
    Y : ndarray of complex (n_s, n_out, n_orders)
    """
    all_k = [hs]
    for o in outputs:
        for t in o.terms:
            ck, _ = _two_sided_series(t.coefficient)
            all_k.append((hs[:, None] + ck[None, :]).ravel())
        dk, _ = _two_sided_series(o.offset)
        all_k.append(dk)
    orders = np.unique(np.concatenate(all_k))
    orders = np.unique(np.concatenate([orders, -orders]))
    Y = np.zeros((X.shape[0], len(outputs), orders.size), dtype=complex)
    r = 0
    for i, o in enumerate(outputs):
        for t in o.terms:
            x = X[:, r] * (1j * w0[:, None] * hs[None, :]) ** t.derivative
            if t.speed_power:
                x = x * (w0[:, None] * period_revs) ** t.speed_power    # Omega = N w0
            r += 1
            ck, cc = _two_sided_series(t.coefficient)
            for m, c in zip(ck, cc):
                if c != 0:
                    Y[:, i, np.searchsorted(orders, hs + m)] += c * x
        dk, dc = _two_sided_series(o.offset)
        if dk.size:
            Y[:, i, np.searchsorted(orders, dk)] += dc
    return orders, Y


def term_rows(outputs) -> np.ndarray:
    """All term rows of the outputs stacked, (n_rows, n_dof), in the order convolve expects."""
    return np.array([t.row for o in outputs for t in o.terms])


def output_harmonics(steady, outputs) -> OutputHarmonics:
    """Exact harmonics of outputs of a :class:`~gearbox.solve.harmonic_sets.SteadyState`."""
    H, Q = steady.harmonics, steady.Q
    hs = np.concatenate([-H[:0:-1], H]) if H.size > 1 else H
    Qs = np.concatenate([np.conj(Q[:, :0:-1]), Q], axis=1) if H.size > 1 else Q
    X = (term_rows(outputs) @ Qs)[None]
    orders, Y = convolve_outputs(outputs, hs, X, np.array([steady.base_angular_frequency]),
                                 steady.period_revs)
    keep = orders >= 0
    return OutputHarmonics(tuple(o.name for o in outputs), tuple(o.unit for o in outputs),
                           orders[keep], Y[0][:, keep], steady.speed_hz, steady.period_revs,
                           tuple(o.kind for o in outputs),
                           tuple(o.static_load for o in outputs))


def unloading(Y: np.ndarray, orders: np.ndarray, static_load: float) -> np.ndarray:
    """Largest unloading -sign(W) y(t) over the period of outputs with one-sided harmonics Y
    (n, n_k) [N]; contact is lost where it exceeds |W|.

    Bounded above by -sign(W) Y_0 + sum 2 |Y_k| (returned where that bound stays below |W|);
    where it reaches |W| the time history is sampled (16 points per cycle of the highest
    order) for the value itself.
    """
    Y = np.atleast_2d(Y)
    sgn = 1.0 if static_load >= 0 else -1.0
    mean = np.real(Y[:, 0]) if orders[0] == 0 else np.zeros(Y.shape[0])
    dyn = orders > 0
    out = -sgn * mean + 2.0 * np.sum(np.abs(Y[:, dyn]), axis=1)
    look = np.flatnonzero(out > abs(static_load))
    if look.size and np.any(dyn):
        # the time history on a fine grid by one inverse FFT per output (orders are integers)
        kmax = int(orders[dyn].max())
        n_t = max(256, 16 * kmax)
        # orders sharing a divisor g repeat g times over the period: one repetition on n_t / g
        # points holds the same samples (the mesh orders alone: 918 times fewer points)
        g = int(np.gcd.reduce(orders[dyn].astype(np.int64)))
        if g > 1 and n_t % g == 0:
            n_t //= g
        else:
            g = 1
        keep = np.flatnonzero(orders >= 0)
        spec = np.zeros((look.size, n_t // 2 + 1), dtype=complex)
        spec[:, orders[keep] // g] = Y[np.ix_(look, keep)]
        y = np.fft.irfft(spec, n=n_t, axis=1) * n_t      # c_0 + 2 Re sum c_k e^{i k phi}
        out[look] = -np.min(sgn * y, axis=1)
    return out


def steady_outputs(tx: Transmission | None, system: LTVSystem, steady, names) -> OutputHarmonics:
    """Harmonics of named outputs of a steady state of ``system`` (the mesh stiffness of the
    outputs is averaged, as the response's, when the steady state is of the LTI model)."""
    solved = system.time_averaged() if getattr(steady, "model", "LTV") == "LTI" else system
    return output_harmonics(steady, define_outputs(tx, solved, names))


def derivatives_needed(outputs) -> int:
    """Highest time derivative of q the outputs use: 0 or 1; 2 or 3 for bearing forces of a
    "timoshenko" shaft (3 with bearing dampers)."""
    return max((t.derivative for o in outputs for t in o.terms), default=0)


def state_derivatives(system: LTVSystem, theta, speed_hz: float, q, qdot, up_to: int) -> tuple:
    """(q'', q3) as far as ``up_to`` asks (None beyond), from the equations of motion at a
    constant reference speed [Hz] (:mod:`gearbox.solve.node_recovery`), for
    :func:`evaluate_outputs` of states without other inputs than the speed."""
    qdd = accelerations(system, theta, q, qdot, speed_hz) if up_to >= 2 else None
    q3 = jerks(system, theta, speed_hz, q, qdot, qdd) if up_to >= 3 else None
    return qdd, q3


def evaluate_outputs(outputs, theta, q, qdot, qddot=None, q3=None, *,
                     speed_hz: float | None = None) -> np.ndarray:
    """Outputs in the time domain from states: y (n_out, n_t).

    ``theta`` (n_t,) reference angle [rad]; ``q``, ``qdot`` (n_dof, n_t) displacements and
    velocities; ``qddot``, ``q3`` the second and third derivatives, needed as far as
    :func:`derivatives_needed` says (e.g. from :func:`state_derivatives`); ``speed_hz`` the
    reference speed, needed by the gyroscopic terms at shaft nodes. The same linear maps as the
    harmonics, for transients and checks.
    """
    theta = np.atleast_1d(np.asarray(theta, dtype=float))
    q, qdot = np.atleast_2d(q), np.atleast_2d(qdot)
    states = (q, qdot) + tuple(None if x is None else np.atleast_2d(x) for x in (qddot, q3))
    need = derivatives_needed(outputs)
    if any(states[p] is None for p in range(need + 1)):
        raise SpecError([Problem("qddot" if states[2] is None else "q3", "these outputs need "
                                 f"q up to its derivative {need} (bearing forces of a "
                                 "'timoshenko' shaft): pass state_derivatives(system, theta, "
                                 "speed_hz, q, qdot, up_to)", None)])
    if speed_hz is None and any(t.speed_power for o in outputs for t in o.terms):
        raise SpecError([Problem("speed_hz", "these outputs have gyroscopic terms at shaft "
                                 "nodes: pass the reference speed [Hz]", None)])
    y = np.zeros((len(outputs), theta.size))
    for i, o in enumerate(outputs):
        for t in o.terms:
            x = t.row @ states[t.derivative]
            if t.speed_power:
                x = x * (2.0 * np.pi * float(speed_hz)) ** t.speed_power
            y[i] += t.coefficient(theta) * x
        if o.offset.orders.size:
            y[i] += o.offset(theta)
    return y
