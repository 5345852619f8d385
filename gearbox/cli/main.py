"""Command-line interface: ``gearbox <command> ...``.

Every user mistake (bad description, bad option, unreadable log) prints its problems and exits
with status 2, never a traceback; status 1 means a solver could not give a trustworthy answer.
Commands are thin: they parse options, call the library, and print or write results.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ..core.errors import GearboxError, SolverError, SpecError
from ..core.threads import limited_blas_threads


def _load(source):
    from ..io.description_file import load
    return load(source)


# --- commands ---------------------------------------------------------------------------------
def cmd_check(args) -> int:
    from ..model.kinematics import layout, speed_ratios
    tx = _load(args.spec)
    from ..model.rotor import build_rotor, has_shaft_nodes
    n_dof = build_rotor(tx).n_dof if has_shaft_nodes(tx) else 6 * len(tx.gears)
    reduced = ""
    if has_shaft_nodes(tx):
        from ..model.reduction import DEFAULT_CUTOFF_HZ, craig_bampton
        red = craig_bampton(tx, DEFAULT_CUTOFF_HZ)
        reduced = (f"; {red.n_dof} after the Craig-Bampton reduction of the time-varying "
                   f"solvers, shaft modes below {DEFAULT_CUTOFF_HZ:g} Hz")
    print(f"{args.spec}: ok ({len(tx.gears)} gears, {len(tx.shafts)} shafts, "
          f"{len(tx.meshes)} meshes, {n_dof} DOF{reduced})")
    centres, ratios = layout(tx), speed_ratios(tx)
    for g in tx.gears:
        x, y = centres[g.name]
        print(f"  {g.name}: centre ({x * 1e3:.3f}, {y * 1e3:.3f}) mm, speed ratio "
              f"{ratios[g.name]} (reference {tx.reference})")
    if args.torque is not None:
        from ..model.kinematics import loaded_flanks
        sense = "counterclockwise" if args.torque > 0 else "clockwise"
        print(f"  loaded flanks for a {sense} torque of {abs(args.torque):g} N m on "
              f"{tx.reference} (docs/description.md, 'Hand, flank and axial thrust'):")
        for m, (name, f) in zip(tx.meshes, loaded_flanks(tx, args.torque).items()):
            note = "" if f is None or f == m.flank else \
                f"  <- the description has flank = {m.flank:+d}" + (
                    " (pressure angle 0: both flanks are the same line)"
                    if tx.gear(m.gears[0]).pressure_angle_deg == 0 else "")
            print(f"    {name}: flank {'?' if f is None else f'{f:+d}'}{note}")
    return 0


def cmd_modes(args) -> int:
    from ..solve.modes import format_table, modal_analysis
    from .progress import check_output_paths
    check_output_paths(csv=args.csv, plot=args.plot)
    result = modal_analysis(_load(args.spec))
    f = result.frequencies_hz
    if not (np.all(np.isfinite(f)) and np.all(f >= 0)):
        raise SolverError("the eigenproblem gave non-finite or negative frequencies: "
                          f"{f[~(np.isfinite(f) & (f >= 0))][:5]} Hz")
    if args.json:
        # strict JSON: a bare NaN or Infinity is not JSON (allow_nan=False raises instead)
        print(json.dumps(result.as_dict(), indent=1, allow_nan=False))
    else:
        print(format_table(result))
    if args.csv:
        _write_shapes_csv(args.csv, result)
        print(f"written {args.csv}", file=sys.stderr if args.json else sys.stdout)
    if args.plot:
        from ..plot.results import plot_mode_shapes
        plot_mode_shapes(result, args.shape_modes, Path(args.plot))
        print(f"written {args.plot}", file=sys.stderr if args.json else sys.stdout)
    return 0


def _write_shapes_csv(path, result) -> None:
    """One row per DOF (with its unit), one column per mode: mass-normalised shapes; the two
    header rows give each mode's frequency and label."""
    unit = {False: "m/sqrt(kg)", True: "rad/sqrt(kg m^2)"}
    lines = ["dof [unit]," + ",".join(f"mode {m.index} [{m.frequency_hz:.6g} Hz]"
                                       for m in result.modes),
             "label," + ",".join(f'"{m.label}"' for m in result.modes)]
    shapes = result.shapes
    for i, d in enumerate(result.dof_names):
        lines.append(f"{d} [{unit['.theta_' in d]}]," + ",".join(repr(float(v))
                                                                 for v in shapes[i]))
    Path(path).write_text("\n".join(lines) + "\n")


def cmd_paper(args) -> int:
    """Main job on the embedded default: the paper's tables, Fig. 5 and the plots."""
    from ..reports import paper as paper_report
    from .progress import Progress
    out = Path(args.out)
    paper_report.run(out, quick=args.quick, progress=Progress.for_args("paper", args))
    return 0


def cmd_demo(args) -> int:
    """The README's main job, end to end on the embedded default (configuration 1)."""
    from ..reports import demo
    from .progress import Progress
    demo.run(Path(args.out), quick=args.quick,
             progress=Progress.for_args("demo stages", args))
    return 0



def _register_core(sub):
    p = sub.add_parser("check", help="validate a transmission description")
    p.add_argument("spec", help="TOML file or embedded name (config1, config2, config3)")
    p.add_argument("--torque", type=float,
                   help="driving torque on the reference gear [N m], + counterclockwise about "
                        "+z: print the flank each mesh loads")
    p.set_defaults(func=cmd_check)
    p = sub.add_parser("modes", help="natural frequencies and mode types (eq. 30)")
    p.add_argument("spec", help="TOML file or embedded name (config1, config2, config3)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON object (with the mode shapes by DOF name)")
    p.add_argument("--csv", help="write the mode shapes as CSV (DOFs x modes)")
    p.add_argument("--plot", help="write a PNG of the frequencies and mode shapes")
    p.add_argument("--shape-modes", type=lambda s: [int(v) for v in s.split(",")],
                   help="modes drawn by --plot, e.g. 2,3,5 (default: the first eight elastic)")
    p.set_defaults(func=cmd_modes)
    p = sub.add_parser("paper", help="reproduce the paper's tables and figures into a folder")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.add_argument("--quick", action="store_true", help="fewer points of the Fig. 5 maps")
    p.add_argument("--progress", action="store_true", help="progress bar even when not a tty")
    p.set_defaults(func=cmd_paper)
    p = sub.add_parser("demo", help="main job end to end on the embedded default (config1)")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.add_argument("--quick", action="store_true", help="fewer points, shorter runs")
    p.add_argument("--progress", action="store_true", help="progress bar even when not a tty")
    p.set_defaults(func=cmd_demo)


def build_parser() -> argparse.ArgumentParser:
    from . import arguments as a
    parser = argparse.ArgumentParser(
        prog="gearbox", description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=f"limits, checked before any work: speeds 0 < f <= {a.MAX_SPEED_HZ:g} Hz; "
               f"speedmap --points 2-{a.MAX_MAP_POINTS}; response --points 4-"
               f"{a.MAX_TIME_POINTS}, --top 1-{a.MAX_TOP}, --periods 1-{a.MAX_PERIODS};\n"
               f"harmonics 0-{a.MAX_HARMONICS} with (n_m + 1)(2 n_s + 1)^2 <= "
               f"{a.MAX_HARMONIC_ORDERS}; --damping 0-1 s; simulate --duration <= "
               f"{a.MAX_DURATION_S:g} s, <= {a.MAX_STEPS:g} steps and <= "
               f"{a.MAX_REVOLUTIONS:g} revolutions;\ndescription limits: docs/description.md "
               "and docs/excitation.md ('Limits')")
    from ..core.version import VERSION
    parser.add_argument("--version", action="version", version=f"gearbox {VERSION}")
    sub = parser.add_subparsers(dest="command", required=True)
    _register_core(sub)
    # sub-commands defined next to the features they drive
    from . import campbell, excitation, log, response, study
    for module in (response, excitation, log, campbell, study):
        module.register(sub)
    return parser


def print_problems(prefix: str, err: SpecError) -> None:
    """Every problem of a SpecError on stderr, one per line (path, rule, value)."""
    print(f"{prefix}: invalid input, {len(err.problems)} problem(s):", file=sys.stderr)
    for p in err.problems:
        print(f"  {p}", file=sys.stderr)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"warning: {message}", file=sys.stderr)


def main(argv=None) -> int:
    import warnings
    warnings.showwarning = _show_warning      # one plain line per warning, no source line
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        from .arguments import problems
        bad = problems(args)
        if bad:
            raise SpecError(bad)
        with limited_blas_threads():     # small-matrix numerics: one BLAS thread
            return int(args.func(args) or 0)
    except SpecError as err:
        print_problems(f"gearbox {args.command}", err)
        return 2
    except SolverError as err:
        print(f"gearbox {args.command}: {err}", file=sys.stderr)
        return 1
    except GearboxError as err:
        print(f"gearbox {args.command}: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # e.g. `gearbox log info LOG | head`: the reader left; not an error of ours
        sys.stderr.close()
        return 0
    except OSError as err:
        # a file the user named cannot be read or written (missing folder, permissions)
        print(f"gearbox {args.command}: {err.strerror or err}: {err.filename or ''}",
              file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
