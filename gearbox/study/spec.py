"""The study description (TOML beside the transmission description) and its validation.

A study names a transmission description, the numbers of it that vary (dotted paths,
:mod:`gearbox.study.paths`), how they are sampled, what each sample computes and which scalar
results are kept (docs/study.md). It is validated whole: every problem is collected with its
path, rule and value before anything runs, and the base description at the ends of each
parameter's range is put through gearbox's own loader, so an impossible bound is reported
with the description's field path.
"""
from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import Problem, SpecError
from ..model.assembly import dof_names
from ..model.validation import transmission_from_dict
from . import paths

METHODS = ("grid", "random", "lhs")
DISTRIBUTIONS = ("uniform", "normal", "truncnorm")
MODELS = ("LTV", "LTI")
CASES = ("I", "II", "III", "IV")
TOP_KEYS = {"name", "description", "sampling", "parameters", "compute", "keep", "execution"}


@dataclass(frozen=True)
class Parameter:
    """One varied number: its path, the values (grid) or distribution (random, LHS), and the
    further paths set from it (``linked``: value times factor, e.g. the mating helix angle)."""

    path: str
    keys: tuple
    values: tuple | None = None
    distribution: str | None = None
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None
    linked: tuple = ()          # ((path, keys, factor), ...)

    def assignments(self, value: float) -> dict:
        """{parsed path: value} of this parameter and its linked paths."""
        out = {self.keys: value}
        for _, keys, factor in self.linked:
            out[keys] = value * factor
        return out


@dataclass(frozen=True)
class Study:
    """A validated study. ``text`` is the study file verbatim, ``base`` the parsed description
    dict, ``description_text`` its TOML text (both recorded with the results)."""

    name: str
    text: str
    source: str
    description_label: str
    description_text: str
    base: dict
    method: str
    samples: int | None
    seed: int
    parameters: tuple
    model: str
    case: str | None
    damping: float | None
    mesh_harmonics: int
    shaft_harmonics: int
    speed_map: dict | None
    steady_states: dict | None
    keep: dict
    batch_size: int | None
    campbell: dict | None = None

    @property
    def sha256(self) -> str:
        """Identity of the study: its own text and the description's text."""
        h = hashlib.sha256(self.text.encode())
        h.update(b"\0" + self.description_text.encode())
        return h.hexdigest()

    @property
    def input_columns(self) -> tuple:
        return tuple(p.path for p in self.parameters)

    def result_columns(self) -> tuple:
        """Names of the kept results, in order: (name, arrow type "float64" or "string")."""
        cols = []
        if self.keep["frequencies"]:
            cols += [(f"f{k + 1}_hz", "float64") for k in range(self.keep["frequencies"])]
        if self.speed_map is not None:
            if self.keep["peak_rms"]:
                for d in self.speed_map["dofs"]:
                    cols += [(f"peak_rms:{d}", "float64"), (f"peak_speed_hz:{d}", "float64")]
            if self.keep["unstable"] and self.speed_map["stability"]:
                cols += [("unstable_points", "float64"), ("first_unstable_hz", "float64"),
                         ("max_multiplier", "float64"), ("unstable_ranges", "string")]
        if self.campbell is not None:
            cols += [("crossings", "float64"), ("first_crossing_rpm", "float64"),
                     ("first_crossing", "string")]
            cols += [(f"f{k + 1}_hz@{self.campbell['to']:g}rpm", "float64")
                     for k in range(self.campbell["modes"])]
        if self.steady_states is not None and self.keep["rms_at"]:
            for s in self.steady_states["speeds"]:
                cols += [(f"rms@{s:g}Hz:{d}", "float64") for d in self.steady_states["dofs"]]
        return tuple(cols)

    def as_json(self) -> str:
        return json.dumps({"name": self.name, "sha256": self.sha256, "method": self.method,
                           "samples": self.samples, "seed": self.seed,
                           "parameters": [p.path for p in self.parameters]})


class _Reader:
    def __init__(self):
        self.problems: list = []

    def bad(self, path, rule, value):
        self.problems.append(Problem(path, rule, value))

    def table(self, d, path, allowed):
        if not isinstance(d, dict):
            self.bad(path, "must be a table", d)
            return {}
        for k in sorted(set(d) - set(allowed)):
            self.bad(f"{path}.{k}" if path else k, "unknown key (allowed: "
                     + ", ".join(sorted(allowed)) + ")", d[k])
        return d

    def number(self, d, key, path, default=None, rule="must be a finite number",
               ok=lambda v: True):
        v = d.get(key, default)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or not ok(v):
            self.bad(f"{path}.{key}", rule, v)
            return None
        return float(v)

    def integer(self, d, key, path, default=None, minimum=0):
        v = d.get(key, default)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            self.bad(f"{path}.{key}", f"must be an integer >= {minimum}", v)
            return None
        return v

    def boolean(self, d, key, path, default):
        v = d.get(key, default)
        if not isinstance(v, bool):
            self.bad(f"{path}.{key}", "must be true or false", v)
            return default
        return v

    def choice(self, d, key, path, options, default):
        v = d.get(key, default)
        if v not in options:
            self.bad(f"{path}.{key}", "must be one of " + ", ".join(map(str, options)), v)
            return default
        return v


def _parameter(r: _Reader, d, where: str, method: str, base: dict) -> Parameter | None:
    d = r.table(d, where, {"path", "values", "range", "distribution", "low", "high", "mean",
                           "std", "linked"})
    if "path" not in d:
        r.bad(f"{where}.path", "is required (a dotted path into the description)", None)
        return None
    keys, probs = paths.check(base, d["path"], f"{where}.path")
    r.problems += probs
    values = dist = low = high = mean = std = None
    if method == "grid":
        for k in ("distribution", "low", "high", "mean", "std"):
            if k in d:
                r.bad(f"{where}.{k}", "applies to random or lhs sampling, not grid", d[k])
        if ("values" in d) == ("range" in d):
            r.bad(where, "grid needs exactly one of values = [...] or "
                  "range = { from, to, points }", sorted(d))
        elif "values" in d:
            v = d["values"]
            if not isinstance(v, list) or not v or not all(
                    not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x)
                    for x in v):
                r.bad(f"{where}.values", "must be a non-empty array of finite numbers", v)
            else:
                values = tuple(v)
        else:
            g = r.table(d["range"], f"{where}.range", {"from", "to", "points"})
            a = r.number(g, "from", f"{where}.range")
            b = r.number(g, "to", f"{where}.range")
            n = r.integer(g, "points", f"{where}.range", minimum=2)
            if any(k not in g for k in ("from", "to", "points")):
                r.bad(f"{where}.range", "needs from, to and points (>= 2)", g)
            elif None not in (a, b, n):
                values = tuple(a + (b - a) * k / (n - 1) for k in range(n))
    else:
        for k in ("values", "range"):
            if k in d:
                r.bad(f"{where}.{k}", f"applies to grid sampling, not {method}", d[k])
        dist = r.choice(d, "distribution", where, DISTRIBUTIONS, None)
        need = {"uniform": ("low", "high"), "normal": ("mean", "std"),
                "truncnorm": ("mean", "std", "low", "high")}.get(dist, ())
        for k in ("low", "high", "mean", "std"):
            if k in d and k not in need and dist is not None:
                r.bad(f"{where}.{k}", f"does not apply to distribution {dist!r} (uses "
                      + ", ".join(need) + ")", d[k])
            elif k in need and k not in d:
                r.bad(f"{where}.{k}", f"is required by distribution {dist!r}", None)
        low, high = r.number(d, "low", where), r.number(d, "high", where)
        mean = r.number(d, "mean", where)
        std = r.number(d, "std", where, rule="must be a finite number > 0", ok=lambda v: v > 0)
        if low is not None and high is not None and not high > low:
            r.bad(f"{where}.high", f"must be greater than low ({low:g})", high)
        if dist == "truncnorm" and None not in (low, high, mean) and not low <= mean <= high:
            r.bad(f"{where}.mean", "must lie within [low, high]", mean)
    linked = []
    for k, item in enumerate(d.get("linked", []) if isinstance(d.get("linked", []), list)
                             else [None]):
        lw = f"{where}.linked[{k}]"
        item = r.table(item, lw, {"path", "factor"})
        lk, probs = paths.check(base, item.get("path"), f"{lw}.path")
        r.problems += probs
        factor = r.number(item, "factor", lw, default=1.0)
        if lk is not None and factor is not None:
            linked.append((item["path"], tuple(lk), factor))
    if keys is None:
        return None
    return Parameter(d["path"], tuple(keys), values, dist, low, high, mean, std, tuple(linked))


def _probe_values(p: Parameter) -> list:
    """Values at which the description is checked before the study runs: every grid value,
    the bounds of bounded distributions, the mean of a normal one."""
    if p.values is not None:
        return list(p.values)
    if p.distribution == "normal":
        return [p.mean]
    return [v for v in (p.low, p.high) if v is not None]


def _check_description_at(r: _Reader, base: dict, parameters, where_of) -> None:
    for i, p in enumerate(parameters):
        for v in _probe_values(p):
            try:
                transmission_from_dict(paths.with_values(base, p.assignments(v)))
            except SpecError as err:
                for q in err.problems:
                    r.bad(f"{where_of(i)} = {v:g}: {q.path}", q.rule, q.value)
                break


def _compute(r: _Reader, d, dofs: tuple) -> tuple:
    d = r.table(d, "compute", {"model", "case", "damping", "mesh_harmonics", "shaft_harmonics",
                               "speed_map", "steady_states", "campbell"})
    model = r.choice(d, "model", "compute", MODELS, "LTV")
    case = r.choice(d, "case", "compute", (None,) + CASES, None)
    damping = r.number(d, "damping", "compute", rule="must be a finite number >= 0 [s]",
                       ok=lambda v: v >= 0)
    nm = r.integer(d, "mesh_harmonics", "compute", 4, minimum=1) or 4
    ns = r.integer(d, "shaft_harmonics", "compute", 4, minimum=0)
    ns = 4 if ns is None else ns

    def dof_list(t, where):
        v = t.get("dofs", [dofs[1]] if len(dofs) > 1 else list(dofs))
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, list) or not v:
            r.bad(f"{where}.dofs", "must be a non-empty array of DOF names", v)
            return ()
        for x in v:
            if x not in dofs:
                r.bad(f"{where}.dofs", "unknown DOF (known: " + ", ".join(dofs) + ")", x)
        return tuple(x for x in v if x in dofs)

    sm = ss = None
    if "speed_map" in d:
        t = r.table(d["speed_map"], "compute.speed_map",
                    {"from", "to", "points", "spacing", "dofs", "stability"})
        a = r.number(t, "from", "compute.speed_map", 1.0, "must be a finite number > 0 [Hz]",
                     lambda v: v > 0)
        b = r.number(t, "to", "compute.speed_map", 1800.0, "must be a finite number > 0 [Hz]",
                     lambda v: v > 0)
        if a is not None and b is not None and not b > a:
            r.bad("compute.speed_map.to", f"must be greater than from ({a:g} Hz)", b)
        sm = {"from": a, "to": b,
              "points": r.integer(t, "points", "compute.speed_map", 200, minimum=2),
              "spacing": r.choice(t, "spacing", "compute.speed_map", ("linear", "log"),
                                  "linear"),
              "dofs": dof_list(t, "compute.speed_map"),
              "stability": r.boolean(t, "stability", "compute.speed_map", model == "LTV")}
    if "steady_states" in d:
        t = r.table(d["steady_states"], "compute.steady_states", {"speeds", "dofs", "stability"})
        sp = t.get("speeds")
        if not isinstance(sp, list) or not sp or not all(
                not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x)
                and x > 0 for x in sp):
            r.bad("compute.steady_states.speeds", "must be a non-empty array of speeds > 0 [Hz]",
                  sp)
            sp = []
        ss = {"speeds": tuple(float(x) for x in sp), "dofs": dof_list(t, "compute.steady_states"),
              "stability": r.boolean(t, "stability", "compute.steady_states", model == "LTV")}
    cb = None
    if "campbell" in d:
        t = r.table(d["campbell"], "compute.campbell", {"from", "to", "points", "modes"})
        a = r.number(t, "from", "compute.campbell", 0.0, "must be a finite number >= 0 [rpm]",
                     lambda v: v >= 0)
        b = r.number(t, "to", "compute.campbell", None, "must be a finite number > 0 [rpm]",
                     lambda v: v > 0)
        if "to" not in t:
            r.bad("compute.campbell.to", "is required: the highest input speed [rpm]", None)
        if a is not None and b is not None and not b > a:
            r.bad("compute.campbell.to", f"must be greater than from ({a:g} rpm)", b)
        cb = {"from": a, "to": b,
              "points": r.integer(t, "points", "compute.campbell", 100, minimum=2),
              "modes": r.integer(t, "modes", "compute.campbell", 6, minimum=1)}
    return model, case, damping, nm, ns, sm, ss, cb


def parse_study(text: str, source: str = "<study>", base_dir: str | Path | None = None) -> Study:
    """Validate a study TOML text; raises SpecError listing every problem."""
    from ..io.description_file import description_text
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SpecError([Problem(source, "is not valid TOML", str(err))]) from None
    r = _Reader()
    r.table(d, "", TOP_KEYS)
    name = d.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        r.bad("name", "must be a non-empty string", name)
    desc = d.get("description")
    base, dtext, dlabel, dofs = {}, "", "", ()
    if not isinstance(desc, str) or not desc:
        r.bad("description", "is required: a description file (relative to the study file) "
              "or an embedded name (config1, config2, config3)", desc)
    else:
        p = Path(desc)
        if base_dir is not None and not p.is_absolute() and (Path(base_dir) / p).exists():
            p = Path(base_dir) / p
        try:
            dtext, dlabel = description_text(p if p.exists() else desc)
            base = tomllib.loads(dtext)
            dofs = dof_names(transmission_from_dict(base))
        except tomllib.TOMLDecodeError as err:
            r.bad("description", f"is not valid TOML ({err})", desc)
        except SpecError as err:
            for q in err.problems:
                r.bad(f"description: {q.path}", q.rule, q.value)
            base = base if dofs else {}
    s = r.table(d.get("sampling", {}), "sampling", {"method", "samples", "seed"})
    method = r.choice(s, "method", "sampling", METHODS, "grid")
    if method == "grid":
        n = None
        for k in ("samples", "seed"):
            if k in s:
                r.bad(f"sampling.{k}", "applies to random or lhs sampling (a grid has every "
                      "combination of the parameters' values)", s[k])
    else:
        n = r.integer(s, "samples", "sampling", None, minimum=1)
        if "samples" not in s:
            r.bad("sampling.samples", f"is required by method {method!r}", None)
    seed = r.integer(s, "seed", "sampling", 0, minimum=0)
    raw = d.get("parameters")
    params, where = [], {}
    if not isinstance(raw, list) or not raw:
        r.bad("parameters", "at least one [[parameters]] table is required", raw)
    elif base:
        for i, pd in enumerate(raw):
            p = _parameter(r, pd, f"parameters[{i}]", method, base)
            if p is not None:
                params.append(p)
                where[p.path] = f"parameters[{i}]"
        seen = [p.path for p in params] + [lp for p in params for lp, _, _ in p.linked]
        for x in sorted({x for x in seen if seen.count(x) > 1}):
            r.bad("parameters", "a path may vary only once", x)
        _check_description_at(r, base, params, lambda i: where[params[i].path])
    model, case, damping, nm, ns, sm, ss, cb = _compute(r, d.get("compute", {}), dofs or ("?",))
    k = r.table(d.get("keep", {}), "keep", {"peak_rms", "rms_at", "unstable", "frequencies"})
    keep = {"peak_rms": r.boolean(k, "peak_rms", "keep", True),
            "rms_at": r.boolean(k, "rms_at", "keep", True),
            "unstable": r.boolean(k, "unstable", "keep", True),
            "frequencies": r.integer(k, "frequencies", "keep", 0, minimum=0) or 0}
    if keep["frequencies"] and dofs and keep["frequencies"] > len(dofs):
        r.bad("keep.frequencies", f"must be <= the number of DOF ({len(dofs)})",
              keep["frequencies"])
    if sm is None and ss is None and cb is None and not keep["frequencies"]:
        r.bad("compute", "nothing to compute: give [compute.speed_map], "
              "[compute.steady_states], [compute.campbell] or keep.frequencies = N",
              d.get("compute"))
    e = r.table(d.get("execution", {}), "execution", {"batch_size"})
    batch = r.integer(e, "batch_size", "execution", None, minimum=1)
    if r.problems:
        raise SpecError(r.problems)
    return Study(name, text, source, dlabel, dtext, base, method, n, seed or 0, tuple(params),
                 model, case, damping, nm, ns, sm, ss, keep, batch, cb)


def load_study(path: str | Path) -> Study:
    """Read and validate a study file (its description is resolved relative to it)."""
    p = Path(path)
    if not p.is_file():
        raise SpecError([Problem("study", "no such file", str(path))])
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise SpecError([Problem("study", f"cannot read file: {err}", str(path))]) from None
    return parse_study(text, str(p), p.parent)
