"""``gearbox campbell`` and ``gearbox mode-shapes``: rotor results of a description.

Works on any description; shafts with ``model = "timoshenko"`` bring their mass, rotary and
polar inertia and their own gyroscopic terms (docs/model.md §3).
"""
from __future__ import annotations

import json
from pathlib import Path

from ..core.errors import Problem, SpecError


def _load(spec):
    from ..io.description_file import load
    return load(spec)


def _check(args):
    problems = []
    if args.speed_to <= args.speed_from:
        problems.append(Problem("--to", f"must be above --from ({args.speed_from} rpm)",
                                args.speed_to))
    if args.points < 2:
        problems.append(Problem("--points", "must be >= 2", args.points))
    if args.modes < 1:
        problems.append(Problem("--modes", "must be >= 1", args.modes))
    if args.basis is not None and args.basis < args.modes:
        problems.append(Problem("--basis", f"must be >= --modes ({args.modes})", args.basis))
    if problems:
        raise SpecError(problems)


def cmd_campbell(args) -> int:
    _check(args)
    from ..solve.campbell import campbell
    from .progress import Progress, check_output_paths
    check_output_paths(json=args.json, csv=args.csv, crossings_csv=args.crossings_csv,
                       plot=args.plot)
    tx = _load(args.spec)
    res = campbell(tx, args.speed_from, args.speed_to, args.points, n_modes=args.modes,
                   basis=args.basis, mesh_harmonics=args.mesh_harmonics,
                   progress=Progress.for_args("campbell", args))
    print(f"{tx.name}: Campbell diagram {args.speed_from:g}-{args.speed_to:g} rpm input speed, "
          f"{args.points} speeds, {res.frequencies_hz.shape[1]} modes from a basis of "
          f"{res.basis} undamped modes")
    print(f"{'mode':>4} {'f at ' + format(args.speed_from, 'g') + ' rpm':>16} "
          f"{'f at ' + format(args.speed_to, 'g') + ' rpm':>16}  whirl at top speed")
    from ..solve.campbell import whirl_label
    for k in range(res.frequencies_hz.shape[1]):
        print(f"{k + 1:>4} {res.frequencies_hz[0, k]:>13.1f} Hz {res.frequencies_hz[-1, k]:>13.1f} Hz"
              f"  {whirl_label(res.whirl[-1, k])}")
    print(f"{len(res.crossings)} crossing(s) of excitation lines "
          f"({', '.join(ln['name'] for ln in res.lines)}):")
    for c in res.crossings[:args.list]:
        print(f"  {c['speed_rpm']:10.1f} rpm  {c['frequency_hz']:9.1f} Hz  mode {c['mode']:>2} "
              f"({c['whirl']})  {c['line']} (order {c['order']:g})")
    if len(res.crossings) > args.list:
        print(f"  ... {len(res.crossings) - args.list} more (all in --json / --crossings-csv)")
    if args.json:
        Path(args.json).write_text(json.dumps(res.as_dict(), indent=1))
        print(f"wrote {args.json}")
    if args.csv:
        Path(args.csv).write_text(res.csv_text())
        print(f"wrote {args.csv}")
    if args.crossings_csv:
        Path(args.crossings_csv).write_text(res.crossings_csv_text())
        print(f"wrote {args.crossings_csv}")
    if args.plot:
        from ..plot.campbell import plot_campbell
        plot_campbell(res, args.plot)
        print(f"wrote {args.plot}")
    return 0


def _mode_list(text):
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    return out


def cmd_mode_shapes(args) -> int:
    from ..solve.mode_shapes import mode_shapes, shapes_csv_text
    from .progress import check_output_paths
    check_output_paths(json=args.json, csv=args.csv, plot=args.plot)
    try:
        picks = None if args.modes is None else _mode_list(args.modes)
    except ValueError:
        raise SpecError([Problem("--modes", "must be numbers and ranges like 1-4,7",
                                 args.modes)]) from None
    tx = _load(args.spec)
    try:
        shapes = mode_shapes(tx, picks)
    except IndexError as err:
        raise SpecError([Problem("--modes", str(err), args.modes)]) from None
    for s in shapes:
        share = ", ".join(f"{g} {v:.0%}" for g, v in s.gear_energy.items())
        print(f"mode {s.index:>3} {s.frequency_hz:10.1f} Hz  {s.kind:<19} kinetic energy in "
              f"gears: {share}")
    if args.json:
        Path(args.json).write_text(json.dumps([s.as_dict() for s in shapes], indent=1))
        print(f"wrote {args.json}")
    if args.csv:
        Path(args.csv).write_text(shapes_csv_text(shapes))
        print(f"wrote {args.csv}")
    if args.plot:
        from ..plot.campbell import plot_mode_shapes
        plot_mode_shapes(shapes, args.plot)
        print(f"wrote {args.plot}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("campbell", help="Campbell diagram: speed-dependent modes (gyroscopic) "
                       "and excitation-line crossings")
    p.add_argument("spec", help="TOML file or embedded name")
    p.add_argument("--from", dest="speed_from", type=float, default=0.0,
                   help="lowest input (reference-gear) speed [rpm] (default 0)")
    p.add_argument("--to", dest="speed_to", type=float, default=30000.0,
                   help="highest input speed [rpm] (default 30000)")
    p.add_argument("--points", type=int, default=200, help="speeds (default 200)")
    p.add_argument("--modes", type=int, default=12, help="mode branches (default 12)")
    p.add_argument("--basis", type=int, help="undamped modes in the reduction basis "
                   "(default max(3 x modes, 30))")
    p.add_argument("--mesh-harmonics", type=int, default=3, help="mesh orders 1..n (default 3)")
    p.add_argument("--list", type=int, default=20, help="crossings printed (default 20)")
    p.add_argument("--json", help="write the diagram and crossings as JSON")
    p.add_argument("--csv", help="write frequencies and whirl indices per speed as CSV")
    p.add_argument("--crossings-csv", help="write the crossings as CSV")
    p.add_argument("--plot", help="write the diagram (PNG, PDF, SVG)")
    p.add_argument("--progress", action="store_true", help="progress bar even when not a tty")
    p.set_defaults(func=cmd_campbell)
    p = sub.add_parser("mode-shapes", help="mode shapes along each shaft and gear energy shares")
    p.add_argument("spec", help="TOML file or embedded name")
    p.add_argument("--modes", help="mode numbers as `gearbox modes` prints them, e.g. 2-5,9 "
                   "(default: the first six elastic modes)")
    p.add_argument("--json", help="write the shapes as JSON")
    p.add_argument("--csv", help="write the shapes as CSV (one row per node)")
    p.add_argument("--plot", help="write a plot (PNG, PDF, SVG)")
    p.set_defaults(func=cmd_mode_shapes)
