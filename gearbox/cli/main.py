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

from ..core.errors import GearboxError, SolverError, SpecError
from ..core.threads import limited_blas_threads


def _load(source):
    from ..io.description_file import load
    return load(source)


# --- commands ---------------------------------------------------------------------------------
def cmd_check(args) -> int:
    from ..model.kinematics import layout, speed_ratios
    tx = _load(args.spec)
    print(f"{args.spec}: ok ({len(tx.gears)} gears, {len(tx.shafts)} shafts, "
          f"{len(tx.meshes)} meshes, {6 * len(tx.gears)} DOF)")
    centres, ratios = layout(tx), speed_ratios(tx)
    for g in tx.gears:
        x, y = centres[g.name]
        print(f"  {g.name}: centre ({x * 1e3:.3f}, {y * 1e3:.3f}) mm, speed ratio "
              f"{ratios[g.name]} (reference {tx.reference})")
    return 0


def cmd_modes(args) -> int:
    from ..solve.modes import format_table, modal_analysis
    result = modal_analysis(_load(args.spec))
    if args.json:
        print(json.dumps(result.as_dict(), indent=1))
    else:
        print(format_table(result))
    return 0


def cmd_paper(args) -> int:
    """Main job on the embedded default: the paper's tables, Fig. 5 and the plots."""
    from ..reports import paper as paper_report
    out = Path(args.out)
    paper_report.run(out, quick=args.quick)
    return 0


def cmd_demo(args) -> int:
    """The README's main job, end to end on the embedded default (configuration 1)."""
    from ..reports import demo
    demo.run(Path(args.out), quick=args.quick)
    return 0



def _register_core(sub):
    p = sub.add_parser("check", help="validate a transmission description")
    p.add_argument("spec", help="TOML file or embedded name (config1, config2, config3)")
    p.set_defaults(func=cmd_check)
    p = sub.add_parser("modes", help="natural frequencies and mode types (eq. 30)")
    p.add_argument("spec", help="TOML file or embedded name (config1, config2, config3)")
    p.add_argument("--json", action="store_true", help="print a JSON object")
    p.set_defaults(func=cmd_modes)
    p = sub.add_parser("paper", help="reproduce the paper's tables and figures into a folder")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.add_argument("--quick", action="store_true", help="fewer speed-map points")
    p.set_defaults(func=cmd_paper)
    p = sub.add_parser("demo", help="main job end to end on the embedded default (config1)")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.add_argument("--quick", action="store_true", help="fewer points, shorter runs")
    p.set_defaults(func=cmd_demo)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gearbox", description=__doc__.splitlines()[0])
    from ..core.version import VERSION
    parser.add_argument("--version", action="version", version=f"gearbox {VERSION}")
    sub = parser.add_subparsers(dest="command", required=True)
    _register_core(sub)
    # sub-commands defined next to the features they drive (steady states and maps, logs)
    from . import log, response
    response.register(sub)
    log.register(sub)
    return parser


def print_problems(prefix: str, err: SpecError) -> None:
    """Every problem of a SpecError on stderr, one per line (path, rule, value)."""
    print(f"{prefix}: invalid input, {len(err.problems)} problem(s):", file=sys.stderr)
    for p in err.problems:
        print(f"  {p}", file=sys.stderr)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with limited_blas_threads():     # small-matrix numerics: one BLAS thread (docs/forced_response.md)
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
