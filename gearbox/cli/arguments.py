"""Bounds of the command-line arguments, checked before any work starts.

Every bad argument is a :class:`~gearbox.core.errors.Problem` naming the flag (``--from``, not an
internal parameter), the rule and the value, so ``gearbox`` exits with status 2 before it loads
a description or solves anything. The bounds also bound the work: no argument can make a
command run for hours or allocate gigabytes without saying so.
"""
from __future__ import annotations

from ..core.errors import Problem
from ..core.fields import is_finite_number

MAX_SPEED_HZ = 1e5            # reference-gear speed (6 million rpm)
MAX_MAP_POINTS = 100_000      # speeds of one speed map
MAX_TIME_POINTS = 65_536      # time points per period (response --points)
MAX_HARMONICS = 50            # --mesh-harmonics, --shaft-harmonics and the case harmonics
MAX_HARMONIC_ORDERS = 2000    # (n_m + 1)(2 n_s + 1)^2, the size of the harmonic set of a pair
MAX_TOP = 10_000
MAX_PERIODS = 1000
MAX_DURATION_S = 1e4
MAX_STEPS = 10_000_000        # communication points of one simulate run
MAX_REVOLUTIONS = 100_000     # reference-gear revolutions of one simulate run


def add_gyroscopic_argument(p) -> None:
    """``--gyroscopic on|off`` (default: the model's own choice, ModelSettings.gyroscopic)."""
    p.add_argument("--gyroscopic", choices=("on", "off"),
                   help="the gyroscopic term of the spinning gears and shafts in the equations "
                        "of motion (default: on for trains with timoshenko shafts, off for the "
                        "massless readings, as the paper)")


def gyroscopic_setting(args):
    """ModelSettings.gyroscopic from ``--gyroscopic`` (None: the default rule)."""
    value = getattr(args, "gyroscopic", None)
    return None if value is None else value == "on"


def add_paper_case_arguments(p) -> None:
    """The options of the paper's Table 5 excitation cases (``--case``'s harmonics and
    stiffness variation), the same on every command that takes ``--case``."""
    p.add_argument("--case-mesh-harmonics", type=int, default=3,
                   help="mesh harmonics of the paper cases' excitation (default 3)")
    p.add_argument("--case-shaft-harmonics", type=int, default=4,
                   help="shaft harmonics of the paper cases' excitation (default 4)")
    p.add_argument("--stiffness-variation", type=float, default=0.4,
                   help="peak-to-peak contact-length variation of the paper cases (default 0.4)")


def add_shaft_cutoff_argument(p) -> None:
    """``--shaft-cutoff``: the Craig-Bampton cut-off of trains with "timoshenko" shafts, the
    same on every command that solves the time-varying equations."""
    from ..model.reduction import DEFAULT_CUTOFF_HZ
    p.add_argument("--shaft-cutoff", type=float, default=DEFAULT_CUTOFF_HZ, metavar="HZ",
                   help="timoshenko shafts: keep each shaft's fixed-interface modes below this "
                        f"frequency [Hz] (default {DEFAULT_CUTOFF_HZ:g}: modes below half of it "
                        "within 1e-3; 0 none, inf all)")


def _number(out, flag, v, *, lo=None, hi=None, lo_open=False, unit=""):
    u = f" [{unit}]" if unit else ""
    if v is None:
        return
    if not is_finite_number(v):
        out.append(Problem(flag, "must be a finite number" + u, v))
    elif lo is not None and (v <= lo if lo_open else v < lo):
        out.append(Problem(flag, f"must be {'>' if lo_open else '>='} {lo:g}" + u, v))
    elif hi is not None and v > hi:
        out.append(Problem(flag, f"must be <= {hi:g}" + u, v))


def _integer(out, flag, v, lo, hi):
    if v is not None and not lo <= v <= hi:
        out.append(Problem(flag, f"must be an integer in [{lo}, {hi}]", v))


_PICTURES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps", ".tif", ".tiff", ".webp")


def _file(out, flag, v, suffix=None):
    if v is None:
        return
    if not v.strip() or "\x00" in v:
        out.append(Problem(flag, "must be a file name", v))
    elif suffix and not v.lower().endswith(suffix):
        out.append(Problem(flag, "must name a " + "/".join(suffix) + " file", v))


def problems(args) -> list:
    """Problems of the parsed arguments of any command (empty when all are in bounds)."""
    out: list = []
    a = vars(args)
    if "speed_from" in a:
        # a speed map starts above standstill; a Campbell diagram may start at 0 (in its units)
        standstill = a.get("command") != "speedmap"
        hi = None if standstill else MAX_SPEED_HZ
        unit = "" if standstill else "Hz"
        _number(out, "--from", a["speed_from"], lo=0.0, lo_open=not standstill, hi=hi, unit=unit)
        _number(out, "--to", a["speed_to"], lo=0.0, lo_open=True, hi=hi, unit=unit)
        if is_finite_number(a["speed_from"]) and is_finite_number(a["speed_to"]) \
                and not a["speed_to"] > a["speed_from"]:
            out.append(Problem("--to", f"must be greater than --from ({a['speed_from']:g})",
                               a["speed_to"]))
        _integer(out, "--points", a["points"], 2, MAX_MAP_POINTS)
    elif "points" in a and a.get("command") == "response":
        _integer(out, "--points", a["points"], 4, MAX_TIME_POINTS)
    if "speed" in a:
        _number(out, "--speed", a["speed"], lo=0.0, lo_open=True, hi=MAX_SPEED_HZ, unit="Hz")
    if "damping" in a:
        _number(out, "--damping", a["damping"], lo=0.0, hi=1.0, unit="s")
    for flag, key, lo in (("--mesh-harmonics", "mesh_harmonics", 1),
                          ("--shaft-harmonics", "shaft_harmonics", 0),
                          ("--case-mesh-harmonics", "case_mesh_harmonics", 1),
                          ("--case-shaft-harmonics", "case_shaft_harmonics", 0)):
        if key in a:
            _integer(out, flag, a[key], lo, MAX_HARMONICS)
    nm, ns = a.get("mesh_harmonics"), a.get("shaft_harmonics")
    if isinstance(nm, int) and isinstance(ns, int) and nm >= 1 and ns >= 0 \
            and (nm + 1) * (2 * ns + 1) ** 2 > MAX_HARMONIC_ORDERS:
        out.append(Problem("--shaft-harmonics", f"with --mesh-harmonics {nm} gives up to "
                           f"{(nm + 1) * (2 * ns + 1) ** 2} harmonic orders; at most "
                           f"{MAX_HARMONIC_ORDERS} ((n_m + 1)(2 n_s + 1)^2)", ns))
    if "shaft_cutoff" in a:
        v = a["shaft_cutoff"]
        if not (isinstance(v, (int, float)) and v >= 0):
            out.append(Problem("--shaft-cutoff", "must be a number >= 0 [Hz] (inf keeps every "
                               "shaft mode)", v))
    if "stiffness_variation" in a:
        v = a["stiffness_variation"]
        if not (is_finite_number(v) and 0 <= v < 1):
            out.append(Problem("--stiffness-variation", "must be in [0, 1)", v))
    if "top" in a:
        _integer(out, "--top", a["top"], 1, MAX_TOP)
    if "periods" in a:
        _integer(out, "--periods", a["periods"], 1, MAX_PERIODS)
    if "dof" in a and a["dof"] is not None and not a["dof"].strip():
        out.append(Problem("--dof", "must be a DOF name such as pinion.y", a["dof"]))
    if "duration" in a:
        _number(out, "--duration", a["duration"], lo=0.0, lo_open=True, hi=MAX_DURATION_S,
                unit="s")
        _number(out, "--step", a["step"], lo=0.0, lo_open=True, hi=MAX_DURATION_S, unit="s")
        _number(out, "--flush-interval", a.get("flush_interval"), lo=0.0, lo_open=True,
                hi=3600.0, unit="s")
        d, s, f = a["duration"], a["step"], a.get("speed")
        if all(is_finite_number(x) and x > 0 for x in (d, s)):
            if s > d:
                out.append(Problem("--step", f"must be <= --duration ({d:g} s)", s))
            elif d / s > MAX_STEPS:
                out.append(Problem("--step", f"gives {d / s:.3g} communication points; at most "
                                   f"{MAX_STEPS:g} (--duration / --step)", s))
            if is_finite_number(f) and f > 0 and f * d > MAX_REVOLUTIONS:
                out.append(Problem("--duration", f"gives {f * d:.3g} revolutions of the "
                                   f"reference gear at --speed {f:g} Hz; at most "
                                   f"{MAX_REVOLUTIONS:g}", d))
    if "torque" in a and a["torque"] is not None:
        _number(out, "--torque", a["torque"], unit="N m")
        if is_finite_number(a["torque"]) and a["torque"] == 0:
            out.append(Problem("--torque", "must be non-zero (its sign picks the flanks)", 0.0))
    if "rtol" in a:
        _number(out, "--rtol", a["rtol"], lo=0.0)
    for flag, key, suffix in (("--json", "json", None), ("--csv", "csv", None),
                              ("--plot", "plot", _PICTURES), ("--log", "log", None),
                              ("--out", "out", None), ("SRC", "src", None), ("DST", "dst", None)):
        v = a.get(key)
        if isinstance(v, str):
            _file(out, flag, v, suffix)
    return out


def dof_problems(dof: str, known) -> list:
    """An unknown --dof, with the list of the known ones."""
    known = list(known)
    if dof in known:
        return []
    return [Problem("--dof", "unknown DOF (known: " + ", ".join(known) + ")", dof)]
