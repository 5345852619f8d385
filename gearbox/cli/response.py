"""Sub-commands for forced response: ``speedmap`` and ``response`` (paper §5-6).

Registered by :mod:`gearbox.cli.main`. Results go to stdout, and on request to JSON, CSV, PNG and
an MCAP log (:mod:`gearbox.io.runlog`).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from .arguments import (add_gyroscopic_argument, add_paper_case_arguments,
                        add_shaft_cutoff_argument, gyroscopic_setting)


def _settings(args):
    from ..model.settings import ModelSettings
    return ModelSettings(model=args.model if args.model != "both" else "LTV",
                         damping=args.damping, case=args.case,
                         gyroscopic=gyroscopic_setting(args),
                         n_mesh_harmonics=args.case_mesh_harmonics,
                         n_shaft_harmonics=args.case_shaft_harmonics,
                         stiffness_variation=args.stiffness_variation,
                         shaft_cutoff_hz=args.shaft_cutoff)


def _dof(args, tx) -> str:
    """--dof, by default the reference gear's y; an unknown one is reported before solving."""
    from ..core.errors import SpecError
    from ..model.assembly import dof_names
    from .arguments import dof_problems
    dof = args.dof or f"{tx.reference}.y"
    bad = dof_problems(dof, dof_names(tx))
    if bad:
        raise SpecError(bad)
    return dof


def output_list(args) -> list:
    """Output names of ``--out a,b,c`` (or the one ``--dof``)."""
    if args.out:
        return [n.strip() for n in args.out.split(",") if n.strip()]
    return [args.dof]


def _orders_text(r) -> str:
    used = sorted({len(r.harmonic_sets[int(i)]) for i in r.set_index})
    return str(used[0]) if len(used) == 1 else f"{used[0]}-{used[-1]}"


def _speeds(args):
    from ..core.errors import Problem, SpecError
    problems = []
    if not (args.speed_from > 0):
        problems.append(Problem("--from", "must be > 0 [Hz]", args.speed_from))
    if not (args.speed_to > args.speed_from):
        problems.append(Problem("--to", "must be greater than --from [Hz]", args.speed_to))
    if args.points < 2:
        problems.append(Problem("--points", "must be >= 2", args.points))
    if problems:
        raise SpecError(problems)
    # the map is drawn on a log speed axis: geometric spacing gives even points on it
    if args.linear_spacing:
        return np.linspace(args.speed_from, args.speed_to, args.points)
    return np.geomspace(args.speed_from, args.speed_to, args.points)


def _check_names(tx, settings, names):
    """Unknown output names are a user mistake: say so before any solve."""
    from ..model.settings import build
    from ..solve.outputs import define_outputs
    system = build(tx, settings)
    define_outputs(tx, system, names)
    return system


def cmd_speedmap(args) -> int:
    from dataclasses import replace

    from ..io.description_file import base_dir_of, description_text, parse_text
    from ..solve.speed_map import speed_map
    from .progress import Progress, check_output_paths

    check_output_paths(json=args.json, csv=args.csv, plot=args.plot, log=args.log,
                       orders_plot=args.orders_plot)
    speeds = _speeds(args)
    text, label = description_text(args.spec)
    tx = parse_text(text, label)
    args.dof = _dof(args, tx) if not args.out else (args.dof or f"{tx.reference}.y")
    names = output_list(args)
    base = _settings(args)
    system = _check_names(tx, base, names)
    models = ("LTI", "LTV") if args.model == "both" else (args.model,)
    results = {}
    for model in models:
        s = replace(base, model=model)
        results[model] = speed_map(tx, s, speeds, names, mesh_harmonics=args.mesh_harmonics,
                                   shaft_harmonics=args.shaft_harmonics,
                                   tolerance=args.tolerance, stability=not args.no_stability,
                                   progress=Progress.for_args(f"{model} speed map", args),
                                   system=system if model == base.model else None)
    if not np.any(results[models[-1]].rms):
        print("note: the response is zero everywhere: the description has no mesh excitation "
              "([meshes.excitation], docs/excitation.md) and no --case was given", file=sys.stderr)
    for model, r in results.items():
        unstable = r.unstable_speeds_hz
        gyro = ", with the gyroscopic term" if system.has_gyroscopic else ""
        print(f"{model}: {r.speeds_hz.size} speeds {r.speeds_hz[0]:g}-{r.speeds_hz[-1]:g} Hz "
              f"({r.speeds_hz[0] * 60:g}-{r.speeds_hz[-1] * 60:g} rpm), "
              f"{_orders_text(r)} harmonic orders{gyro}")
        ok = r.stable != 0.0
        for i, name in enumerate(r.dofs):
            col = np.where(ok, r.rms[:, i], np.nan)
            if not np.any(np.isfinite(col)):
                print(f"  {name}: no stable speed")
                continue
            j = int(np.nanargmax(col))
            top = ""
            if r.order_labels:
                k = int(np.argmax(r.order_rms[j, i]))
                top = (f"; largest order there {r.order_labels[k]} "
                       f"{r.order_rms[j, i, k]:.4g} {r.units[i]}")
            print(f"  {name}: peak r.m.s. {col[j]:.4g} {r.units[i]} at {r.speeds_hz[j]:.4g} Hz "
                  f"({r.speeds_hz[j] * 60:.5g} rpm){top}")
        if r.accuracy is not None:
            a = r.accuracy
            print(f"  harmonic sets chosen per speed for an r.m.s. error <= {a['tolerance']:g}: "
                  f"largest estimate {a['max_estimate']:.1e}"
                  + (f"; {a['unconverged']} speeds did not converge by the largest set"
                     if a["unconverged"] else ""))
        if r.solver and r.solver.get("iterative_solves"):
            print(f"  shaft-order stiffness: {r.solver['iterative_solves']} preconditioned "
                  f"iterative solves to a residual <= {r.solver['tolerance']:g} (largest "
                  f"{r.solver['max_relative_residual']:.1e}), {r.solver['direct_fallbacks']} LU "
                  f"fallbacks")
        if r.stability is not None:
            ranges = r.unstable_ranges()
            print(f"  parametrically unstable at {unstable.size} speeds"
                  + (": " + ", ".join(f"{a:.4g}-{b:.4g} Hz" for a, b in ranges) if ranges else "")
                  + (f"; {r.stability['approximation']}" if r.stability.get("approximation")
                     else "") + ("; drawn apart, not part of the curves" if ranges else ""))
            if r.unstable_intervals:
                res = r.stability.get("resolution")
                print("  unstable speed ranges (Floquet, edges bisected"
                      + (f" to {res:g} of the speed" if res else "") + "): "
                      + ", ".join(f"{a:.6g}-{b:.6g} Hz" for a, b in r.unstable_intervals))
        _warn_contact_loss(model, r)
    settings = {"description": label, "model_settings": base.as_dict(),
                "mesh_harmonics": args.mesh_harmonics, "shaft_harmonics": args.shaft_harmonics,
                "tolerance": None if args.mesh_harmonics is not None
                or args.shaft_harmonics is not None else args.tolerance}
    if args.json:
        out = {"settings": settings, "maps": {m: r.as_dict() for m, r in results.items()}}
        Path(args.json).write_text(json.dumps(out, indent=1))
        print(f"written {args.json}")
    if args.csv:
        _write_map_csv(args.csv, results)
        print(f"written {args.csv}")
        ranges_csv = _write_ranges_csv(args.csv, results)
        if ranges_csv is not None:
            print(f"written {ranges_csv}")
    case = f", case {args.case}" if args.case else ""
    if args.plot:
        from ..plot.results import plot_speed_maps
        plot_speed_maps(results, Path(args.plot), f"{label}{case}")
        print(f"written {args.plot}")
    if args.orders_plot:
        from ..plot.results import plot_order_tracks
        r = results[models[-1]]
        plot_order_tracks(r, Path(args.orders_plot), f"{label}{case}: order tracks ({r.model})")
        print(f"written {args.orders_plot}")
    if args.log:
        from ..io.runlog import log_speed_map
        for model, r in results.items():
            path = Path(args.log) if len(results) == 1 else \
                Path(args.log).with_name(f"{Path(args.log).stem}_{model}.mcap")
            log_speed_map(path, r, description_text=text, model_settings=replace(base, model=model),
                          description_label=label, base_dir=base_dir_of(label))
            print(f"written {path}")
    return 0


def _warn_contact_loss(model, r) -> None:
    for name, bad in r.contact_loss().items():
        print(f"warning: {model} {name}: the dynamic mesh force exceeds the static load at "
              f"{bad.size} speeds ({bad[0]:.4g}-{bad[-1]:.4g} Hz): the teeth lose contact there "
              "and the linear model does not hold", file=sys.stderr)
    for name in r.unloaded():
        print(f"note: {model} {name}: no static load in the excitation (its STE has zero mean), "
              "so contact loss is not judged", file=sys.stderr)


def _fmt(v) -> str:
    return "" if not np.isfinite(v) else repr(float(v))


def _write_map_csv(path, results) -> None:
    """Speeds [Hz, rpm], r.m.s. and order tracks of every output, stable flags (1/0, empty
    where not computed) and multipliers; units in the headers."""
    first = next(iter(results.values()))
    cols = ["speed [Hz]", "speed [rpm]"]
    data = [first.speeds_hz, 60.0 * first.speeds_hz]
    for m, r in results.items():
        for i, d in enumerate(r.dofs):
            cols.append(f"{m}.{d}.rms [{r.units[i]}]")
            data.append(r.rms[:, i])
            for k, lab in enumerate(r.order_labels):
                cols.append(f"{m}.{d}.order_rms.{lab.replace(' ', '_')} [{r.units[i]}]")
                data.append(r.order_rms[:, i, k])
    lines = [",".join(cols + [f"{m}.stable [1/0]" for m in results]
                      + [f"{m}.max_multiplier [-]" for m in results])]
    for j in range(first.speeds_hz.size):
        row = [_fmt(c[j]) for c in data]
        row += ["" if not np.isfinite(r.stable[j]) else str(int(r.stable[j]))
                for r in results.values()]
        row += [_fmt(r.max_multiplier[j]) for r in results.values()]
        lines.append(",".join(row))
    Path(path).write_text("\n".join(lines) + "\n")


def _write_ranges_csv(path, results):
    """The bisected unstable speed ranges (not on the speed grid) beside the map's CSV, as
    ``<name>_unstable_ranges.csv``: model, from, to [Hz], resolution (relative). None when no
    model has a stability scan."""
    scanned = [(m, r) for m, r in results.items() if r.stability is not None]
    if not scanned:
        return None
    out = Path(path).with_name(Path(path).stem + "_unstable_ranges.csv")
    lines = ["model,unstable from [Hz],unstable to [Hz],resolution [relative]"]
    for m, r in scanned:
        res = r.stability.get("resolution")
        lines += [f"{m},{a!r},{b!r},{'' if res is None else repr(float(res))}"
                  for a, b in r.unstable_intervals]
    out.write_text("\n".join(lines) + "\n")
    return out


def cmd_response(args) -> int:
    from ..io.description_file import base_dir_of, description_text, parse_text
    from ..model.settings import build
    from ..solve.outputs import steady_outputs
    from ..solve.speed_map import steady_state
    from .progress import check_output_paths

    check_output_paths(json=args.json, plot=args.plot, log=args.log)
    text, label = description_text(args.spec)
    tx = parse_text(text, label)
    args.dof = _dof(args, tx) if not args.out else (args.dof or f"{tx.reference}.y")
    settings = _settings(args)
    system = build(tx, settings)
    names = output_list(args)
    from ..solve.outputs import define_outputs
    define_outputs(tx, system, names)       # unknown names: an error before the solve
    st = steady_state(tx, settings, args.speed,
                      mesh_harmonics=4 if args.mesh_harmonics is None else args.mesh_harmonics,
                      shaft_harmonics=4 if args.shaft_harmonics is None else args.shaft_harmonics,
                      system=system)
    oh = steady_outputs(tx, system, st, names)
    gyro = ", gyroscopic" if system.has_gyroscopic else ""
    print(f"{label} at {args.speed:g} Hz = {args.speed * 60:g} rpm ({settings.model}{gyro}): "
          f"{len(st.harmonics)} harmonic orders, period {st.period_revs} revolutions; eq. 37 "
          f"residual {st.residual_norm:.2e}, truncation error estimate {st.error_estimate:.2e}")
    for i, name in enumerate(names):
        unit = oh.units[i]
        print(f"{name}: r.m.s. {oh.rms(name):.6g} {unit}, mean {oh.mean(name):.6g} {unit}")
        f, amp = oh.spectrum(name)
        top = [k for k in np.argsort(-amp)[:args.top] if amp[k] > 0]
        print(f"  {'order':>10} {'f [Hz]':>10} {'amplitude [' + unit + ']':>16}")
        for k in sorted(top, key=lambda k: f[k]):
            print(f"  {f[k] / args.speed:>10.4g} {f[k]:>10.2f} {amp[k]:>16.4e}")
    for name, (static, peak) in oh.contact_loss().items():
        print(f"warning: {name}: the dynamic mesh force (peak {peak:.4g} N) exceeds the static "
              f"load {static:.4g} N: the teeth lose contact and the linear model does not hold",
              file=sys.stderr)
    verify = None
    if args.verify:
        verify = _verify(system, st, tx, names, args)
        t, y = verify
        _, yh = oh.time_history(t - t[0])
        for i, name in enumerate(names):
            diff = np.sqrt(np.mean((y[i] - yh[i]) ** 2)) / max(oh.rms(name), 1e-300)
            print(f"time integration ({args.verify}) started on the harmonic-balance state, over "
                  f"{args.periods} period(s) of the response: {name} r.m.s. difference / "
                  f"r.m.s. = {diff:.2e}")
    if args.json:
        t, y = oh.time_history(points_per_period=args.points)
        out = {"description": label, "speed_hz": args.speed, "speed_rpm": 60 * args.speed,
               "model": settings.model,
               "harmonics": st.harmonics.tolist(), "frequencies_hz": st.frequencies_hz.tolist(),
               "residual_norm": st.residual_norm, "error_estimate": st.error_estimate,
               "rms": dict(zip(st.dof_names, st.rms().tolist())),
               "outputs": {n: {"unit": oh.units[i], "rms": oh.rms(n), "mean": oh.mean(n),
                               "orders": oh.orders.tolist(),
                               "amplitude": oh.spectrum(n)[1].tolist(),
                               "time_history": y[i].tolist()} for i, n in enumerate(names)},
               "output_frequencies_hz": oh.frequencies_hz.tolist(),
               "contact_loss": {k: {"static_load_n": v[0], "peak_dynamic_force_n": v[1]}
                                for k, v in oh.contact_loss().items()},
               "time_s": t.tolist()}
        Path(args.json).write_text(json.dumps(out, indent=1))
        print(f"written {args.json}")
    if args.plot:
        from ..plot.results import plot_response
        plot_response(oh, names, Path(args.plot), verify=verify,
                      title=f"{label} at {args.speed:g} Hz = {args.speed * 60:g} rpm "
                            f"({settings.model})")
        print(f"written {args.plot}")
    if args.log:
        from ..io.runlog import log_steady_state
        log_steady_state(args.log, st, description_text=text, model_settings=settings,
                         description_label=label, base_dir=base_dir_of(label),
                         function="lti_response" if settings.model == "LTI" else "solve")
        print(f"written {args.log}")
    return 0


def _verify(system, st, tx, names, args):
    """Time integration started on the harmonic-balance state, over whole minimal periods of
    the response, ``args.points`` samples each (so its spectrum has exact bins); returns
    (t [s], outputs (n_out, n_t))."""
    from ..solve.outputs import (define_outputs, derivatives_needed, evaluate_outputs,
                                 state_derivatives)
    from ..solve.shooting import minimal_period
    from ..transient.methods import create_stepper
    from ..transient.step_io import StepInputs
    from .progress import Progress
    _, q0 = st.time_history(np.array([0.0]))
    _, v0 = st.time_history(np.array([0.0]), derivative=1)
    opts = {"rtol": 1e-9} if args.verify != "fast" else {}
    stp = create_stepper(system, args.verify, q0=q0[:, 0], qdot0=v0[:, 0], **opts)
    period = minimal_period(system, args.speed)
    # enough samples that the spectrum of the integration does not alias: above twice the
    # highest harmonic of the response within one minimal period
    cycles = int(round(period * args.speed * st.harmonics.max() / st.period_revs))
    per_period = max(args.points, 4 * cycles)
    n = per_period * args.periods
    times = np.arange(1, n + 1) * period / per_period
    qs, vs = [q0[:, 0]], [v0[:, 0]]
    inputs = StepInputs(args.speed)
    bar = Progress.for_args(f"time integration ({args.verify})", args)
    for j, t in enumerate(times[:-1]):
        stp.advance(t, inputs)
        qs.append(np.array(stp.q))
        vs.append(np.array(stp.qdot))
        bar(j + 1, n - 1)
    t = np.concatenate([[0.0], times[:-1]])
    solved = system.time_averaged() if st.model == "LTI" else system
    theta, q, v = 2 * np.pi * args.speed * t, np.array(qs).T, np.array(vs).T
    outs = define_outputs(tx, solved, names)
    more = state_derivatives(solved, theta, args.speed, q, v, derivatives_needed(outs))
    y = evaluate_outputs(outs, theta, q, v, *more, speed_hz=args.speed)
    return t, y


def _common(p):
    p.add_argument("spec", help="TOML file or embedded name (config1, config2, config3)")
    p.add_argument("--dof", help="one DOF name such as pinion.y (default: the reference "
                   "gear's y); see --out for other outputs")
    p.add_argument("--out", help="outputs, comma separated: DOFs (pinion.y), <mesh>.dte, "
                   "<mesh>.force, <shaft>.bearing<k>.force_x|y|z (force into the housing)")
    p.add_argument("--progress", action="store_true", help="progress bar even when not a tty")
    p.add_argument("--case", choices=("I", "II", "III", "IV"),
                   help="the paper's Table 5 excitation case instead of the description's own")
    p.add_argument("--damping", type=float, help="mesh damping c_d of every mesh [s]")
    add_gyroscopic_argument(p)
    p.add_argument("--mesh-harmonics", type=int, default=None,
                   help="n_m of eq. 38 (default 4; for speedmap: the paper's fixed set instead of "
                        "sets chosen for --tolerance)")
    p.add_argument("--shaft-harmonics", type=int, default=None,
                   help="n_s of eq. 38 (default 4; for speedmap as --mesh-harmonics)")
    add_paper_case_arguments(p)
    add_shaft_cutoff_argument(p)
    p.add_argument("--json", help="write the result as JSON")
    p.add_argument("--plot", help="write a PNG")
    p.add_argument("--log", help="write an MCAP log")


def register(sub):
    p = sub.add_parser("speedmap", help="r.m.s. response against speed, LTI and/or LTV")
    _common(p)
    p.add_argument("--from", dest="speed_from", type=float, default=1.0, help="[Hz]")
    p.add_argument("--to", dest="speed_to", type=float, default=1800.0, help="[Hz]")
    p.add_argument("--points", type=int, default=2000)
    p.add_argument("--log-spacing", action="store_true",
                   help="geometric speed spacing (the default; kept for old scripts)")
    p.add_argument("--linear-spacing", action="store_true",
                   help="equal speed steps instead of geometric spacing")
    p.add_argument("--orders-plot", help="write a PNG of the order tracks of each output")
    p.add_argument("--model", default="LTV", choices=("LTV", "LTI", "both"))
    p.add_argument("--tolerance", type=float, default=1e-3,
                   help="r.m.s. waveform error per speed, relative (default 1e-3): each speed "
                        "gets the smallest paper set n_m = n_s = 2..12 that meets it")
    p.add_argument("--no-stability", action="store_true",
                   help="skip the Floquet stability flags of LTV points")
    p.add_argument("--csv", help="write speeds, r.m.s., order tracks, stable flags and "
                   "multipliers as CSV (units in the headers)")
    p.set_defaults(func=cmd_speedmap)
    p = sub.add_parser("response", help="one steady state: spectrum and time history")
    _common(p)
    p.add_argument("--speed", type=float, required=True, help="reference-gear speed [Hz]")
    p.add_argument("--model", default="LTV", choices=("LTV", "LTI"))
    p.add_argument("--top", type=int, default=12, help="harmonics listed (largest)")
    p.add_argument("--points", type=int, default=512,
                   help="time points per period of the response (JSON and --verify)")
    p.add_argument("--verify", choices=("rk45", "dop853", "fast"),
                   help="integrate from the harmonic-balance state and compare")
    p.add_argument("--periods", type=int, default=1, help="periods integrated by --verify")
    p.set_defaults(func=cmd_response)
