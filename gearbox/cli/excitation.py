"""Sub-command ``excitation``: the mesh functions Gamma(theta), h(theta), e(theta) of every
mesh and the spectrum of the static transmission error (docs/excitation.md).

Registered by :mod:`gearbox.cli.main`. The functions are those the solvers use (built by
:func:`gearbox.model.settings.mesh_functions_of`, a paper case with ``--case``).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .arguments import add_paper_case_arguments


def mesh_order_per_rev(tx) -> dict:
    """Mesh order (events per reference-gear revolution) and gear i's speed ratio per mesh."""
    from ..model.assembly import mesh_base_orders
    from ..model.kinematics import speed_ratios
    base, ratios = mesh_base_orders(tx), speed_ratios(tx)
    return {m.name: (base[m.name]["mesh"] / base[m.name]["period_revs"],
                     abs(float(ratios[m.gears[0]]))) for m in tx.meshes}


def cmd_excitation(args) -> int:
    from ..io.description_file import description_text, parse_text
    from ..model.settings import ModelSettings, mesh_functions_of
    from .progress import check_output_paths

    check_output_paths(json=args.json, csv=args.csv, plot=args.plot)
    text, label = description_text(args.spec)
    tx = parse_text(text, label)
    base_dir = None if label.startswith("embedded:") else str(Path(label).resolve().parent)
    settings = ModelSettings(case=args.case, n_mesh_harmonics=args.case_mesh_harmonics,
                             n_shaft_harmonics=args.case_shaft_harmonics,
                             stiffness_variation=args.stiffness_variation)
    functions = mesh_functions_of(tx, settings, base_dir=base_dir)
    orders = mesh_order_per_rev(tx)
    out = {}
    for name, (G, h, e) in functions.items():
        f_mesh, ratio_i = orders[name]
        k = e.orders
        amp = np.where(k == 0, 1.0, 2.0) * np.abs(e.coefficients)
        per_rev = k / e.period_revs
        top = [j for j in np.argsort(-amp * (k > 0))[:args.top] if k[j] > 0 and amp[j] > 0]
        ths = np.linspace(0.0, 2 * np.pi * e.period_revs, 20 * max(1, int(k.max(initial=1))) + 1)
        ev = e(ths)
        print(f"{name}: mesh order {f_mesh:g} per reference revolution; contact length mean "
              f"{G.mean * 1e3:.4g} mm (peak-to-peak {np.ptp(G(ths)) * 1e3:.4g} mm), offset mean "
              f"{h.mean * 1e3:.4g} mm, STE mean {e.mean * 1e6:.4g} um, peak-to-peak "
              f"{np.ptp(ev) * 1e6:.4g} um")
        if top:
            print(f"  {'order/ref rev':>14} {'order/mesh':>11} {'STE amplitude [um]':>19}")
            for j in sorted(top, key=lambda j: k[j]):
                print(f"  {per_rev[j]:>14.5g} {per_rev[j] / f_mesh:>11.4g} {amp[j] * 1e6:>19.4g}")
        out[name] = {"mesh_order_per_rev": f_mesh, "period_revs": e.period_revs,
                     "ste_spectrum": {"order_per_rev": per_rev.tolist(),
                                      "amplitude_m": amp.tolist()},
                     "contact_length_mean_m": G.mean, "offset_mean_m": h.mean,
                     "ste_mean_m": e.mean}
    if args.json:
        Path(args.json).write_text(json.dumps({"description": label, "case": args.case,
                                               "meshes": out}, indent=1))
        print(f"written {args.json}")
    if args.csv:
        _write_csv(args.csv, functions, orders, args.points)
        print(f"written {args.csv}")
    if args.plot:
        from ..plot.results import plot_excitation
        plot_excitation(functions, {n: o[0] for n, o in orders.items()}, Path(args.plot),
                        title=f"{label}" + (f", case {args.case}" if args.case else ""))
        print(f"written {args.plot}")
    return 0


def _write_csv(path, functions, orders, points) -> None:
    """One row per sample of one mesh cycle-resolved period: angle [deg of the reference
    gear], then Gamma [m], h [m], e [m] of each mesh."""
    N = next(iter(functions.values()))[0].period_revs
    kmax = max(int(max(f.orders.max(initial=0) for f in fs)) for fs in functions.values())
    n = max(int(points), 8 * max(kmax, 1))
    theta = np.arange(n) * 2 * np.pi * N / n
    cols = ["reference angle [deg]"]
    data = [np.degrees(theta)]
    for name, (G, h, e) in functions.items():
        cols += [f"{name}.contact_length [m]", f"{name}.offset [m]", f"{name}.ste [m]"]
        data += [G(theta), h(theta), e(theta)]
    np.savetxt(path, np.column_stack(data), delimiter=",", header=",".join(cols), comments="",
               fmt="%.15g")


def register(sub) -> None:
    p = sub.add_parser("excitation", help="mesh functions Gamma, h, e of every mesh and the "
                       "STE spectrum (plot, CSV, JSON)")
    p.add_argument("spec", help="TOML file or embedded name (config1, config2, config3)")
    p.add_argument("--case", choices=("I", "II", "III", "IV"),
                   help="the paper's Table 5 excitation case instead of the description's own")
    add_paper_case_arguments(p)
    p.add_argument("--top", type=int, default=10, help="STE harmonics listed (largest)")
    p.add_argument("--points", type=int, default=4096,
                   help="least samples over the common period in the CSV")
    p.add_argument("--plot", help="write a PNG")
    p.add_argument("--csv", help="write the functions over the common period as CSV")
    p.add_argument("--json", help="write the STE spectrum and means as JSON")
    p.set_defaults(func=cmd_excitation)
