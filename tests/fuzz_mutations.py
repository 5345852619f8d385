"""Mutations of the example descriptions and the check of one outcome (tests/test_fuzz.py and
benchmarks/fuzz_descriptions.py).

A case is an example description (a plain dict, as parsed TOML) with a few mutations: type
swaps, missing and unknown fields, 0 / negative / NaN / inf / 1e308 / denormal values, duplicate
names, gears on no or two shafts, a mesh of a gear with itself or of two gears on one shaft,
loops that do not close, empty arrays, long and Unicode names, excitation tables of wrong
lengths, NaN and non-monotonic angles. :func:`outcome` pushes it through load -> validate ->
build -> modes and classifies the result.
"""
from __future__ import annotations

import copy
import math
import random
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted(p for p in (ROOT / "examples").glob("*.toml"))

WEIRD = [0, -1, -1.5, 0.0, float("nan"), float("inf"), -float("inf"), 1e308, -1e308, 5e-324,
         1e-300, 1e20, 2 ** 63 - 1, 10 ** 30, True, "x", "", [], {}, [1, 2], [float("nan")] * 3,
         "ü" * 300, "na\x00me", "\u202e", 1e6, 1e9, 3, 1000, -360.0, 1e-7]


def examples() -> list:
    """(name, dict) of every example description."""
    return [(p.stem, tomllib.loads(p.read_text(encoding="utf-8"))) for p in EXAMPLES]


def _slots(node, path=()):
    """Every (container, key) of a nested dict/list."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((node, k))
            out.extend(_slots(v, path + (k,)))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append((node, i))
            out.extend(_slots(v, path + (i,)))
    return out


def _gear_names(d):
    gears = d.get("gears")
    return [g.get("name") for g in gears if isinstance(g, dict)] if isinstance(gears, list) else []


def _table(rng, teeth):
    n = rng.choice([0, 1, 3, 8, 64])
    span = 360.0 / max(int(teeth) if isinstance(teeth, int) and teeth > 0 else 27, 1)
    angle = [k * span / max(n, 1) for k in range(n)]
    ste = [1e-6 * math.cos(2 * math.pi * k / max(n, 1)) for k in range(n)]
    kind = rng.randrange(6)
    if kind == 0 and n:
        ste = ste[:-1]                                    # wrong length
    elif kind == 1 and n:
        angle[rng.randrange(n)] = float("nan")
    elif kind == 2 and n > 2:
        angle[1], angle[2] = angle[2], angle[1]            # non-monotonic
    elif kind == 3 and n:
        ste[rng.randrange(n)] = float("inf")
    elif kind == 4:
        return {"model": "table", "angle": angle, "contact_length": [-1.0] * n}
    return {"model": "table", "angle": angle, "ste": ste,
            "max_mesh_order": rng.choice([1, 10, 0, 10 ** 9, 2 ** 63 - 1])}


def mutate(d: dict, rng: random.Random, n: int | None = None) -> dict:
    """``d`` with ``n`` (default 1-3) random mutations."""
    d = copy.deepcopy(d)
    for _ in range(n if n is not None else rng.randint(1, 3)):
        op = rng.randrange(14)
        slots = _slots(d)
        gears, shafts, meshes = d.get("gears"), d.get("shafts"), d.get("meshes")
        if op <= 3 and slots:                             # value/type swap anywhere
            c, k = rng.choice(slots)
            c[k] = copy.deepcopy(rng.choice(WEIRD))
        elif op == 4 and slots:                           # missing field
            c, k = rng.choice(slots)
            if isinstance(c, dict):
                del c[k]
            else:
                c.pop(k)
        elif op == 5:                                     # unknown field
            dicts = [c[k] for c, k in slots if isinstance(c[k], dict)] + [d]
            rng.choice(dicts)["colour" + rng.choice(["", "ü", "\x01"])] = rng.choice(WEIRD)
        elif op == 6 and isinstance(gears, list) and gears:   # duplicate names
            gears.append(copy.deepcopy(rng.choice(gears)))
        elif op == 7 and isinstance(shafts, list) and shafts:  # gear on no shaft / two shafts
            s = rng.choice(shafts)
            if isinstance(s, dict) and isinstance(s.get("gears"), list) and s["gears"]:
                if rng.random() < 0.5:
                    s["gears"].pop()
                else:
                    other = rng.choice(shafts)
                    if isinstance(other, dict) and isinstance(other.get("gears"), list):
                        other["gears"].append(copy.deepcopy(s["gears"][0]))
        elif op == 8 and isinstance(meshes, list) and meshes:  # self-mesh / same-shaft mesh
            m = rng.choice(meshes)
            names = _gear_names(d)
            if isinstance(m, dict) and names:
                if rng.random() < 0.5:
                    m["gears"] = [names[0], names[0]]
                elif isinstance(shafts, list) and shafts and isinstance(shafts[0], dict):
                    seats = shafts[0].get("gears") or []
                    if isinstance(seats, list) and seats and isinstance(seats[0], dict):
                        seats.append({"gear": names[-1], "position": seats[0].get("position")})
                        m["gears"] = [seats[0].get("gear"), names[-1]]
        elif op == 9 and isinstance(meshes, list) and meshes:  # loop that does not close
            m = rng.choice(meshes)
            if isinstance(m, dict):
                m["angle_deg"] = rng.choice([m.get("angle_deg", 0) if isinstance(
                    m.get("angle_deg", 0), (int, float)) else 0]) + rng.choice([0.01, 45, 180])
                if len(meshes) >= 2 and isinstance(gears, list) and len(gears) >= 3:
                    names = _gear_names(d) or ["?"]
                    meshes.append({**copy.deepcopy(m), "gears": [names[0], names[-1]],
                                   "name": "closing"})
        elif op == 10:                                    # empty arrays
            key = rng.choice(["gears", "shafts", "meshes"])
            d[key] = []
        elif op == 11 and isinstance(gears, list) and gears:  # long / Unicode names
            g = rng.choice(gears)
            if isinstance(g, dict) and isinstance(g.get("name"), str):
                old, new = g["name"], rng.choice(["ζ" * 250, "齿轮", "a" * 5000, "é.x", " "])
                g["name"] = new
                for c, k in _slots(d):
                    if c[k] == old:
                        c[k] = new
        elif op == 12 and isinstance(meshes, list) and meshes:  # excitation tables
            m = rng.choice(meshes)
            if isinstance(m, dict):
                teeth = gears[0].get("teeth") if isinstance(gears, list) and gears and \
                    isinstance(gears[0], dict) else 27
                m["excitation"] = _table(rng, teeth)
        elif op == 13 and isinstance(meshes, list) and meshes:  # excitation models and fields
            m = rng.choice(meshes)
            if isinstance(m, dict):
                m["excitation"] = rng.choice([
                    {"model": ["table"]}, {"model": "geometrik"},
                    {"model": "geometric", "tip_relief": rng.choice(WEIRD)},
                    {"model": "geometric", "max_mesh_order": rng.choice(WEIRD)},
                    {"model": "fourier", "ste": {"terms": [{"amplitude": 1e-6,
                                                            "mesh_order": rng.choice(WEIRD)}]}},
                    {"model": "table", "file": rng.choice(["missing.csv", "a\x00b.csv", ""])},
                    {"model": "geometric", "gear_i": {"indexing": [{"shaft_order":
                                                                    rng.choice(WEIRD),
                                                                    "amplitude": 1e-6}]}}])
    return d


def outcome(d: dict, *, modes: bool = True) -> tuple[str, str]:
    """('ok' | 'spec_error' | 'traceback' | 'nonsense' | 'bad_error', detail) of one case.

    ok: a result with finite, non-negative frequencies and symmetric matrices; spec_error: a
    SpecError whose every problem has a path and a rule; everything else is a finding.
    """
    import warnings

    from gearbox.core.errors import SpecError
    from gearbox.model.settings import build
    from gearbox.model.validation import transmission_from_dict
    from gearbox.solve.modes import modal_analysis
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)     # contact_length disagreements
            tx = transmission_from_dict(d, base_dir=str(ROOT / "examples"))
        # shafts with mass (timoshenko) keep their nodes: only the modes apply to them
        if not any(sh.model == "timoshenko" for sh in tx.shafts):
            system = build(tx)
            M, K = system.M, system.mean_stiffness()
            if not (np.all(np.isfinite(M)) and np.all(np.isfinite(K))):
                return "nonsense", "non-finite matrices"
            if not (np.allclose(M, M.T, rtol=1e-12, atol=0) and
                    np.allclose(K, K.T, rtol=1e-9, atol=1e-9 * np.abs(K).max())):
                return "nonsense", "asymmetric assembly"
        if modes:
            f = modal_analysis(tx).frequencies_hz
            if not (np.all(np.isfinite(f)) and np.all(f >= 0)):
                return "nonsense", f"frequencies {f[:4]}"
        return "ok", ""
    except SpecError as err:
        if not err.problems or any(not isinstance(p.path, str) or not p.path or not p.rule
                                   for p in err.problems):
            return "bad_error", str(err)[:200]
        return "spec_error", err.problems[0].path
    except Exception as err:  # noqa: BLE001 - every other exception is a finding
        return "traceback", f"{type(err).__name__}: {str(err)[:160]}"


def timed_outcome(d: dict, **kw):
    t0 = time.perf_counter()
    kind, detail = outcome(d, **kw)
    return kind, detail, time.perf_counter() - t0


def _toml_value(v) -> str:
    import json
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) \
            else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()) \
            + "}"
    raise TypeError(type(v))


def to_toml(d: dict) -> str:
    """TOML text of a mutated description (every value inline; arrays of tables as [[...]])."""
    import json
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append((k, v))
        else:
            lines.append(f"{json.dumps(str(k))} = {_toml_value(v)}")
    for k, items in tables:
        for item in items:
            lines.append(f"\n[[{json.dumps(str(k))}]]")
            lines.extend(f"{json.dumps(str(a))} = {_toml_value(b)}" for a, b in item.items())
    return "\n".join(lines) + "\n"
