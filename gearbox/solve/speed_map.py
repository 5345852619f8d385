"""LTI and LTV speed maps and single steady states of a train (paper §6, Figs. 10-17, Table 6).

A speed map is the r.m.s. of the dynamic response of DOFs against the reference speed: LTI by
the mean system (exact receptance per harmonic, equal to a modal expansion with all modes), LTV
by multi-term harmonic balance. Harmonic balance cannot see parametric instability, so each
LTV point can carry the largest Floquet multiplier modulus of its stiffness period
(:mod:`gearbox.solve.stability`) and a ``stable`` flag: where |mu| > 1 the steady state is not what
the train does, and the map says so instead of printing a meaningless number.

Pure numerics: files are written by :mod:`gearbox.io.runlog` and the CLI, plots by
:mod:`gearbox.plot.results`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.threads import small_matrix_work

from . import harmonic_balance as hb
from .harmonic_sets import paper_harmonic_set
from ..core.errors import Problem, SpecError
from ..model.settings import ModelSettings, build
from ..model.description import Transmission

DEFAULT_STABILITY = {"method": "collocation", "tolerance": 1e-6}


@dataclass(frozen=True)
class SpeedMapResult:
    """A speed map as arrays.

    speeds_hz : (n_s,) reference-gear speeds [Hz]
    rms : (n_s, n_dofs) r.m.s. of the dynamic part of each of ``dofs`` [m or rad]
    harmonic_sets, set_index : the sets used and each speed's index into them
    stable : (n_s,) 1.0 stable, 0.0 parametrically unstable, NaN not computed
    max_multiplier : (n_s,) largest |Floquet multiplier|, NaN where not computed
    """

    speeds_hz: np.ndarray
    rms: np.ndarray
    dofs: tuple
    harmonic_sets: tuple
    set_index: np.ndarray
    stable: np.ndarray
    max_multiplier: np.ndarray
    model: str = "LTV"
    stability: dict | None = None
    solver: dict | None = None

    def rms_of(self, dof: str) -> np.ndarray:
        """r.m.s. column of one DOF [m or rad]."""
        return self.rms[:, self.dofs.index(dof)]

    @property
    def unstable_speeds_hz(self) -> np.ndarray:
        return self.speeds_hz[self.stable == 0.0]

    def unstable_ranges(self) -> list:
        """[(first, last) speed [Hz]] of each run of consecutive unstable map points."""
        bad = np.flatnonzero(self.stable == 0.0)
        if bad.size == 0:
            return []
        breaks = np.flatnonzero(np.diff(bad) > 1)
        starts = np.concatenate([[bad[0]], bad[breaks + 1]])
        ends = np.concatenate([bad[breaks], [bad[-1]]])
        return [(float(self.speeds_hz[a]), float(self.speeds_hz[b])) for a, b in zip(starts, ends)]

    def plot(self, ax=None, dofs=None, label: str = ""):
        """r.m.s. against speed, unstable speeds drawn apart
        (:func:`gearbox.plot.results.draw_speed_map`); returns the axes."""
        from ..plot.results import draw_speed_map
        return draw_speed_map(self, ax, label=label, dofs=dofs)

    def as_dict(self) -> dict:
        def clean(a):
            return [None if not np.isfinite(v) else float(v) for v in np.ravel(a)]
        return {"model": self.model, "dofs": list(self.dofs),
                "speeds_hz": self.speeds_hz.tolist(),
                "rms": {d: self.rms_of(d).tolist() for d in self.dofs},
                "stable": [None if not np.isfinite(v) else bool(v) for v in self.stable],
                "max_multiplier": clean(self.max_multiplier),
                "harmonic_sets": [list(s) for s in self.harmonic_sets],
                "set_index": self.set_index.astype(int).tolist(), "stability": self.stability,
                "solver": self.solver}


def check_speeds(speeds) -> np.ndarray:
    s = np.asarray(speeds, dtype=float).ravel()
    if s.size == 0:
        raise SpecError([Problem("speeds", "must not be empty", [])])
    bad = ~np.isfinite(s) | (s <= 0)
    if np.any(bad):
        raise SpecError([Problem("speeds", "must be finite and > 0 [Hz]", s[bad][:5].tolist())])
    return s


@small_matrix_work
def speed_map_of_system(system, speeds_hz, harmonics, dofs, *, model: str = "LTV",
                      stability: dict | None = None, progress=None,
                      chunk: int = 200) -> SpeedMapResult:
    """r.m.s. of each DOF against speed (:func:`harmonic_balance.response_rms`) and, with
    ``stability`` (e.g. :data:`DEFAULT_STABILITY`), the Floquet multipliers of each LTV speed.

    ``harmonics`` is a HarmonicSet, a sequence of orders, or a callable speed -> set.
    ``progress(done, total)`` is called after each chunk of speeds.
    """
    speeds = check_speeds(speeds_hz)
    dofs = tuple(dofs)
    unknown = [d for d in dofs if d not in system.dof_names]
    if unknown or not dofs:
        raise SpecError([Problem("dof", "unknown DOF (known: " + ", ".join(system.dof_names)
                                 + ")", d) for d in unknown or ["<none>"]])
    if callable(harmonics) and not isinstance(harmonics, hb.HarmonicSet):
        per_speed = [harmonics(s) for s in speeds]
    else:
        per_speed = [harmonics] * speeds.size
    sets, index = [], np.empty(speeds.size)
    for j, h in enumerate(per_speed):
        h = h if isinstance(h, hb.HarmonicSet) else hb.HarmonicSet.from_orders(h)
        key = h.orders.tolist()
        if key not in sets:
            sets.append(key)
        index[j] = sets.index(key)
    rms = np.empty((speeds.size, len(dofs)))
    stable = np.full(speeds.size, np.nan)
    mmax = np.full(speeds.size, np.nan)
    scanner = None
    if stability is not None and model == "LTV":
        from .stability import FloquetScanner
        stability = {**DEFAULT_STABILITY, **stability}
        scanner = FloquetScanner(system, method=stability["method"])
        if scanner.approximation:
            stability["approximation"] = scanner.approximation
    # shaft-order stiffness couples every harmonic: the map then uses the preconditioned
    # iterative solve to a stated residual (LU fallback); its statistics go with the result
    solver = {"tolerance": hb.SPEED_MAP_TOLERANCE, "iterative_solves": 0, "direct_fallbacks": 0,
              "max_iterations": 0, "max_relative_residual": 0.0}
    for j0 in range(0, speeds.size, chunk):
        js = np.arange(j0, min(speeds.size, j0 + chunk))
        for key in np.unique(index[js]):
            sel = js[index[js] == key]
            H = hb.HarmonicSet.from_orders(sets[int(key)])
            for c, d in enumerate(dofs):
                stats = {}
                rms[sel, c] = hb.response_rms(system, speeds[sel], H, d, model=model,
                                           statistics=stats)
                _merge_statistics(solver, stats)
        if scanner is not None:
            for j in js:
                mmax[j] = scanner.max_multiplier(float(speeds[j]))
                stable[j] = 1.0 if mmax[j] <= 1.0 + stability["tolerance"] else 0.0
        if progress is not None:
            progress(int(js[-1]) + 1, speeds.size)
    return SpeedMapResult(speeds, rms, dofs, tuple(tuple(s) for s in sets), index, stable, mmax,
                          model, stability if scanner is not None else None, solver)


def _merge_statistics(total: dict, stats: dict) -> None:
    for key in ("iterative_solves", "direct_fallbacks"):
        total[key] += int(stats.get(key, 0))
    total["max_iterations"] = max(total["max_iterations"], int(stats.get("max_iterations", 0)))
    total["max_relative_residual"] = max(total["max_relative_residual"],
                                         float(stats.get("max_relative_residual", 0.0)))
    if "preconditioner_gcd" in stats:
        total["preconditioner_gcd"] = int(stats["preconditioner_gcd"])


@small_matrix_work
def speed_map(tx: Transmission, settings: ModelSettings, speeds_hz, dofs, *,
              mesh_harmonics: int = 4, shaft_harmonics: int = 4, harmonics=None,
              stability: bool = True, progress=None, system=None) -> SpeedMapResult:
    """Speed map of a train under model settings (LTI or LTV, a paper case or its own
    excitation), with the paper's harmonic set plus every excitation order by default, and
    Floquet flags for LTV."""
    sys_ = system if system is not None else build(tx, settings)
    H = harmonics if harmonics is not None else paper_harmonic_set(
        tx, mesh_harmonics, shaft_harmonics, system=sys_, include_excitation=True)
    dofs = (dofs,) if isinstance(dofs, str) else tuple(dofs)
    return speed_map_of_system(sys_, speeds_hz, H, dofs, model=settings.model,
                             stability=dict(DEFAULT_STABILITY) if stability else None,
                             progress=progress)


@small_matrix_work
def steady_state(tx: Transmission, settings: ModelSettings, speed_hz: float, *,
                 mesh_harmonics: int = 4, shaft_harmonics: int = 4, harmonics=None,
                 system=None) -> hb.SteadyState:
    """One harmonic-balance steady state (eqs. 31-37) at a reference speed [Hz]."""
    check_speeds([speed_hz])
    sys_ = system if system is not None else build(tx, settings)
    H = harmonics if harmonics is not None else paper_harmonic_set(
        tx, mesh_harmonics, shaft_harmonics, system=sys_, include_excitation=True)
    if settings.model == "LTI":
        return hb.lti_response(sys_, speed_hz, H)
    return hb.solve(sys_, speed_hz, H)
