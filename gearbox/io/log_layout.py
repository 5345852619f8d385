"""The names of the run-log layout that every writer shares: fields, attachments, metadata.

The layout itself (topics, fields, metadata and attachments of each kind of run) is described
in :mod:`gearbox.io.runlog`, which writes steady states and speed maps and re-exports these
names; :mod:`gearbox.io.transient_log` writes time integrations with them, and
:mod:`gearbox.io.replay` reads with them.
"""
from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path

import numpy as np

from ..core.errors import Problem, SpecError
from ..model.settings import ModelSettings
from .run_read import KINDS

__all__ = ["STE_MODES", "STATE_ATTACHMENT", "STATS_FIELDS", "input_fields", "output_fields",
           "state_fields", "settings_json", "referenced_files", "run_metadata"]

STE_MODES = ("add", "replace")                # encoded as their index in /gear/inputs
STATE_ATTACHMENT = "stepper_state.bin"
STATS_FIELDS = ("t", "steps", "rhs_evaluations", "rejected_steps", "interval_wall_time_s",
                "wall_time_s")


def input_fields(gear_names, mesh_names) -> list[str]:
    return (["t", "speed_hz", "speed_hz_end"] + [f"{g}.torque" for g in gear_names]
            + [f"{m}.ste" for m in mesh_names] + ["ste_mode"])


def output_fields(dof_names, mesh_names) -> list[str]:
    return (["t", "theta", "speed_hz"] + list(dof_names)
            + [f"{m}.{k}" for m in mesh_names for k in ("dte", "force")])


def state_fields(dof_names) -> list[str]:
    return ["t"] + list(dof_names) + [f"{d}_dot" for d in dof_names]


def settings_json(value) -> str:
    """JSON text of settings; numpy values become Python numbers, inf stays exact."""
    def plain(v):
        if isinstance(v, dict):
            return {str(k): plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple, np.ndarray)):
            return [plain(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
        if isinstance(v, np.generic):
            return v.item()
        return v
    return json.dumps(plain(value), sort_keys=True)


def referenced_files(text: str, base_dir) -> dict:
    """Excitation tables a description reads by relative ``file`` path, as attachments."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return {}
    found = {}

    def walk(node):
        if isinstance(node, dict):
            f = node.get("file")
            if isinstance(f, str) and not os.path.isabs(f):
                found[f] = None
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)
    walk(data.get("meshes", []))
    out = {}
    for name in found:
        path = Path(base_dir or ".") / name
        try:
            out[name] = ("text/csv", path.read_bytes())
        except OSError:
            pass  # the model build reports the missing file with its field path
    return out


def run_metadata(kind, description_label, model_settings, solver_settings, names, extra):
    """The ``run`` metadata every kind of log shares: label, model and solver settings (JSON),
    the name lists ``names`` (JSON lists) and the caller's ``extra`` keys (never one of these)."""
    if kind not in KINDS:
        raise SpecError([Problem("kind", f"must be one of {list(KINDS)}", kind)])
    if not isinstance(model_settings, ModelSettings):
        raise SpecError([Problem("model_settings", "must be a ModelSettings",
                                 type(model_settings).__name__)])
    meta = {"description_label": str(description_label),
            "model_settings": settings_json(model_settings.as_dict()),
            "solver_settings": settings_json(solver_settings)}
    for key, value in names.items():
        meta[key] = settings_json(list(value))
    for key, value in (extra or {}).items():
        if key in meta:
            raise SpecError([Problem(f"metadata.{key}", "is set by the run log", value)])
        meta[key] = value
    return meta
