"""Initial states of a time integration that start where the train is, not from rest.

A train at speed with a loaded STE is not at rest: integrating from q = 0 starts with the
whole static load as a step (a spike of DTE and mesh force at t = 0, then a decaying transient
at every natural frequency). Two better starts:

- ``"static"``: the quasi-static deflection at the starting angle theta0,
  K(theta0) q0 = F_ste(theta0) in the elastic modes (rigid modes at rest, q0' = 0), eq. 29
  without inertia and damping;
- ``"steady"``: the harmonic-balance periodic steady state at the speed (eqs. 31-37),
  q0 = q(t0), q0' = q'(t0): the integration then stays on that steady state, up to the
  truncation error of the harmonic set and the integrator's error.

Pure numerics: no I/O.
"""
from __future__ import annotations

import numpy as np

from ..core.errors import Problem, SpecError
from ..model.modal import modal_split

STARTS = ("rest", "static", "steady")

__all__ = ["STARTS", "initial_state"]


def initial_state(system, speed_hz: float, start: str = "rest", *, harmonics=None,
                  steady=None, theta0: float = 0.0):
    """(q0 [m, rad], qdot0 [m/s, rad/s]) for a start of the given kind at theta0 = 0.

    Parameters
    ----------
    system : LTVSystem
    speed_hz : float
        Reference-gear speed [Hz] (the steady state depends on it).
    start : {"rest", "static", "steady"}
    harmonics : HarmonicSet or sequence of int, optional
        For ``"steady"``: the harmonic set (default: the closure of the excitation orders
        under two stiffness convolutions, capped by what the system holds).
    steady : SteadyState, optional
        For ``"steady"``: a steady state of ``system`` at ``speed_hz`` already solved.
    theta0 : float
        Starting reference angle [rad]; only 0 for ``"steady"`` (t0 = 0 there).
    """
    if start not in STARTS:
        raise SpecError([Problem("start", "must be one of " + ", ".join(STARTS), start)])
    n = system.n_dof
    if start == "rest":
        return np.zeros(n), np.zeros(n)
    if start == "static":
        split = modal_split(system.M, system.mean_stiffness(), system.dof_names)
        P = split.elastic
        K = P.T @ system.stiffness(theta0) @ P
        eta = np.linalg.solve(0.5 * (K + K.T), P.T @ system.ste_force(theta0))
        return P @ eta, np.zeros(n)
    if theta0 != 0.0:
        raise SpecError([Problem("theta0", "must be 0 for a steady-state start", theta0)])
    from . import harmonic_balance as hb
    st = steady
    if st is None:
        H = harmonics if harmonics is not None else hb.HarmonicSet.closure(system, 2)
        st = hb.solve(system, speed_hz, H)
    _, q0 = st.time_history(np.array([0.0]))
    _, v0 = st.time_history(np.array([0.0]), derivative=1)
    return q0[:, 0], v0[:, 0]
