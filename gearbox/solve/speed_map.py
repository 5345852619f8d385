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

from dataclasses import dataclass, replace

import numpy as np

from ..core.errors import Problem, SpecError
from ..core.threads import small_matrix_work
from ..model.description import Transmission
from ..model.settings import ModelSettings, build
from . import harmonic_balance as hb
from .converged import DEFAULT_TOLERANCE, ESTIMATE_FACTOR, ConvergedSets, converged_rms
from .harmonic_sets import paper_harmonic_set

DEFAULT_STABILITY = {"method": "collocation", "tolerance": 1e-6, "resolution": 1e-4}


@dataclass(frozen=True)
class SpeedMapResult:
    """A speed map as arrays.

    speeds_hz : (n_s,) reference-gear speeds [Hz]
    rms : (n_s, n_dofs) r.m.s. of the dynamic part of each of ``dofs`` [m or rad]
    harmonic_sets, set_index : the sets used and each speed's index into them
    stable : (n_s,) 1.0 stable, 0.0 parametrically unstable, NaN not computed
    max_multiplier : (n_s,) largest |Floquet multiplier|, NaN where not computed
    error_estimate : (n_s,) estimated r.m.s. waveform error relative to the r.m.s. (largest over
        ``dofs``) when the sets were chosen for accuracy (:mod:`gearbox.solve.converged`), else None
    accuracy : dict or None
        ``tolerance``, ``estimate_factor``, ``unconverged`` (speeds whose last set did not meet
        the tolerance) and the set ``labels`` of an accuracy-driven map
    unstable_intervals : tuple of (start, end) [Hz]
        Parametrically unstable speed ranges found by the Floquet scan, independent of the
        grid: each edge bisected on the exact max |mu| to ``stability["resolution"]``
        (relative speed), each end on the stable side of its edge; a range that reaches the
        first or last map speed ends there. Includes tongues between map speeds.
    solver : dict
        The linear solves: ``tolerance`` (GMRES relative residual), ``iterative_solves`` (class
        solves at one speed by GMRES, those of every harmonic set an accuracy-driven map tried
        included), ``direct_fallbacks`` (of them, by LU after all), ``max_iterations``,
        ``max_relative_residual``.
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
    units: tuple = ()
    order_labels: tuple = ()
    order_base: tuple = ()
    order_rms: np.ndarray | None = None
    mean: np.ndarray | None = None
    unloading: np.ndarray | None = None
    kinds: tuple = ()
    static_loads: tuple = ()
    period_revs: int = 1
    error_estimate: np.ndarray | None = None
    accuracy: dict | None = None
    unstable_intervals: tuple = ()
    # the nested family an accuracy-driven map chose from (orders of each set), for its log:
    # a replay chooses again from it, by the same operations (not in the JSON)
    family: tuple = ()

    def rms_of(self, dof: str) -> np.ndarray:
        """r.m.s. column of one output (DOF or any name of :mod:`gearbox.solve.outputs`)."""
        return self.rms[:, self.dofs.index(dof)]

    def order_track(self, output: str, label: str) -> np.ndarray:
        """r.m.s. of one tracked order of one output against speed [output unit]."""
        return self.order_rms[:, self.dofs.index(output), self.order_labels.index(label)]

    @property
    def orders_per_rev(self) -> np.ndarray:
        """Each tracked order in events per reference-gear revolution."""
        return np.asarray(self.order_base, dtype=float) / self.period_revs

    def unloaded(self) -> tuple:
        """Mesh force outputs of meshes without a static load (contact loss not judged)."""
        return tuple(n for n, k, W in zip(self.dofs, self.kinds, self.static_loads)
                     if k == "mesh_force" and W == 0)

    def contact_loss(self) -> dict:
        """``{mesh force output: speeds [Hz]}`` where the dynamic mesh force takes away more
        than the static load (:func:`gearbox.solve.outputs.unloading`): the teeth separate
        there and the linear model no longer holds."""
        out = {}
        if self.unloading is None:
            return out
        for i, (kind, W) in enumerate(zip(self.kinds, self.static_loads)):
            if kind == "mesh_force" and W != 0:
                bad = self.unloading[:, i] > abs(W)
                if bad.any():
                    out[self.dofs[i]] = self.speeds_hz[bad]
        return out

    @property
    def unstable_speeds_hz(self) -> np.ndarray:
        return self.speeds_hz[self.stable == 0.0]

    def unstable_ranges(self) -> list:
        """[(first, last) speed [Hz]] of each run of consecutive unstable map points (map
        speeds only; :attr:`unstable_intervals` has the bisected ranges)."""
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
            a = np.ravel(a)
            return [v if ok else None for v, ok in zip(a.tolist(), np.isfinite(a).tolist())]
        return {"model": self.model, "dofs": list(self.dofs),
                "speeds_hz": self.speeds_hz.tolist(),
                "rms": {d: self.rms_of(d).tolist() for d in self.dofs},
                "stable": [None if v is None else bool(v) for v in clean(self.stable)],
                "max_multiplier": clean(self.max_multiplier),
                "harmonic_sets": [list(s) for s in self.harmonic_sets],
                "set_index": self.set_index.astype(int).tolist(), "stability": self.stability,
                "solver": self.solver, "units": dict(zip(self.dofs, self.units)),
                "orders": [{"label": lab, "base_order": int(k),
                            "per_reference_rev": float(k) / self.period_revs}
                           for lab, k in zip(self.order_labels, self.order_base)],
                "order_rms": {d: {lab: self.order_track(d, lab).tolist()
                                  for lab in self.order_labels} for d in self.dofs}
                if self.order_rms is not None else {},
                "static_load": dict(zip(self.dofs, self.static_loads)),
                "contact_loss": {k: v.tolist() for k, v in self.contact_loss().items()},
                "error_estimate": None if self.error_estimate is None
                else clean(self.error_estimate), "accuracy": self.accuracy,
                "unstable_intervals": [[float(a), float(b)] for a, b in self.unstable_intervals]}


def speed_grid(start_hz: float, stop_hz: float, points: int, spacing: str = "log") -> np.ndarray:
    """Reference-gear speeds for a map [Hz]: ``points`` values from ``start_hz`` to ``stop_hz``,
    log-spaced (``"log"``, for the paper's log speed axes: even density per decade) or
    ``"linear"``."""
    problems = []
    for key, v in (("start_hz", start_hz), ("stop_hz", stop_hz)):
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
            problems.append(Problem(key, "must be a finite number > 0 [Hz]", v))
    if not (isinstance(points, (int, np.integer)) and points >= 1):
        problems.append(Problem("points", "must be an integer >= 1", points))
    if spacing not in ("log", "linear"):
        problems.append(Problem("spacing", "must be 'log' or 'linear'", spacing))
    if problems:
        raise SpecError(problems)
    if spacing == "log":
        return np.geomspace(float(start_hz), float(stop_hz), int(points))
    return np.linspace(float(start_hz), float(stop_hz), int(points))


def check_speeds(speeds) -> np.ndarray:
    s = np.asarray(speeds, dtype=float).ravel()
    if s.size == 0:
        raise SpecError([Problem("speeds", "must not be empty", [])])
    bad = ~np.isfinite(s) | (s <= 0)
    if np.any(bad):
        raise SpecError([Problem("speeds", "must be finite and > 0 [Hz]", s[bad][:5].tolist())])
    return s


class _Ticker:
    """Progress of a map counted in speeds: each pass over the speeds (choosing the harmonic
    sets, solving, the Floquet scan) moves a speed 1/passes of the way; ``progress(done,
    total)`` gets the speeds done so far (a float) and the number of speeds."""

    def __init__(self, progress, n: int, passes: int):
        self.progress, self.n, self.passes, self.done = progress, n, max(passes, 1), 0.0

    def __call__(self, speeds) -> None:
        if self.progress is None:
            return
        self.done += speeds / self.passes
        # the last pass ends on exactly n (the float sum may fall short by a rounding)
        self.progress(min(self.done, self.n) if self.done < self.n - 1e-6 else self.n, self.n)


@small_matrix_work
def speed_map_of_system(system, speeds_hz, harmonics, dofs, *, model: str = "LTV",
                      stability: dict | None = None, progress=None,
                      chunk: int = 200, tx=None, tracked=None,
                      prepared=None, known=None) -> SpeedMapResult:
    """r.m.s. and order tracks of each output against speed (:mod:`gearbox.solve.order_tracks`)
    and, with ``stability`` (e.g. :data:`DEFAULT_STABILITY`), the Floquet multipliers of each
    LTV speed.

    ``dofs`` are output names (:mod:`gearbox.solve.outputs`: DOFs, ``<mesh>.dte``,
    ``<mesh>.force``, and with ``tx`` bearing forces). ``harmonics`` is a HarmonicSet, a
    sequence of orders, or a callable speed -> set. ``tracked``: ((label, base order), ...)
    of the order tracks (default with ``tx``: :func:`order_tracks.named_orders`).
    ``progress(done, total)`` is called as the speeds are solved and scanned (``done``: speeds
    done, a float that counts each pass over the speeds in part; ``total``: the speeds).
    ``prepared``: :func:`gearbox.solve.periodic.prepare` of the solved system (the averaged one
    for LTI), to reuse. ``known``: (DOF row, {speed [Hz]: two-sided coefficients of that row
    with the speed's set}) already computed, alone, by the same operations (the accuracy-driven
    sets' last solve), taken instead of solving that DOF output again.
    """
    from .order_tracks import named_orders, output_map
    from .outputs import define_outputs
    from .periodic import prepare
    speeds = check_speeds(speeds_hz)
    dofs = (dofs,) if isinstance(dofs, str) else tuple(dofs)
    if isinstance(harmonics, ConvergedSets):
        return _converged_map(system, speeds, harmonics, dofs, model=model, stability=stability,
                              progress=progress, chunk=chunk, tx=tx, tracked=tracked)
    scanner, stability = _scanner(system, model, stability)
    tick = progress if isinstance(progress, _Ticker) else \
        _Ticker(progress, speeds.size, 1 + (scanner is not None))
    solved = system.time_averaged() if model == "LTI" else system
    outputs = define_outputs(tx, solved, dofs)
    if tracked is None:
        tracked = named_orders(tx, system=solved) if tx is not None else ()
    prep = prepared if prepared is not None else prepare(solved)
    n_tr = len(tracked)
    order_rms = np.zeros((speeds.size, len(dofs), n_tr))
    mean = np.zeros((speeds.size, len(dofs)))
    unload = np.full((speeds.size, len(dofs)), np.nan)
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
    # shaft-order stiffness couples every harmonic: the map then uses the preconditioned
    # iterative solve to a stated residual (LU fallback); its statistics go with the result
    solver = {"tolerance": hb.SPEED_MAP_TOLERANCE, "iterative_solves": 0, "direct_fallbacks": 0,
              "max_iterations": 0, "max_relative_residual": 0.0}
    for j0 in range(0, speeds.size, chunk):
        js = np.arange(j0, min(speeds.size, j0 + chunk))
        for key in np.unique(index[js]):
            sel = js[index[js] == key]
            H = hb.HarmonicSet.from_orders(sets[int(key)])
            stats = {}
            rows = None
            if known is not None and all(float(f) in known[1] for f in speeds[sel]):
                rows = {known[0]: np.stack([known[1][float(f)] for f in speeds[sel]])}
            got = output_map(prep, speeds[sel], H.orders, outputs, system.period_revs,
                             [k for _, k in tracked], tolerance=hb.SPEED_MAP_TOLERANCE,
                             statistics=stats, known=rows)
            _merge_statistics(solver, stats)
            rms[sel], order_rms[sel], mean[sel], unload[sel] = (
                got["rms"], got["orders"], got["mean"], got["unloading"])
            tick(sel.size)
    intervals = ()
    if scanner is not None:
        # all speeds at once: the cheap pass is batched over them, and tongues between them
        # are looked for and bisected (gearbox.solve.floquet_scan)
        fs = scanner.scan(speeds, tolerance=stability["tolerance"],
                          resolution=stability["resolution"], progress=tick)
        mmax, stable = fs.max_multiplier, fs.stable
        intervals = tuple((float(a), float(b)) for a, b in fs.ranges)
        stability = {**stability, "exact_evaluations": int(fs.evaluations),
                     "predicted_tongues": int(fs.predicted),
                     "exact_speeds": int(np.sum(fs.exact))}
        if scanner.method == "collocation":
            # the flags are exact; the cheap pass's approximation is not what they report
            stability.pop("approximation", None)
    return SpeedMapResult(speeds, rms, dofs, tuple(tuple(s) for s in sets), index, stable, mmax,
                          model, stability if scanner is not None else None, solver,
                          units=tuple(o.unit for o in outputs),
                          order_labels=tuple(lab for lab, _ in tracked),
                          order_base=tuple(int(k) for _, k in tracked), order_rms=order_rms,
                          mean=mean, unloading=unload, kinds=tuple(o.kind for o in outputs),
                          static_loads=tuple(o.static_load for o in outputs),
                          period_revs=system.period_revs, unstable_intervals=intervals)


def _scanner(system, model, stability):
    if stability is None or model != "LTV":
        return None, stability
    from .stability import FloquetScanner
    stability = {**DEFAULT_STABILITY, **stability}
    scanner = FloquetScanner(system, method=stability["method"])
    return scanner, stability


def _converged_map(system, speeds, family, dofs, *, model, stability, progress, chunk, tx,
                   tracked):
    """Speed map with each speed's set chosen for accuracy (:mod:`gearbox.solve.converged`):
    the sets are chosen on the displacement DOFs among the outputs (all DOFs of the train when
    the outputs are mesh or bearing quantities, which are linear in them), then every output
    and order track is mapped with the chosen set of its speed."""
    sys_ = system.time_averaged() if model == "LTI" else system
    named = [system.dof_names.index(d) for d in dofs if d in system.dof_names]
    idx = named or list(range(system.n_dof))
    stats: dict = {}
    index = np.empty(speeds.size, dtype=np.int64)
    est = np.empty(speeds.size)
    step = max(int(chunk), 1) * 5
    prep = hb.prepare(sys_)
    # three passes over the speeds: choosing the sets, solving, the Floquet scan
    scanned = stability is not None and model == "LTV"
    tick = _Ticker(progress, speeds.size, 2 + scanned)
    coefficients = {}
    for j0 in range(0, speeds.size, step):
        js = np.arange(j0, min(speeds.size, j0 + step))
        part: dict = {}
        _, index[js], est[js], _ = converged_rms(sys_, speeds[js], family, idx, prep=prep,
                                                 statistics=stats, progress=tick,
                                                 coefficients=part)
        coefficients.update((float(speeds[js[p]]), q[0]) for p, q in part.items())
    chosen = {float(f): family.sets[int(k)] for f, k in zip(speeds, index)}
    # one DOF solved alone: the map's solve of that output would repeat the solve of its
    # accepted set (bit for bit with direct solves; with GMRES the same to its tolerance), so
    # the accepted coefficients are taken instead
    known = (idx[0], coefficients) if len(idx) == 1 else None
    result = speed_map_of_system(system, speeds, lambda f: chosen[float(f)], dofs, model=model,
                                 stability=stability, progress=tick, chunk=chunk, tx=tx,
                                 tracked=tracked, prepared=prep, known=known)
    accuracy = {"tolerance": family.tolerance, "estimate_factor": ESTIMATE_FACTOR,
                "unconverged": int(np.sum(~(est <= family.tolerance))),
                "max_estimate": float(np.max(est)), "labels": list(family.labels)}
    # the solver statistics count every solve behind the map: choosing the sets and mapping
    solver = dict(result.solver)
    _merge_statistics(solver, stats)
    return replace(result, error_estimate=est, accuracy=accuracy, solver=solver,
                   family=tuple(tuple(int(k) for k in h.orders) for h in family.sets))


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
              mesh_harmonics: int | None = None, shaft_harmonics: int | None = None,
              harmonics=None, tolerance: float = DEFAULT_TOLERANCE, stability: bool = True,
              progress=None, system=None, tracked=None) -> SpeedMapResult:
    """Speed map of outputs of a train under model settings (LTI or LTV, a paper case or its
    own excitation), with Floquet flags for LTV and order tracks of the mesh and shaft orders.

    By default each speed gets the smallest of the nested paper sets n_m = n_s = 2, 4, ... 12
    (each with every excitation order) whose r.m.s. waveform error is estimated below
    ``tolerance`` (default 1e-3 of the r.m.s., :mod:`gearbox.solve.converged`). Giving
    ``mesh_harmonics`` or ``shaft_harmonics`` (the other defaults to 4) takes the paper's
    (n_s, n_m) set of eq. (38) plus the excitation orders at every speed instead, as §5 does;
    ``harmonics`` takes any set, sequence of orders, callable or :class:`ConvergedSets`."""
    sys_ = system if system is not None else build(tx, settings)
    if harmonics is not None:
        H = harmonics
    elif mesh_harmonics is None and shaft_harmonics is None:
        H = ConvergedSets.for_train(tx, sys_, tolerance)
    else:
        H = paper_harmonic_set(tx, 4 if mesh_harmonics is None else mesh_harmonics,
                               4 if shaft_harmonics is None else shaft_harmonics, system=sys_,
                               include_excitation=True)
    dofs = (dofs,) if isinstance(dofs, str) else tuple(dofs)
    return speed_map_of_system(sys_, speeds_hz, H, dofs, model=settings.model,
                             stability=dict(DEFAULT_STABILITY) if stability else None,
                             progress=progress, tx=tx, tracked=tracked)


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
