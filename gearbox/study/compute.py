"""What one sample computes, and a batch of samples as one task.

A batch is the unit of work sent to a Dask worker (or run in a plain loop): it receives the
study's context once per worker (:class:`Context`, cached by the study's SHA-256), the sample
numbers and their parameter values, and returns the batch as columns. Each sample loads its
varied description through gearbox's own validation, builds the model (cached per distinct
description in the worker), and computes modes, a speed map and/or steady states
(:mod:`gearbox.solve`). A failing sample does not fail the batch: its status
(``invalid``, ``unstable``, ``solver``, ``error``) and reason are recorded and its results are
NaN.

The same function runs serially and on every worker, so a study on a cluster equals the same
samples computed in one process bit for bit (numpy/BLAS pinned to one thread in both).
"""
from __future__ import annotations

import json
import os
import time
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ..core.errors import SolverError, SpecError
from ..model.settings import ModelSettings, build
from ..model.validation import transmission_from_dict
from . import paths

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
MODEL_CACHE_SIZE = 8


@dataclass(frozen=True)
class Context:
    """Everything a worker needs to compute samples of one study (small and picklable)."""

    sha256: str
    base: dict
    parameters: tuple       # ((keys, linked ((keys, factor), ...), base value is int), ...)
    settings: ModelSettings
    mesh_harmonics: int
    shaft_harmonics: int
    frequencies: int
    speed_map: dict | None
    steady_states: dict | None
    keep: dict
    columns: tuple          # ((name, type), ...) of the kept results
    campbell: dict | None = None


def context_of(study) -> Context:
    params = []
    for p in study.parameters:
        is_int = isinstance(paths.get(study.base, list(p.keys)), int)
        params.append((p.keys, tuple((k, f) for _, k, f in p.linked), is_int))
    settings = ModelSettings(model=study.model, damping=study.damping, case=study.case)
    return Context(study.sha256, study.base, tuple(params), settings, study.mesh_harmonics,
                   study.shaft_harmonics, study.keep["frequencies"], study.speed_map,
                   study.steady_states, study.keep, study.result_columns(), study.campbell)


# --- per-worker caches (module globals live once per worker process) -------------------------
_MODELS: "OrderedDict[str, tuple]" = OrderedDict()
_PINNED = [False]


def pin_threads() -> None:
    """One numpy/BLAS thread in this process: the environment for what starts later, and
    threadpoolctl (when installed) for the libraries already loaded."""
    if _PINNED[0]:
        return
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"
    try:
        from threadpoolctl import threadpool_limits
        threadpool_limits(1)
    except ImportError:
        pass
    _PINNED[0] = True


def _assignments(ctx: Context, values) -> dict:
    out = {}
    for (keys, linked, is_int), v in zip(ctx.parameters, values):
        v = float(v)
        # an integer field (teeth) keeps an integer when the grid gives whole numbers
        out[keys] = int(v) if is_int and v.is_integer() else v
        for lk, factor in linked:
            out[lk] = out[keys] * factor
    return out


def _model(ctx: Context, values):
    """(transmission, system) of a sample's description, built once per distinct one."""
    data = paths.with_values(ctx.base, _assignments(ctx, values))
    key = json.dumps(data, sort_keys=True, default=repr)
    hit = _MODELS.get(key)
    if hit is not None:
        _MODELS.move_to_end(key)
        return hit
    tx = transmission_from_dict(data)
    system = build(tx, ctx.settings)
    _MODELS[key] = (tx, system)
    while len(_MODELS) > MODEL_CACHE_SIZE:
        _MODELS.popitem(last=False)
    return tx, system


def evaluate(ctx: Context, values) -> tuple[dict, str, str]:
    """(results {column: value}, status, reason) of one sample."""
    from ..solve.modes import modal_analysis
    from ..solve.speed_map import speed_map, steady_state
    out: dict = {}
    tx, system = _model(ctx, values)
    status, reason = "ok", ""
    if ctx.frequencies:
        m = modal_analysis(tx)
        f = m.frequencies_hz[m.rigid_modes:]
        for k in range(ctx.frequencies):
            out[f"f{k + 1}_hz"] = float(f[k]) if k < f.size else float("nan")
    sm = ctx.speed_map
    if sm is not None:
        speeds = (np.geomspace if sm["spacing"] == "log" else np.linspace)(
            sm["from"], sm["to"], sm["points"])
        r = speed_map(tx, ctx.settings, speeds, sm["dofs"], mesh_harmonics=ctx.mesh_harmonics,
                      shaft_harmonics=ctx.shaft_harmonics, stability=sm["stability"],
                      system=system)
        # the peak is taken over points whose steady state is what the train does: a
        # parametrically unstable point (|mu| > 1) has no meaningful r.m.s.
        ok = r.stable != 0.0
        if ctx.keep["peak_rms"]:
            for c, d in enumerate(sm["dofs"]):
                col = np.where(ok, r.rms[:, c], np.nan)
                j = int(np.nanargmax(col)) if np.any(np.isfinite(col)) else None
                out[f"peak_rms:{d}"] = float(col[j]) if j is not None else float("nan")
                out[f"peak_speed_hz:{d}"] = float(speeds[j]) if j is not None else float("nan")
        if ctx.keep["unstable"] and sm["stability"]:
            bad = r.unstable_speeds_hz
            out["unstable_points"] = float(bad.size)
            out["first_unstable_hz"] = float(bad[0]) if bad.size else float("nan")
            out["max_multiplier"] = float(np.nanmax(r.max_multiplier))
            out["unstable_ranges"] = ";".join(f"{a:.6g}-{b:.6g}" for a, b in r.unstable_ranges())
    cb = ctx.campbell
    if cb is not None:
        from ..solve.campbell import campbell
        r = campbell(tx, cb["from"], cb["to"], cb["points"], n_modes=cb["modes"])
        out["crossings"] = float(len(r.crossings))
        first = r.crossings[0] if r.crossings else None
        out["first_crossing_rpm"] = float(first["speed_rpm"]) if first else float("nan")
        out["first_crossing"] = (f"mode {first['mode']} ({first['whirl']}) x {first['line']}"
                                 if first else "")
        for k in range(cb["modes"]):
            out[f"f{k + 1}_hz@{cb['to']:g}rpm"] = (float(r.frequencies_hz[-1, k])
                                                   if k < r.frequencies_hz.shape[1]
                                                   else float("nan"))
    ss = ctx.steady_states
    if ss is not None:
        scanner = None
        if ss["stability"] and ctx.settings.model == "LTV":
            from ..solve.speed_map import DEFAULT_STABILITY
            from ..solve.stability import FloquetScanner
            scanner = FloquetScanner(system, method=DEFAULT_STABILITY["method"])
        unstable = []
        for s in ss["speeds"]:
            if scanner is not None:
                mu = scanner.max_multiplier(s)
                if mu > 1.0 + DEFAULT_STABILITY["tolerance"]:
                    unstable.append(f"{s:g} Hz (|mu| = {mu:.4g})")
                    for d in ss["dofs"]:
                        out[f"rms@{s:g}Hz:{d}"] = float("nan")
                    continue
            st = steady_state(tx, ctx.settings, s, mesh_harmonics=ctx.mesh_harmonics,
                              shaft_harmonics=ctx.shaft_harmonics, system=system)
            for d in ss["dofs"]:
                out[f"rms@{s:g}Hz:{d}"] = float(st.rms(d))
        if unstable:
            status = "unstable"
            reason = "parametrically unstable at " + ", ".join(unstable)
    return out, status, reason


def empty_columns(ctx: Context, n: int) -> dict:
    return {name: (np.full(n, np.nan) if kind == "float64" else [""] * n)
            for name, kind in ctx.columns}


def run_batch(ctx: Context, batch: int, samples, values) -> dict:
    """Compute a batch of samples; returns {column: array or list} including ``sample``,
    ``batch``, ``status``, ``reason``, ``compute_s`` (wall) and ``cpu_s`` (CPU time of the
    computing thread) [s] and the parameter values."""
    pin_threads()
    samples = np.asarray(samples, dtype=np.int64)
    values = np.asarray(values, dtype=float).reshape(len(samples), len(ctx.parameters))
    cols = empty_columns(ctx, len(samples))
    status, reason = [""] * len(samples), [""] * len(samples)
    seconds, cpu = np.empty(len(samples)), np.empty(len(samples))
    for i, row in enumerate(values):
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            out, status[i], reason[i] = evaluate(ctx, row)
            for name, v in out.items():
                cols[name][i] = v
        except SpecError as err:
            status[i] = "invalid"
            reason[i] = "; ".join(str(p) for p in err.problems)
        except SolverError as err:
            status[i], reason[i] = "solver", str(err)
        except Exception as err:  # noqa: BLE001 - one bad sample must not stop the study
            status[i], reason[i] = "error", f"{type(err).__name__}: {err}"
        seconds[i], cpu[i] = time.perf_counter() - t0, time.thread_time() - c0
    return {"sample": samples, "batch": np.full(len(samples), batch, dtype=np.int64),
            "status": status, "reason": reason, "compute_s": seconds, "cpu_s": cpu,
            "values": values, **cols}
