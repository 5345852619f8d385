"""Replay a logged run: rebuild the model from the log alone, re-drive it, compare.

A time-integration log (kind ``transient`` or ``fmu``) is replayed by rebuilding the system
from the attached description and the recorded model settings, re-creating the stepper with
the recorded method and options, restoring its exact initial state (``stepper_state.bin``) and
advancing it to each logged end time ``t`` with the logged inputs; every logged output, state
and solver counter is compared with the replayed one (wall times excepted). Steady-state and
speed-map logs are recomputed from the recorded harmonic sets (and a map's tracked orders)
and compared, order tracks included. With the same gearbox version on the same machine a
replay is expected to be bit-identical.

A recovered (salvaged) log is replayed on the part that survived: every topic is compared on
the points it holds. A log is untrusted input (:mod:`gearbox.io.replay_checks`): its settings are
validated and the work they ask for bounded before any work starts, excitation tables are
taken only from its own attachments, and every topic must have the layout and, for a finished
run, the number of points its run_end record states.

Pure library code: reads the log with :mod:`gearbox.io.run_read` (the layout of
:mod:`gearbox.io.runlog`), writes nothing but temporary copies of attached excitation tables.
"""
from __future__ import annotations

import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import LogError, SpecError
from .description_file import parse_text, text_hash
from .log_layout import (STATE_ATTACHMENT, STATS_FIELDS, STE_MODES, input_fields, output_fields,
                         state_fields)
from .recorder import (DESCRIPTION_ATTACHMENT, TOPIC_INPUTS, TOPIC_OUTPUTS, TOPIC_SOLVER_STATS,
                       TOPIC_SPEED_MAP_ORDER_TRACKS, TOPIC_SPEED_MAP_POINTS, TOPIC_STATE,
                       TOPIC_STEADY_STATE_HARMONICS)
from .replay_checks import (check_description_files, check_fast_work, check_harmonics, check_inputs,
                            check_solver, check_speeds)
from .run_read import Run, load_run, logged_tracked_orders, order_track_fields

__all__ = ["replay", "replay_run", "ReplayReport", "TopicComparison", "compare_arrays"]

#: counters compared on /solver/stats (wall times differ from run to run)
STATS_COMPARED = ("t", "steps", "rhs_evaluations", "rejected_steps")


@dataclass(frozen=True)
class TopicComparison:
    """Largest difference of one topic between the log and the replay.

    ``max_abs`` is in the fields' units; ``max_rel`` is that difference divided by the largest
    logged |value| of the same field (inf where a field logged as all zeros differs);
    ``field`` is the field of the largest relative difference.
    """

    topic: str
    messages: int
    max_abs: float
    max_rel: float
    field: str
    bit_identical: bool


@dataclass(frozen=True)
class ReplayReport:
    """Outcome of :func:`replay`.

    Attributes
    ----------
    path, kind, status : str
        ``status`` of the log (``"recovered"`` for a salvaged prefix).
    points : int
        Communication points (time integration), harmonics or speeds compared.
    topics : tuple of TopicComparison
    max_abs, max_rel : float
        Largest differences over every topic.
    bit_identical : bool
        Every compared value has the same bits.
    logged_version, replay_version : str
    platform_differences : tuple of str or None
        Fields of the numeric platform (machine, Python, numpy, BLAS, CPU features) that differ
        between the logging and the replaying process; None when the log records none (logs
        written before 0.1.0 recorded it). A replay is bit-identical on the same platform; on
        another it agrees to rounding (numpy's kernels differ in the last bits between
        instruction sets).
    """

    path: str
    kind: str
    status: str | None
    points: int
    topics: tuple
    max_abs: float
    max_rel: float
    bit_identical: bool
    logged_version: str
    replay_version: str
    platform_differences: tuple | None = None

    def within(self, rtol: float) -> bool:
        """True when the largest relative difference is at most ``rtol``."""
        return self.bit_identical or self.max_rel <= rtol

    def format(self) -> str:
        lines = [f"replay of {self.path} ({self.kind} run, status {self.status or 'none'}, "
                 f"logged by gearbox {self.logged_version}, replayed by "
                 f"{self.replay_version}): {self.points} point(s)"]
        for c in self.topics:
            lines.append(f"  {c.topic:26s} {c.messages:8d} msgs  max |diff| {c.max_abs:.3e}  "
                         f"max rel {c.max_rel:.3e} ({c.field})"
                         f"{'  bit-identical' if c.bit_identical else ''}")
        lines.append(f"  overall: max |diff| {self.max_abs:.3e}, max rel {self.max_rel:.3e}, "
                     f"bit-identical: {'yes' if self.bit_identical else 'no'}")
        if self.platform_differences is None:
            lines.append("  numeric platform: not recorded in the log (bit identity is expected "
                         "only on the platform that wrote it)")
        elif self.platform_differences:
            lines.append("  numeric platform differs from the log's in: "
                         + ", ".join(self.platform_differences)
                         + " (expect agreement to rounding, not to the bit)")
        else:
            lines.append("  numeric platform: same as the log's")
        return "\n".join(lines)


def compare_arrays(topic: str, field_names, logged: np.ndarray,
                   replayed: np.ndarray) -> TopicComparison:
    """Compare two (n, n_fields) arrays field by field (NaN equals NaN of the same bits)."""
    logged = np.ascontiguousarray(logged, dtype=np.float64)
    replayed = np.ascontiguousarray(replayed, dtype=np.float64)
    same = logged.view(np.uint64) == replayed.view(np.uint64)
    with np.errstate(invalid="ignore"):
        diff = np.abs(logged - replayed)
    both_nan = np.isnan(logged) & np.isnan(replayed)
    diff = np.where(same | both_nan, 0.0, np.where(np.isnan(diff), np.inf, diff))
    if diff.size == 0:
        return TopicComparison(topic, 0, 0.0, 0.0, "", True)
    scale = np.nanmax(np.where(np.isfinite(logged), np.abs(logged), np.nan), axis=0,
                      initial=0.0)
    col_abs = diff.max(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        col_rel = np.where(col_abs == 0, 0.0, col_abs / scale)
    k = int(np.argmax(col_rel))
    return TopicComparison(topic, int(logged.shape[0]), float(col_abs.max()), float(col_rel[k]),
                           str(field_names[k]), bool(same.all()))


def _build_system(run: Run, tmp: str):
    """The system of a run, from its attached description and settings alone."""
    from ..model.settings import build

    if run.description_sha256 and text_hash(run.description) != run.description_sha256:
        raise LogError(f"{run.path}: the attached description does not match the SHA-256 "
                       "recorded for the run; the log was altered after it was written")
    for name, data in check_description_files(run).items():
        target = Path(tmp, name).resolve()
        if Path(tmp).resolve() not in target.parents:
            raise LogError(f"{run.path}: attachment name {name[:60]!r} points outside its folder")
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    try:
        tx = parse_text(run.description, run.description_label or DESCRIPTION_ATTACHMENT,
                        base_dir=tmp)
        return build(tx, run.model_settings, base_dir=tmp)
    except SpecError as err:
        raise LogError(f"{run.path}: the logged description and settings no longer build a "
                       "model with this gearbox: " + "; ".join(map(str, err.problems))) from None


def _check_layout(run: Run, topic: str, expected, n: int | None) -> None:
    """A logged topic has the expected fields and, when ``n`` is given, exactly n messages
    (a recovered log: at most n)."""
    data = run.topic(topic)
    if list(data.field_names) != list(expected):
        raise LogError(f"{run.path}: {topic} has fields {list(data.field_names)[:8]}..., the "
                       f"replayed model gives {list(expected)[:8]}...; the log does not match")
    if n is not None and (len(data) > n or (len(data) != n and run.status != "recovered")):
        raise LogError(f"{run.path}: {topic} holds {len(data)} messages, the run "
                       f"{'recorded' if run.status != 'recovered' else 'has at most'} {n} "
                       "points; the log is incomplete or altered")


def _points(run: Run):
    """The run_end record's point count (None when absent or a recovered log)."""
    if run.status == "recovered" or "points" not in run.run_end:
        return None
    try:
        return int(run.run_end["points"])
    except ValueError:
        raise LogError(f"{run.path}: run_end points is not an integer: "
                       f"{run.run_end['points'][:20]!r}") from None


def _check_names(run: Run, key: str, actual) -> None:
    logged = run.names(key)
    if list(actual) != list(logged):
        raise LogError(f"{run.path}: the rebuilt model has {key} {list(actual)}, the log "
                       f"{logged}; the description no longer gives the logged model")


def _replay_transient(run: Run, system, progress=None):
    from ..transient.methods import create_stepper
    from ..transient.step_io import StepInputs

    solver = check_solver(run)
    if solver.get("mode", "transient") != "transient":
        raise LogError(f"{run.path}: a run in {str(solver['mode'])[:30]!r} mode is not a time "
                       "integration; only transient-mode FMU runs can be replayed")
    if "method" not in solver or "options" not in solver:
        raise LogError(f"{run.path}: the solver settings lack the method or its options")
    if not isinstance(solver["method"], str) or not isinstance(solver["options"], dict):
        raise LogError(f"{run.path}: solver_settings: the method must be a name and the options "
                       "a JSON object")
    options = dict(solver["options"])
    if solver["method"] == "fast":
        # the kernel the run used: a log written before the option existed ran numpy
        options.setdefault("kernel", "numpy")
    try:
        stepper = create_stepper(system, solver["method"], **options)
    except SpecError as err:
        raise LogError(f"{run.path}: the logged method and options are not accepted by this "
                       "gearbox: " + "; ".join(map(str, err.problems))) from None
    except (TypeError, ValueError) as exc:
        raise LogError(f"{run.path}: the logged method and options are not accepted by this "
                       f"gearbox ({type(exc).__name__})") from None
    if STATE_ATTACHMENT not in run.attachments:
        raise LogError(f"{run.path}: no {STATE_ATTACHMENT} attachment (initial stepper state)")
    try:
        stepper.deserialize(run.attachments[STATE_ATTACHMENT][1])
    except SpecError as err:
        raise LogError(f"{run.path}: the initial stepper state does not fit the rebuilt model: "
                       + "; ".join(map(str, err.problems))) from None
    except Exception as exc:  # noqa: BLE001 - any content of a log is untrusted
        raise LogError(f"{run.path}: {STATE_ATTACHMENT} is corrupt or of another version "
                       f"({type(exc).__name__})") from None
    for key, actual in (("dof_names", stepper.dof_names), ("gear_names", stepper.gear_names),
                        ("mesh_names", stepper.mesh_names)):
        _check_names(run, key, actual)
    inputs = run.topic(TOPIC_INPUTS)
    logged = {name: run.topic(name) for name in (TOPIC_OUTPUTS, TOPIC_STATE, TOPIC_SOLVER_STATS)}
    n = len(inputs)
    if n == 0:
        raise LogError(f"{run.path}: no communication points survived in this log")
    ng, nm, nd = len(stepper.gear_names), len(stepper.mesh_names), len(stepper.dof_names)
    points = _points(run)
    if points is not None and points != n:
        raise LogError(f"{run.path}: {TOPIC_INPUTS} holds {n} messages, the run_end record "
                       f"{points} points; the log is incomplete or altered")
    _check_layout(run, TOPIC_INPUTS, input_fields(stepper.gear_names, stepper.mesh_names), None)
    _check_layout(run, TOPIC_OUTPUTS, output_fields(stepper.dof_names, stepper.mesh_names), n)
    _check_layout(run, TOPIC_STATE, state_fields(stepper.dof_names), n)
    _check_layout(run, TOPIC_SOLVER_STATS, STATS_FIELDS, n)
    v = inputs.values
    check_inputs(run, v, ng, nm)
    t = v[:, 0]
    if n > 1 and not np.all(np.diff(t) > 0):
        k = int(np.argmax(np.diff(t) <= 0)) + 1
        raise LogError(f"{run.path}: time goes back at point {k} (t = {t[k]!r} s after "
                       f"{t[k - 1]!r} s): the run restored an earlier state; such a log is not "
                       "one trajectory and cannot be replayed")
    if t[0] != stepper.t:
        raise LogError(f"{run.path}: point 0 is at t = {t[0]!r} s but the initial state at "
                       f"{stepper.t!r} s")
    state0 = logged[TOPIC_STATE].values[:1, 1:]
    o = stepper.outputs()
    if len(state0) and state0.tobytes() != np.concatenate([o.displacement,
                                                           o.velocity]).tobytes():
        raise LogError(f"{run.path}: {STATE_ATTACHMENT} does not hold the state logged at point "
                       "0 of /gear/state; the log is altered")
    logged_steps = logged[TOPIC_SOLVER_STATS].values[:, 1]
    if hasattr(stepper, "substeps"):
        check_fast_work(run, stepper, v, logged_steps)
    out = np.empty((n, 3 + nd + 2 * nm))
    state = np.empty((n, 1 + 2 * nd))
    stats = np.empty((n, len(STATS_COMPARED)))
    for k in range(n):
        row = v[k]
        if k:
            mode = STE_MODES[int(row[3 + ng + nm])]
            end = None if math.isnan(row[2]) else float(row[2])
            stepper.advance(float(row[0]), StepInputs(float(row[1]), row[3:3 + ng],
                                                      row[3 + ng:3 + ng + nm], mode, end))
            if k < len(logged_steps) and stepper.steps > 1.1 * logged_steps[k] + 100:
                raise LogError(f"{run.path}: the replay took {stepper.steps} steps by point "
                               f"{k}, the log records {logged_steps[k]:.0f}; stopped (the log "
                               "does not describe this run)")
        o = stepper.outputs()
        out[k, :3] = (o.t, o.theta, o.speed_hz)
        out[k, 3:3 + nd] = o.displacement
        out[k, 3 + nd::2] = o.transmission_error
        out[k, 4 + nd::2] = o.mesh_force
        state[k, 0] = o.t
        state[k, 1:1 + nd], state[k, 1 + nd:] = o.displacement, o.velocity
        stats[k] = (o.t, stepper.steps, stepper.rhs_evaluations, stepper.rejected_steps)
        if progress is not None and (k % 64 == 0 or k == n - 1):
            progress(k + 1, n)
    comparisons = []
    for name, replayed in ((TOPIC_OUTPUTS, out), (TOPIC_STATE, state)):
        data = logged[name]
        m = min(len(data), n)
        comparisons.append(compare_arrays(name, data.field_names, data.values[:m], replayed[:m]))
    data = logged[TOPIC_SOLVER_STATS]
    m = min(len(data), n)
    cols = [data.field_names.index(f) for f in STATS_COMPARED]
    comparisons.append(compare_arrays(TOPIC_SOLVER_STATS, STATS_COMPARED,
                                      data.values[:m][:, cols], stats[:m]))
    return n, comparisons


def _replay_steady_state(run: Run, system):
    from ..solve import harmonic_balance as hb

    solver = check_solver(run)
    function = solver.get("function")
    fn = {"solve": hb.solve, "solve_full": hb.solve_full,
          "lti_response": hb.lti_response}.get(function if isinstance(function, str) else None)
    if fn is None or "speed_hz" not in solver or "harmonics" not in solver:
        raise LogError(f"{run.path}: the steady-state solver settings lack function, speed_hz "
                       "or harmonics")
    _check_names(run, "dof_names", system.dof_names)
    speed = solver["speed_hz"]
    if isinstance(speed, bool) or not isinstance(speed, (int, float)):
        raise LogError(f"{run.path}: solver_settings.speed_hz must be a number, got "
                       f"{str(speed)[:40]!r}")
    check_speeds(run, speed, "solver_settings.speed_hz")
    orders = check_harmonics(run, solver["harmonics"], "solver_settings.harmonics")
    try:
        st = fn(system, float(speed), hb.HarmonicSet.from_orders(orders))
    except SpecError as err:
        raise LogError(f"{run.path}: the logged steady-state settings are not accepted: "
                       + "; ".join(map(str, err.problems))) from None
    data = run.topic(TOPIC_STEADY_STATE_HARMONICS)
    replayed = np.empty((len(st.harmonics), 2 + 2 * st.Q.shape[0]))
    replayed[:, 0], replayed[:, 1] = st.harmonics, st.frequencies_hz
    replayed[:, 2::2], replayed[:, 3::2] = st.Q.real.T, st.Q.imag.T
    if replayed.shape != data.values.shape:
        raise LogError(f"{run.path}: the recomputed steady state has shape {replayed.shape}, "
                       f"the log {data.values.shape}")
    comparisons = [compare_arrays(TOPIC_STEADY_STATE_HARMONICS, data.field_names, data.values,
                                  replayed)]
    end = run.run_end
    if "residual_norm" in end:
        try:
            logged = np.array([[float(end["residual_norm"]), float(end["error_estimate"])]])
        except (KeyError, ValueError):
            raise LogError(f"{run.path}: run_end residual_norm / error_estimate are not "
                           "numbers") from None
        comparisons.append(compare_arrays("run_end (diagnostics)", ("residual_norm",
                                          "error_estimate"), logged,
                                          np.array([[st.residual_norm, st.error_estimate]])))
    return len(st.harmonics), comparisons


def _replay_speed_map(run: Run, system, progress=None):
    from ..solve.speed_map import speed_map_of_system

    solver = check_solver(run)
    if not all(k in solver for k in ("dofs", "harmonic_sets", "model")):
        raise LogError(f"{run.path}: the speed-map solver settings lack dofs, harmonic_sets or "
                       "model")
    data = run.topic(TOPIC_SPEED_MAP_POINTS)
    cols = run.columns(TOPIC_SPEED_MAP_POINTS)
    dofs, model, stability = solver["dofs"], solver["model"], solver.get("stability")
    if not isinstance(dofs, list) or not dofs or not all(isinstance(d, str) for d in dofs):
        raise LogError(f"{run.path}: solver_settings.dofs must be a non-empty list of DOF "
                       f"names, got {str(dofs)[:60]!r}")
    if model not in ("LTV", "LTI"):
        raise LogError(f"{run.path}: solver_settings.model must be 'LTV' or 'LTI', got "
                       f"{str(model)[:20]!r}")
    if stability is not None and not isinstance(stability, dict):
        raise LogError(f"{run.path}: solver_settings.stability must be null or an object")
    if not isinstance(solver["harmonic_sets"], list) or not solver["harmonic_sets"]:
        raise LogError(f"{run.path}: solver_settings.harmonic_sets must be a non-empty list")
    sets = [tuple(check_harmonics(run, s, f"solver_settings.harmonic_sets[{i}]"))
            for i, s in enumerate(solver["harmonic_sets"])]
    expected = ["speed_hz"] + [f"{d}.rms" for d in dofs] + ["harmonic_set", "stable",
                                                             "max_multiplier"]
    names = [f for f in data.field_names if f != "point"]
    if names != expected:
        raise LogError(f"{run.path}: {TOPIC_SPEED_MAP_POINTS} has fields "
                       f"{list(data.field_names)[:8]}, the solver settings give {expected[:8]}")
    speeds = cols["speed_hz"]
    if not len(speeds):
        raise LogError(f"{run.path}: the speed map holds no points")
    check_speeds(run, speeds, f"{TOPIC_SPEED_MAP_POINTS}.speed_hz")
    index = cols["harmonic_set"]
    bad = ~np.isin(index, np.arange(len(sets)))
    if bad.any():
        k = int(np.argmax(bad))
        raise LogError(f"{run.path}: {TOPIC_SPEED_MAP_POINTS}.harmonic_set of point {k} must be "
                       f"an index 0 .. {len(sets) - 1} into harmonic_sets, got {index[k]!r}")
    if "point" in cols and not np.array_equal(cols["point"], np.arange(len(speeds))):
        raise LogError(f"{run.path}: {TOPIC_SPEED_MAP_POINTS}.point must count 0, 1, 2, ...")
    lookup = {}
    for s_, i in zip(speeds.tolist(), index.tolist()):
        if lookup.setdefault(s_, sets[int(i)]) != sets[int(i)]:
            raise LogError(f"{run.path}: speed {s_!r} Hz is logged with two harmonic sets")
    harmonics = sets[0] if len(sets) == 1 else (lambda s: lookup[float(s)])
    converged = solver.get("converged_sets")
    if converged is not None:
        # an accuracy-driven map: choose again from its family (the chosen sets are compared
        # through the harmonic_set column)
        harmonics = _converged_family(run, converged)
    tracked = logged_tracked_orders(run)
    has_tracks = TOPIC_SPEED_MAP_ORDER_TRACKS in run.topics
    if has_tracks and not tracked:
        raise LogError(f"{run.path}: the log has {TOPIC_SPEED_MAP_ORDER_TRACKS} but its solver "
                       "settings name no tracked_orders")
    if tracked and not has_tracks and run.status != "recovered":   # salvaged: may be lost
        raise LogError(f"{run.path}: solver_settings.tracked_orders names orders but the log "
                       f"has no {TOPIC_SPEED_MAP_ORDER_TRACKS}")
    if has_tracks:
        _check_layout(run, TOPIC_SPEED_MAP_ORDER_TRACKS,
                      order_track_fields(dofs, [lab for lab, _ in tracked]), len(speeds))
        period = solver.get("period_revs")
        if period != system.period_revs:
            raise LogError(f"{run.path}: solver_settings.period_revs is {str(period)[:20]!r}, "
                           f"the rebuilt model's common period {system.period_revs} "
                           "revolutions; the tracked orders would not mean the same")
    # the description too: bearing-force outputs need the shafts' geometry
    tx = parse_text(run.description, run.description_label or DESCRIPTION_ATTACHMENT)
    try:
        result = speed_map_of_system(system, speeds, harmonics, dofs, model=model,
                                     stability=stability, tx=tx, tracked=tracked,
                                     progress=progress)
    except SpecError as err:
        raise LogError(f"{run.path}: the logged speed-map settings are not accepted: "
                       + "; ".join(map(str, err.problems))) from None
    except (TypeError, ValueError, KeyError) as exc:
        raise LogError(f"{run.path}: the logged speed-map settings are not accepted "
                       f"({type(exc).__name__})") from None
    replayed = {"point": np.arange(len(speeds), dtype=float), "speed_hz": result.speeds_hz,
                "harmonic_set": result.set_index, "stable": result.stable,
                "max_multiplier": result.max_multiplier,
                **{f"{d}.rms": result.rms[:, j] for j, d in enumerate(dofs)}}
    replayed = np.column_stack([replayed[f] for f in data.field_names])
    comparisons = [compare_arrays(TOPIC_SPEED_MAP_POINTS, data.field_names, data.values,
                                  replayed)]
    if has_tracks:
        logged = run.topic(TOPIC_SPEED_MAP_ORDER_TRACKS)
        replayed = np.column_stack([np.arange(len(speeds), dtype=float), result.speeds_hz,
                                    result.order_rms.reshape(len(speeds), -1)])
        m = len(logged)                  # all of them, but in a salvaged log
        comparisons.append(compare_arrays(TOPIC_SPEED_MAP_ORDER_TRACKS, logged.field_names,
                                          logged.values, replayed[:m]))
    return len(speeds), comparisons


def _converged_family(run: Run, converged):
    """The :class:`~gearbox.solve.converged.ConvergedSets` a speed-map log names."""
    from ..solve.converged import ConvergedSets
    from ..solve.harmonic_sets import HarmonicSet
    if not isinstance(converged, dict) or not isinstance(converged.get("sets"), list):
        raise LogError(f"{run.path}: solver_settings.converged_sets must be an object with "
                       "a list of sets")
    sets = [tuple(check_harmonics(run, h, f"solver_settings.converged_sets.sets[{i}]"))
            for i, h in enumerate(converged["sets"])]
    labels = converged.get("labels", [])
    if not isinstance(labels, list) or not all(isinstance(x, str) for x in labels):
        raise LogError(f"{run.path}: solver_settings.converged_sets.labels must be a list of "
                       "strings")
    try:
        return ConvergedSets(tuple(HarmonicSet.from_orders(h) for h in sets),
                             converged.get("tolerance"), tuple(labels))
    except SpecError as err:
        raise LogError(f"{run.path}: solver_settings.converged_sets is not accepted: "
                       + "; ".join(map(str, err.problems))) from None


def replay_run(run: Run, progress=None) -> ReplayReport:
    """Replay a loaded :class:`~gearbox.io.run_read.Run` (see :func:`replay`)."""
    from ..core.version import VERSION

    with tempfile.TemporaryDirectory(prefix="gearbox-replay-") as tmp:
        system = _build_system(run, tmp)
        if run.kind in ("transient", "fmu"):
            points, comparisons = _replay_transient(run, system, progress)
        elif run.kind == "steady_state":
            points, comparisons = _replay_steady_state(run, system)
            if progress is not None:
                progress(1, 1)
        else:
            points, comparisons = _replay_speed_map(run, system, progress)
    return ReplayReport(run.path, run.kind, run.status, points, tuple(comparisons),
                        max(c.max_abs for c in comparisons), max(c.max_rel for c in comparisons),
                        all(c.bit_identical for c in comparisons), run.version, VERSION,
                        platform_differences(run.run_metadata))


def platform_differences(run_metadata: dict) -> tuple | None:
    """Names of the numeric-platform fields that differ from this process's (see
    :class:`ReplayReport`); None when the log records no platform or an unreadable one."""
    from ..core.version import numeric_platform

    try:
        logged = json.loads(run_metadata["numeric_platform"])
    except (KeyError, TypeError, ValueError):
        return None
    if not isinstance(logged, dict):
        return None
    here = numeric_platform()
    return tuple(sorted(k for k in set(logged) | set(here) if logged.get(k) != here.get(k)))


def replay(path, progress=None) -> ReplayReport:
    """Rebuild the model from a log, re-drive (or recompute) it and compare with the log.

    ``progress(done, total)``, when given, is called as the replay goes: after blocks of
    communication points of a time integration, after each chunk of speeds of a speed map,
    once for a steady state.

    Raises
    ------
    LogError
        A truncated log (salvage it first with ``gearbox log recover``), a foreign MCAP, an
        altered description, an unknown kind, missing settings, or settings this gearbox
        cannot rebuild.
    SolverError
        The replayed stepper failed where the logged run went on.
    """
    return replay_run(load_run(path), progress)
