"""Accuracy-driven harmonic sets: each speed gets the set that meets a stated tolerance (paper §5).

A harmonic balance is only as good as its set. The paper's (n_s, n_m) set of eq. (38) with
n_m = n_s = 4 is 4 % off the exact periodic response of configuration 1, case IV at 8.14 Hz and
25 % off in case III (docs/forced_response.md); nothing in its own residual shows it. So the
speed map does not take one set: it climbs a nested family of sets

    H_1 ⊂ H_2 ⊂ ...,   H_j = paper set (n_m = n_s = n_j) ∪ every order of the excitation,

without the orders of harmonic classes no force reaches (their response is exactly zero),

and at each speed stops at the first pair whose waveforms agree to the tolerance:

    e_j = max over the chosen outputs of  rms(q_{j+1} - q_j) / rms(q_{j+1}),

the r.m.s. over the common period of the difference of the dynamic responses (Parseval over
the two-sided orders), relative to the r.m.s. of the response. The speed then gets q_{j+1},
the larger set, with e_j as its error estimate. e_j is the error of the smaller set q_j; when the
sets converge (geometrically, as the harmonics of a damped response do away from an
instability) the larger set's true error is smaller still, so e_j over-estimates it. Measured
against exact shooting over the full period (tests/test_converged_sets.py, docs/forced_response.md)
the true error is below e_j at every checked point. But two sets that miss the same orders
can agree while both are off (at 1.35-4 Hz in case III the n_m = n_s = 2 and 4 sets agree to
2.5e-6-2.2e-5 while the (4, 4) set is 1e-3-0.23 off: the high mesh harmonics that reach the first
natural frequency are in neither). So a pair's agreement is guarded: for the set about to be
accepted, the first-order response it leaves out, the spill-over of its mesh deflections z_l
through the stiffness variation into the orders k = l + m outside it,

    z_k ~ -R_k sum_m dS_m (I + i (k - m) w0 D) z_{k-m},   y_k = -C_out H_k B^T (...),

(:func:`gearbox.solve.galerkin.spill_over`), gives e_spill = rms(y outside) / rms(q_{j+1}), and
the speed is accepted only when max(e_j, e_spill) <= tolerance, which is then its estimate.
Against exact shooting e_spill is 0.82-0.85 of the exact response outside the set and the true
error 1.2 times e_spill at 1.35-1.45 Hz (tests/test_spill_guard.py); at 3 Hz, where the
resonant orders are two couplings from the (4, 4) set, it sees 0.18 of them (still 9x over the
tolerance, so the set is rejected). The documented guarantee
is true error <= :data:`ESTIMATE_FACTOR` x estimate, checked at 8.14-660 Hz
(tests/test_converged_sets.py) and at 1.35-9.49 Hz where the pairs alone broke it. The guard is
first order: orders reached only through other orders outside the set are not in it. On the
default case III map (2000 speeds) 416 speeds take a larger set, 209 of them unconverged at
the largest (220 in all, at 1.96-6.1 Hz), at twice the cost; case I does not change
(docs/forced_response.md). Speeds that
do not converge by the last set keep it and are counted in the result (``unconverged``).

Speeds are solved together per set (one batched solve per set and per class of harmonics),
so the cost is that of the sets the speeds need, not of the largest set everywhere.
Pure numerics: no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import gcd

import numpy as np

from ..core.errors import Problem, SpecError
from . import harmonic_balance as hb
from .galerkin import force_matrix, spill_over
from .harmonic_sets import HarmonicSet, paper_harmonic_set
from .periodic import excitation_orders, stiffness_orders

DEFAULT_TOLERANCE = 1e-3          # of the r.m.s., on the waveform of the chosen outputs
DEFAULT_LEVELS = (2, 4, 6, 8, 10, 12)
ESTIMATE_FACTOR = 2.0             # true error <= ESTIMATE_FACTOR * estimate (checked by test)


@dataclass(frozen=True)
class ConvergedSets:
    """A nested family of harmonic sets and the tolerance each speed's response must meet.

    Attributes
    ----------
    sets : tuple of HarmonicSet
        Nested, smallest first (each contains the previous one).
    tolerance : float
        Target relative r.m.s. waveform error of each output (default 1e-3).
    labels : tuple of str
        A name for each set (e.g. "n_m = n_s = 4"), for reports.
    """

    sets: tuple
    tolerance: float = DEFAULT_TOLERANCE
    labels: tuple = ()

    def __post_init__(self):
        problems = []
        t = self.tolerance
        if not (isinstance(t, (int, float)) and np.isfinite(t) and 0 < t < 1):
            problems.append(Problem("tolerance", "must be a relative error in (0, 1)", t))
        if len(self.sets) < 2:
            problems.append(Problem("sets", "needs at least two nested harmonic sets",
                                    len(self.sets)))
        for j in range(1, len(self.sets)):
            if not np.all(np.isin(self.sets[j - 1].orders, self.sets[j].orders)):
                problems.append(Problem(f"sets[{j}]", "must contain the previous set", j))
        if problems:
            raise SpecError(problems)

    @classmethod
    def for_train(cls, tx, system, tolerance: float = DEFAULT_TOLERANCE,
                  levels=DEFAULT_LEVELS) -> "ConvergedSets":
        """The paper's sets n_m = n_s = n for n in ``levels``, each with the excitation orders
        (:func:`gearbox.solve.harmonic_sets.paper_harmonic_set`); equal consecutive sets (a
        train without shaft orders) are kept once."""
        # Orders in residue classes (modulo the gcd of the stiffness orders) that hold no
        # excitation order have exactly zero response: they are dropped, so that consecutive
        # sets differ only where the response lives and an unchanged waveform means convergence
        # (a step that only added unforced classes would otherwise compare equal sets)
        g = 0
        for k in stiffness_orders(system):
            g = gcd(g, int(k))
        forced = excitation_orders(system)
        sets, labels = [], []
        for n in levels:
            h = paper_harmonic_set(tx, int(n), int(n), system=system, include_excitation=True)
            if g > 1 and forced.size:
                live = np.isin(h.orders % g, np.concatenate([forced % g, (-forced) % g]))
                h = HarmonicSet(h.orders[live])
            if sets and np.array_equal(h.orders, sets[-1].orders):
                continue
            sets.append(h)
            labels.append(f"n_m = n_s = {int(n)}")
        if len(sets) == 1:          # nothing varies: the set is exact; compare it with itself
            sets.append(sets[0])
            labels.append(labels[0])
        return cls(tuple(sets), float(tolerance), tuple(labels))


def _difference(q_small, hs_small, q_big, hs_big):
    """rms of the dynamic difference and of the dynamic big response, shapes (n_s, n_dofs)."""
    pos = np.searchsorted(hs_big, hs_small)
    d = q_big.copy()
    d[..., pos] -= q_small
    dyn = hs_big != 0
    diff = np.sqrt(np.sum(np.abs(d[..., dyn]) ** 2, axis=-1))
    rms = np.sqrt(np.sum(np.abs(q_big[..., dyn]) ** 2, axis=-1))
    return diff, rms


def _spill_estimate(prep, period_revs, speeds, hs, dof_indices, reduced, rows, r):
    """e_spill of the speeds ``rows`` (a mask of the speeds ``reduced`` holds): the largest over
    the outputs of the first-order r.m.s. outside the set
    (:func:`gearbox.solve.galerkin.spill_over`) relative to the set's r.m.s. ``r`` (n, n_dofs)."""
    part = {"orders": reduced.get("orders"), "z": None}
    if reduced.get("z") is not None:
        part["z"] = reduced["z"][rows]
    w0 = 2.0 * np.pi * speeds / period_revs
    spill = spill_over(prep, hs, w0, prep.elastic[np.asarray(list(dof_indices))],
                       force_matrix(prep, hs), part)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(r > 0, spill / np.where(r > 0, r, 1.0), np.where(spill > 0, np.inf, 0.0))
    return rel.max(axis=1)


def converged_rms(system, speeds_hz, family: ConvergedSets, dof_indices, *, prep=None,
                  statistics: dict | None = None, tolerance_solver=hb.SPEED_MAP_TOLERANCE,
                  progress=None, coefficients: dict | None = None):
    """r.m.s. of each output at each speed from the smallest set of ``family`` that meets its
    tolerance. ``progress(k)``, when given, is called with the number of speeds settled after
    each set (those that met the tolerance; after the last set, the rest). ``coefficients``,
    when given (a dict), receives for each speed (its position in ``speeds_hz``) the two-sided
    coefficients (n_dofs, 2 |H| - 1) of its accepted set, as
    :func:`gearbox.solve.harmonic_balance.response_coefficients` gives them.

    Returns
    -------
    rms : ndarray (n_s, n_dofs)
        r.m.s. of the dynamic response [m or rad] with the accepted set.
    set_index : ndarray of int (n_s,)
        Index into ``family.sets`` of the accepted set.
    estimate : ndarray (n_s,)
        Error estimate e_j (largest over the outputs), relative to the r.m.s.
    converged : ndarray of bool (n_s,)
        estimate <= tolerance.
    """
    speeds = np.asarray(speeds_hz, dtype=float).ravel()
    prep = prep if prep is not None else hb.prepare(system)
    n_s, n_d = speeds.size, len(dof_indices)
    rms = np.zeros((n_s, n_d))
    set_index = np.full(n_s, len(family.sets) - 1, dtype=np.int64)
    estimate = np.full(n_s, np.inf)
    pending = np.arange(n_s)
    sets = family.sets
    hs_prev = sets[0].two_sided()
    # each set's GMRES starts from the previous set's mesh deflections at the same speeds (the
    # sets are nested and their responses differ by about the tolerance, so a few decades of
    # the residual are there from the start); the result is the same to the solver tolerance
    reduced: dict = {}
    q_prev = hb.response_coefficients(prep, system.period_revs, speeds, sets[0], dof_indices,
                                      tolerance=tolerance_solver, statistics=statistics,
                                      reduced=reduced)
    for j in range(1, len(sets)):
        if pending.size == 0:
            break
        hs = sets[j].two_sided()
        if np.array_equal(sets[j].orders, sets[j - 1].orders):
            q = q_prev
        else:
            q = hb.response_coefficients(prep, system.period_revs, speeds[pending], sets[j],
                                         dof_indices, tolerance=tolerance_solver,
                                         statistics=statistics, reduced=reduced)
        diff, r = _difference(q_prev, hs_prev, q, hs)
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.where(r > 0, diff / np.where(r > 0, r, 1.0), np.where(diff > 0, np.inf, 0.0))
        e = rel.max(axis=1)
        # the guard: where the pair agrees (and at the last set, for the report), the first-order
        # response the accepted set leaves out; agreement of two sets that miss the same orders
        # says nothing about those orders
        check = np.ones(e.size, dtype=bool) if j == len(sets) - 1 else e <= family.tolerance
        if np.any(check):
            e[check] = np.maximum(e[check], _spill_estimate(prep, system.period_revs,
                                                            speeds[pending[check]], hs,
                                                            dof_indices, reduced, check, r[check]))
        rms[pending] = r
        set_index[pending] = j
        estimate[pending] = e
        if coefficients is not None:
            coefficients.update(zip(pending.tolist(), q))
        ok = e <= family.tolerance
        pending, q_prev, hs_prev = pending[~ok], q[~ok], hs
        if reduced.get("z") is not None:
            reduced["z"] = reduced["z"][~ok]
        if progress is not None:
            progress(int(ok.sum()) if pending.size and j < len(sets) - 1 else int(ok.size))
    return rms, set_index, estimate, estimate <= family.tolerance
