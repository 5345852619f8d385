"""Reading a gearbox run log of any kind: settings, description and columnar data.

:func:`load_run` reads a finished log (:func:`gearbox.io.log_reader.read_log`), checks that this
gearbox can interpret it (kind, model and solver settings, attached description) and returns
a :class:`Run`; the layout of each kind of log is described in :mod:`gearbox.io.runlog`, which
writes them (:class:`Run` and :func:`load_run` are re-exported by :mod:`gearbox`).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import LogError
from ..model.settings import ModelSettings
from .log_reader import TopicData, read_log
from .recorder import (TOPIC_SPEED_MAP_ORDER_TRACKS, TOPIC_SPEED_MAP_POINTS,
                       TOPIC_STEADY_STATE_HARMONICS)

__all__ = ["KINDS", "Run", "load_run", "order_track_fields", "logged_tracked_orders",
           "MAX_TRACKED_ORDERS"]

KINDS = ("transient", "steady_state", "speed_map", "fmu")


def order_track_fields(outputs, labels) -> list[str]:
    """Fields of ``/speed_map/order_tracks``: ``point``, ``speed_hz``, then
    ``<output>.<label>`` (spaces as ``_``) for every output and, within it, every order."""
    return ["point", "speed_hz"] + [f"{o}.{lab.replace(' ', '_')}" for o in outputs
                                    for lab in labels]


@dataclass(frozen=True)
class Run:
    """A logged run: settings, description and columnar data (:func:`load_run`).

    Attributes
    ----------
    path, kind, status : str
        ``status`` from the run-end record (``"recovered"`` for a salvaged log).
    version : str
        gearbox version that wrote the log.
    model_settings : ModelSettings
    solver : dict
        Solver settings (method, options, communication step, harmonics, ...).
    description : str
        The description text, verbatim (its SHA-256 checked).
    description_label, description_sha256 : str
    run_metadata, run_end : dict of str to str
    topics : dict of str to TopicData
    events : tuple of LogEvent
    attachments : dict of str to (media_type, bytes)
    """

    path: str
    kind: str
    status: str | None
    version: str
    model_settings: ModelSettings
    solver: dict
    description: str
    description_label: str
    description_sha256: str
    run_metadata: dict
    run_end: dict
    topics: dict
    events: tuple = ()
    attachments: dict = field(default_factory=dict)

    def topic(self, name: str) -> TopicData:
        """Data of a topic; LogError if the log has none."""
        try:
            return self.topics[name]
        except KeyError:
            raise LogError(f"{self.path}: no topic {name!r} in this {self.kind} log; topics: "
                           f"{sorted(self.topics)}") from None

    def columns(self, name: str) -> dict:
        """``{field: column (n_messages,)}`` of a topic."""
        data = self.topic(name)
        return {f: data.values[:, i] for i, f in enumerate(data.field_names)}

    def names(self, key: str) -> list:
        """A JSON list of the run metadata (``dof_names``, ``gear_names``, ``mesh_names``)."""
        return self.run_metadata_json(key)

    def run_metadata_json(self, key: str):
        try:
            return json.loads(self.run_metadata[key])
        except KeyError:
            raise LogError(f"{self.path}: the run metadata has no {key!r}") from None
        except (ValueError, RecursionError):
            raise LogError(f"{self.path}: run metadata {key!r} is not valid JSON") from None

    def steady_state(self):
        """The logged :class:`~gearbox.solve.harmonic_balance.SteadyState` (steady-state logs)."""
        from ..solve.harmonic_sets import SteadyState

        if self.kind != "steady_state":
            raise LogError(f"{self.path} is a {self.kind} log, not a steady state")
        data = self.topic(TOPIC_STEADY_STATE_HARMONICS)
        dofs = tuple(self.names("dof_names"))
        Q = data.values[:, 2::2].T + 1j * data.values[:, 3::2].T
        end = self.run_end
        if list(data.field_names[:2]) != ["order", "frequency_hz"] or \
                data.values.shape[1] != 2 + 2 * len(dofs):
            raise LogError(f"{self.path}: {TOPIC_STEADY_STATE_HARMONICS} does not have the "
                           "fields order, frequency_hz and re/im per DOF")
        try:
            return SteadyState(data.values[:, 0].astype(np.int64), Q,
                               float(self.solver["speed_hz"]), int(end.get("period_revs", 1)),
                               dofs, float(end.get("residual_norm", "nan")),
                               float(end.get("error_estimate", "nan")), end.get("model", "LTV"))
        except (KeyError, TypeError, ValueError) as exc:
            raise LogError(f"{self.path}: the steady-state settings or results of this log are "
                           f"not valid ({type(exc).__name__})") from None


    def speed_map(self):
        """The logged :class:`~gearbox.solve.speed_map.SpeedMapResult` (speed-map logs): speeds,
        r.m.s., harmonic sets, stability flags and, when the log has them, the order tracks
        (``order_labels``, ``order_base``, ``order_rms`` (n_speeds, n_outputs, n_orders)
        [output units], ``period_revs``, ``units``). A log written before order tracks were
        logged gives ``order_labels == ()`` and ``order_rms`` None."""
        from ..solve.speed_map import SpeedMapResult

        if self.kind != "speed_map":
            raise LogError(f"{self.path} is a {self.kind} log, not a speed map")
        solver = self.solver
        dofs, model = solver.get("dofs", []), solver.get("model", "LTV")
        sets = solver.get("harmonic_sets", [])
        if not (isinstance(dofs, list) and dofs and all(isinstance(d, str) for d in dofs)
                and isinstance(sets, list) and all(isinstance(h, list) for h in sets)
                and model in ("LTV", "LTI")):
            raise LogError(f"{self.path}: the speed-map solver settings (dofs, harmonic_sets, "
                           "model) are not valid")
        dofs = tuple(dofs)
        data = self.topic(TOPIC_SPEED_MAP_POINTS)
        tracked = logged_tracked_orders(self)
        units = solver.get("units", {})
        units = tuple(str(units.get(d, "")) for d in dofs) if isinstance(units, dict) and \
            units else ()
        period = solver.get("period_revs", 1)
        if isinstance(period, bool) or not isinstance(period, int) or period < 1:
            raise LogError(f"{self.path}: solver_settings.period_revs must be an integer >= 1")
        order_rms = None
        tracks = self.topics.get(TOPIC_SPEED_MAP_ORDER_TRACKS)
        if tracked and self.status == "recovered" and (tracks is None or len(tracks) != len(data)):
            tracked = []                 # salvaged: the tracks did not all survive
        if tracked:
            tracks = self.topic(TOPIC_SPEED_MAP_ORDER_TRACKS)
            want = order_track_fields(dofs, [lab for lab, _ in tracked])
            if list(tracks.field_names) != want or len(tracks) != len(data):
                raise LogError(f"{self.path}: {TOPIC_SPEED_MAP_ORDER_TRACKS} must have "
                               f"{len(data)} messages of the fields {want[:4]}..., it has "
                               f"{len(tracks)} of {list(tracks.field_names)[:4]}...")
            order_rms = tracks.values[:, 2:].reshape(len(data), len(dofs), len(tracked))
        return SpeedMapResult(data.column("speed_hz"),   # column(): LogError if a field is gone
                              np.column_stack([data.column(f"{d}.rms") for d in dofs]),
                              dofs, tuple(tuple(h) for h in sets), data.column("harmonic_set"),
                              data.column("stable"), data.column("max_multiplier"), model,
                              stability=_object(solver.get("stability")),
                              solver=_object(solver.get("linear_solver")), units=units,
                              order_labels=tuple(lab for lab, _ in tracked),
                              order_base=tuple(k for _, k in tracked), order_rms=order_rms,
                              period_revs=period)


def _object(value):
    return value if isinstance(value, dict) else None


def logged_tracked_orders(run) -> list:
    """``[(label, base order), ...]`` of a speed-map log's solver settings (empty for a log
    without order tracks); LogError for anything but a list of [string, integer >= 1] pairs
    with distinct labels."""
    tracked = run.solver.get("tracked_orders", [])
    ok = isinstance(tracked, list) and len(tracked) <= MAX_TRACKED_ORDERS
    out = []
    for item in tracked if ok else ():
        if not (isinstance(item, list) and len(item) == 2 and isinstance(item[0], str)
                and 0 < len(item[0]) <= 80 and isinstance(item[1], int)
                and not isinstance(item[1], bool) and 1 <= item[1] <= 10**9):
            ok = False
            break
        out.append((item[0], item[1]))
    if not ok or len({lab for lab, _ in out}) != len(out):
        raise LogError(f"{run.path}: solver_settings.tracked_orders must be a list of at most "
                       f"{MAX_TRACKED_ORDERS} [label, base order >= 1] pairs with distinct "
                       f"labels, got {str(tracked)[:60]!r}")
    return out


#: largest number of tracked orders a speed-map log may name
MAX_TRACKED_ORDERS = 1024

#: the topics of a time integration, one message per communication point each
_POINT_TOPICS = ("/gear/inputs", "/gear/outputs", "/gear/state", "/solver/stats")


def _check_points(path, kind: str, log) -> None:
    """The run's own end record against the data: a finished time integration has ``points``
    messages on each of its four topics, a steady state or speed map ``points`` on its one
    (the count is absent from a recovered log and from logs of format /1 for the latter)."""
    end = log.metadata.get("run_end", {})
    if log.status == "recovered" or "points" not in end:
        return
    try:
        points = int(end["points"])
    except ValueError:
        raise LogError(f"{path}: run_end points is not an integer: {end['points'][:20]!r}") \
            from None
    topics = _POINT_TOPICS if kind in ("transient", "fmu") else \
        (TOPIC_STEADY_STATE_HARMONICS,) if kind == "steady_state" else \
        (TOPIC_SPEED_MAP_POINTS,) + ((TOPIC_SPEED_MAP_ORDER_TRACKS,)
                                     if TOPIC_SPEED_MAP_ORDER_TRACKS in log.topics else ())
    for topic in topics:
        n = len(log.topics[topic]) if topic in log.topics else 0
        if n != points:
            raise LogError(f"{path}: {topic} holds {n} messages, the run_end record says "
                           f"{points} points; the log is incomplete or altered")


def load_run(path) -> Run:
    """Read a gearbox run log (any kind) completely.

    Raises
    ------
    LogError
        Not a finished gearbox log (see :func:`gearbox.io.log_reader.read_log`: truncated, foreign,
        altered description), an unknown kind, or missing or invalid settings.
    """
    log = read_log(path)
    run = log.run
    kind = run.get("kind")
    if kind not in KINDS:
        raise LogError(f"{path}: a log of kind {kind!r}, which this gearbox cannot interpret "
                       f"(known: {', '.join(KINDS)})")
    loaded = {}
    for key in ("model_settings", "solver_settings"):
        if key not in run:
            raise LogError(f"{path}: the run metadata has no {key!r}; the log cannot be "
                           "interpreted (written by another tool or an older gearbox?)")
        try:
            loaded[key] = json.loads(run[key])
        except (ValueError, RecursionError):
            raise LogError(f"{path}: run metadata {key!r} is not valid JSON") from None
        if not isinstance(loaded[key], dict):
            raise LogError(f"{path}: run metadata {key!r} must be a JSON object, got "
                           f"{type(loaded[key]).__name__}")
    try:
        settings = ModelSettings(**loaded["model_settings"])
    except TypeError as exc:
        raise LogError(f"{path}: model_settings do not match this gearbox ({exc})") from None
    problems = settings.problems()
    if problems:
        raise LogError(f"{path}: invalid model_settings: " + "; ".join(map(str, problems)))
    if log.description is None:
        raise LogError(f"{path}: the log has no attached description; the model cannot be "
                       "rebuilt")
    _check_points(path, kind, log)
    return Run(path=os.fspath(path), kind=kind, status=log.status,
               version=run.get("gearbox_version", "?"), model_settings=settings,
               solver=loaded["solver_settings"], description=log.description,
               description_label=run.get("description_label", ""),
               description_sha256=run.get("description_sha256", ""), run_metadata=dict(run),
               run_end=dict(log.metadata.get("run_end", {})), topics=log.topics,
               events=log.events, attachments=log.attachments)
