"""LTI and LTV speed maps and single steady states of a train (paper §6, Figs. 10-17, Table 6).

A speed map is the r.m.s. of the dynamic response of one DOF against the reference speed:
LTI by the mean system (exact receptance per harmonic, equal to a modal expansion with all
modes), LTV by multi-term harmonic balance. Harmonic balance cannot see parametric instability,
so each LTV point also carries the largest Floquet multiplier modulus of its stiffness period
(:mod:`gearbox.stability`) and a ``stable`` flag: where |mu| > 1 the steady state is not what
the train does, and the map says so instead of printing a meaningless number.

Pure numerics: files and plots are written by the CLI and :mod:`gearbox.plots`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import harmonic_balance as hb
from .assembly import mesh_base_orders
from .errors import Problem, SpecError
from .model import ModelSettings, build
from .spec import Transmission

STABILITY_TOLERANCE = 1e-6


def paper_harmonic_set(tx: Transmission, mesh_harmonics: int, shaft_harmonics: int,
                       system=None) -> hb.HarmonicSet:
    """The paper's (n_s, n_m) set of eq. (38) for every mesh of the train, united.

    Orders: |n f_m + m f_si + m' f_sj|, n <= n_m, |m|, |m'| <= n_s, per mesh.
    When the system has no shaft-order content at all, shaft sidebands are dropped (they would
    carry exactly zero), which keeps case-I maps cheap.
    """
    orders = mesh_base_orders(tx)
    out = None
    for m in tx.meshes:
        o = orders[m.name]
        ns = shaft_harmonics
        if system is not None and not _has_shaft_orders(system, o["mesh"]):
            ns = 0
        hs = hb.HarmonicSet.paper(mesh_harmonics, ns, o["mesh"], [o["shaft_i"], o["shaft_j"]])
        out = hs if out is None else out | hs
    return out if out is not None else hb.HarmonicSet.from_orders([0])


def _has_shaft_orders(system, mesh_order: int) -> bool:
    for m in system.meshes:
        for s in (m.a0, m.a1, m.a2, m.ste):
            if np.any(s.orders % mesh_order != 0):
                return True
    return False


@dataclass(frozen=True)
class SpeedMapResult:
    """r.m.s. of one DOF against speed.

    speeds_hz : (n,) reference-gear speeds [Hz]
    rms : (n,) r.m.s. of the dynamic part of the DOF [m or rad]
    stable : (n,) bool; False where the LTV steady state is parametrically unstable
    max_multiplier : (n,) largest |Floquet multiplier| (NaN where not computed; LTI: the mean
        system's, always < 1 with damping, reported as NaN)
    """

    speeds_hz: np.ndarray
    rms: np.ndarray
    stable: np.ndarray
    max_multiplier: np.ndarray
    dof: str
    model: str
    settings: dict
    harmonics: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, int))
    elapsed_s: float = 0.0

    def as_dict(self) -> dict:
        return {"dof": self.dof, "model": self.model, "settings": self.settings,
                "speeds_hz": self.speeds_hz.tolist(), "rms": self.rms.tolist(),
                "stable": self.stable.tolist(),
                "max_multiplier": [None if not np.isfinite(m) else float(m)
                                   for m in self.max_multiplier],
                "harmonic_orders": self.harmonics.tolist(), "elapsed_s": self.elapsed_s}

    def rms_at(self, speed_hz: float) -> float:
        """r.m.s. at the map point nearest to a speed."""
        return float(self.rms[np.argmin(np.abs(self.speeds_hz - speed_hz))])


def check_speeds(speeds) -> np.ndarray:
    s = np.asarray(speeds, dtype=float).ravel()
    if s.size == 0:
        raise SpecError([Problem("speeds", "must not be empty", [])])
    bad = ~np.isfinite(s) | (s <= 0)
    if np.any(bad):
        raise SpecError([Problem("speeds", "must be finite and > 0 [Hz]", s[bad][:5].tolist())])
    return s


def speed_map(tx: Transmission, settings: ModelSettings, speeds_hz, dof: str, *,
              mesh_harmonics: int = 4, shaft_harmonics: int = 2, harmonics=None,
              stability: bool = True, progress=None, chunk: int = 100,
              system=None) -> SpeedMapResult:
    """Speed map of ``dof`` for one model (settings.model) of a train.

    Parameters
    ----------
    speeds_hz : array (n,)
        Reference speeds [Hz], > 0.
    harmonics : HarmonicSet or orders, optional
        Default: the paper's (n_s, n_m) set (:func:`paper_harmonic_set`).
    stability : bool
        Compute Floquet multipliers of each LTV point (see :mod:`gearbox.stability`).
    progress : callable(done, total), optional
        Called after each chunk of speeds (the CLI draws a progress bar with it).
    """
    speeds = check_speeds(speeds_hz)
    sys_ = system if system is not None else build(tx, settings)
    if dof not in sys_.dof_names:
        raise SpecError([Problem("dof", "unknown DOF (known: " + ", ".join(sys_.dof_names) + ")",
                                 dof)])
    H = harmonics if harmonics is not None else paper_harmonic_set(
        tx, mesh_harmonics, shaft_harmonics, system=sys_)
    H = H if isinstance(H, hb.HarmonicSet) else hb.HarmonicSet.from_orders(H)
    t0 = time.perf_counter()
    rms = np.empty(speeds.size)
    mult = np.full(speeds.size, np.nan)
    checker = None
    if stability and settings.model == "LTV":
        from .stability import FloquetScanner
        checker = FloquetScanner(sys_)
    for j0 in range(0, speeds.size, chunk):
        sl = slice(j0, min(speeds.size, j0 + chunk))
        rms[sl] = hb.speed_map(sys_, speeds[sl], H, dof, model=settings.model)
        if checker is not None:
            mult[sl] = [checker.max_multiplier(s) for s in speeds[sl]]
        if progress is not None:
            progress(sl.stop, speeds.size)
    stable = ~(mult > 1.0 + STABILITY_TOLERANCE)
    info = dict(settings.as_dict(), mesh_harmonics=mesh_harmonics,
                shaft_harmonics=shaft_harmonics, n_orders=len(H),
                stability="floquet" if checker is not None else "not computed")
    return SpeedMapResult(speeds, rms, stable, mult, dof, settings.model, info, H.orders,
                          time.perf_counter() - t0)


def steady_state(tx: Transmission, settings: ModelSettings, speed_hz: float, *,
                 mesh_harmonics: int = 4, shaft_harmonics: int = 2, harmonics=None,
                 system=None) -> hb.SteadyState:
    """One harmonic-balance steady state (eqs. 31-37) at a reference speed [Hz]."""
    check_speeds([speed_hz])
    sys_ = system if system is not None else build(tx, settings)
    H = harmonics if harmonics is not None else paper_harmonic_set(
        tx, mesh_harmonics, shaft_harmonics, system=sys_)
    if settings.model == "LTI":
        return hb.lti_response(sys_, speed_hz, H)
    return hb.solve(sys_, speed_hz, H)
