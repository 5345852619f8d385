"""Sub-commands for forced response: ``speedmap`` and ``response`` (paper §5-6).

Registered by :mod:`gearbox.cli.main`. Results go to stdout, and on request to JSON, CSV, PNG and
an MCAP log (:mod:`gearbox.io.runlog`).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def _settings(args):
    from ..model.settings import ModelSettings
    return ModelSettings(model=args.model if args.model != "both" else "LTV",
                         damping=args.damping, case=args.case,
                         n_mesh_harmonics=args.case_mesh_harmonics,
                         n_shaft_harmonics=args.case_shaft_harmonics,
                         stiffness_variation=args.stiffness_variation)


class _Progress:
    """A one-line progress bar on stderr (only when stderr is a terminal, or when asked)."""

    def __init__(self, label: str, enabled: bool):
        self.label, self.enabled = label, enabled

    def __call__(self, done: int, total: int):
        if not self.enabled:
            return
        width = 30
        n = int(width * done / total)
        sys.stderr.write(f"\r{self.label} [{'#' * n}{'.' * (width - n)}] {done}/{total}")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _orders_text(r) -> str:
    used = sorted({len(r.harmonic_sets[int(i)]) for i in r.set_index})
    return str(used[0]) if len(used) == 1 else f"{used[0]}-{used[-1]}"


def cmd_speedmap(args) -> int:
    from dataclasses import replace

    from ..io.description_file import description_text, parse_text
    from ..core.errors import Problem, SpecError
    from ..solve.speed_map import speed_map

    problems = []
    if not (args.speed_from > 0):
        problems.append(Problem("--from", "must be > 0 [Hz]", args.speed_from))
    if not (args.speed_to > args.speed_from):
        problems.append(Problem("--to", "must be greater than --from [Hz]", args.speed_to))
    if args.points < 2:
        problems.append(Problem("--points", "must be >= 2", args.points))
    if problems:
        raise SpecError(problems)
    text, label = description_text(args.spec)
    tx = parse_text(text, label)
    speeds = (np.geomspace(args.speed_from, args.speed_to, args.points) if args.log_spacing
              else np.linspace(args.speed_from, args.speed_to, args.points))
    base = _settings(args)
    models = ("LTI", "LTV") if args.model == "both" else (args.model,)
    results = {}
    show = args.progress or sys.stderr.isatty()
    for model in models:
        s = replace(base, model=model)
        results[model] = speed_map(tx, s, speeds, args.dof, mesh_harmonics=args.mesh_harmonics,
                                   shaft_harmonics=args.shaft_harmonics,
                                   tolerance=args.tolerance, stability=not args.no_stability,
                                   progress=_Progress(f"{model} speed map", show))
    if not np.any(results[models[-1]].rms):
        print("note: the response is zero everywhere: the description has no mesh excitation "
              "([meshes.excitation], docs/excitation.md) and no --case was given", file=sys.stderr)
    for model, r in results.items():
        unstable = r.unstable_speeds_hz
        print(f"{model}: {r.speeds_hz.size} speeds {r.speeds_hz[0]:g}-{r.speeds_hz[-1]:g} Hz, "
              f"{_orders_text(r)} harmonic orders; peak r.m.s. of {args.dof} "
              f"{np.nanmax(r.rms):.4g} at {r.speeds_hz[np.nanargmax(r.rms[:, 0])]:.4g} Hz")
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
                     else ""))
    settings = {"description": label, "model_settings": base.as_dict(),
                "mesh_harmonics": args.mesh_harmonics, "shaft_harmonics": args.shaft_harmonics,
                "tolerance": None if args.mesh_harmonics is not None
                or args.shaft_harmonics is not None else args.tolerance}
    if args.json:
        out = {"settings": settings, "maps": {m: r.as_dict() for m, r in results.items()}}
        Path(args.json).write_text(json.dumps(out, indent=1))
        print(f"written {args.json}")
    if args.csv:
        cols = ["speed_hz"] + [f"{m}.rms" for m in results] + [f"{m}.stable" for m in results] \
            + [f"{m}.max_multiplier" for m in results]
        data = np.column_stack([speeds] + [r.rms[:, 0] for r in results.values()]
                               + [r.stable for r in results.values()]
                               + [r.max_multiplier for r in results.values()])
        np.savetxt(args.csv, data, delimiter=",", header=",".join(cols), comments="")
        print(f"written {args.csv}")
    if args.plot:
        from ..plot.results import plot_speed_maps
        title = f"{label}: {args.dof}" + (f", case {args.case}" if args.case else "")
        plot_speed_maps(results, Path(args.plot), title)
        print(f"written {args.plot}")
    if args.log:
        from ..io.runlog import log_speed_map
        for model, r in results.items():
            path = Path(args.log) if len(results) == 1 else \
                Path(args.log).with_name(f"{Path(args.log).stem}_{model}.mcap")
            log_speed_map(path, r, description_text=text, model_settings=replace(base, model=model),
                          description_label=label)
            print(f"written {path}")
    return 0


def cmd_response(args) -> int:
    from ..io.description_file import description_text, parse_text
    from ..model.settings import build
    from ..solve.speed_map import steady_state

    text, label = description_text(args.spec)
    tx = parse_text(text, label)
    settings = _settings(args)
    system = build(tx, settings)
    st = steady_state(tx, settings, args.speed,
                      mesh_harmonics=4 if args.mesh_harmonics is None else args.mesh_harmonics,
                      shaft_harmonics=4 if args.shaft_harmonics is None else args.shaft_harmonics,
                      system=system)
    dof = args.dof
    print(f"{label} at {args.speed:g} Hz ({settings.model}): {len(st.harmonics)} harmonic orders, "
          f"period {st.period_revs} revolutions; eq. 37 residual {st.residual_norm:.2e}, "
          f"truncation error estimate {st.error_estimate:.2e}")
    print(f"r.m.s. of {dof}: {st.rms(dof):.6g}")
    f, amp = st.spectrum(dof)
    top = np.argsort(-amp)[:args.top]
    print(f"{'order':>10} {'f [Hz]':>10} {'amplitude':>12}")
    for k in sorted(top, key=lambda k: f[k]):
        print(f"{f[k] / args.speed:>10.4g} {f[k]:>10.2f} {amp[k]:>12.4e}")
    verify = None
    if args.verify:
        verify = _verify(system, st, dof, args)
        t, x = verify
        _, q = st.time_history(t - t[0])
        i = st.dof_names.index(dof)
        diff = np.sqrt(np.mean((x - q[i]) ** 2)) / max(st.rms(dof), 1e-300)
        print(f"time integration ({args.verify}) started on the harmonic-balance state, over "
              f"{args.periods} period(s) of the response: r.m.s. difference / r.m.s. = "
              f"{diff:.2e}")
    if args.json:
        t, q = st.time_history(points_per_period=args.points)
        out = {"description": label, "speed_hz": args.speed, "model": settings.model,
               "harmonics": st.harmonics.tolist(), "frequencies_hz": st.frequencies_hz.tolist(),
               "residual_norm": st.residual_norm, "error_estimate": st.error_estimate,
               "rms": dict(zip(st.dof_names, st.rms().tolist())),
               "spectrum": {"dof": dof, "amplitude": amp.tolist()},
               "time_s": t.tolist(), "time_history": {dof: q[st.dof_names.index(dof)].tolist()}}
        Path(args.json).write_text(json.dumps(out, indent=1))
        print(f"written {args.json}")
    if args.plot:
        from ..plot.results import plot_response
        plot_response(st, dof, Path(args.plot), verify=verify,
                      title=f"{label}: {dof} at {args.speed:g} Hz ({settings.model})")
        print(f"written {args.plot}")
    if args.log:
        from ..io.runlog import log_steady_state
        log_steady_state(args.log, st, description_text=text, model_settings=settings,
                         description_label=label,
                         function="lti_response" if settings.model == "LTI" else "solve")
        print(f"written {args.log}")
    return 0


def _verify(system, st, dof, args):
    """Time integration started on the harmonic-balance state, over whole minimal periods of
    the response, ``args.points`` samples each (so its spectrum has exact bins)."""
    from ..solve.shooting import minimal_period
    from ..transient.stepper import StepInputs
    from ..transient.methods import create_stepper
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
    i = st.dof_names.index(dof)
    x = [q0[i, 0]]
    inputs = StepInputs(args.speed)
    for t in times[:-1]:
        stp.advance(t, inputs)
        x.append(stp.q[i])
    return np.concatenate([[0.0], times[:-1]]), np.array(x)


def _common(p):
    p.add_argument("spec", help="TOML file or embedded name (config1, config2, config3)")
    p.add_argument("--dof", default="pinion.y", help="DOF name, e.g. pinion.y (default)")
    p.add_argument("--case", choices=("I", "II", "III", "IV"),
                   help="the paper's Table 5 excitation case instead of the description's own")
    p.add_argument("--damping", type=float, help="mesh damping c_d of every mesh [s]")
    p.add_argument("--mesh-harmonics", type=int, default=None,
                   help="n_m of eq. 38 (default 4; for speedmap: the paper's fixed set instead of "
                        "sets chosen for --tolerance)")
    p.add_argument("--shaft-harmonics", type=int, default=None,
                   help="n_s of eq. 38 (default 4; for speedmap as --mesh-harmonics)")
    p.add_argument("--case-mesh-harmonics", type=int, default=3,
                   help="mesh harmonics of the paper cases' excitation (default 3)")
    p.add_argument("--case-shaft-harmonics", type=int, default=4,
                   help="shaft harmonics of the paper cases' excitation (default 4)")
    p.add_argument("--stiffness-variation", type=float, default=0.4,
                   help="peak-to-peak contact-length variation of the paper cases (default 0.4)")
    p.add_argument("--json", help="write the result as JSON")
    p.add_argument("--plot", help="write a PNG")
    p.add_argument("--log", help="write an MCAP log")


def register(sub):
    p = sub.add_parser("speedmap", help="r.m.s. response against speed, LTI and/or LTV")
    _common(p)
    p.add_argument("--from", dest="speed_from", type=float, default=1.0, help="[Hz]")
    p.add_argument("--to", dest="speed_to", type=float, default=1800.0, help="[Hz]")
    p.add_argument("--points", type=int, default=2000)
    p.add_argument("--log-spacing", action="store_true", help="geometric speed spacing")
    p.add_argument("--model", default="LTV", choices=("LTV", "LTI", "both"))
    p.add_argument("--tolerance", type=float, default=1e-3,
                   help="r.m.s. waveform error per speed, relative (default 1e-3): each speed "
                        "gets the smallest paper set n_m = n_s = 2..12 that meets it")
    p.add_argument("--no-stability", action="store_true",
                   help="skip the Floquet stability flags of LTV points")
    p.add_argument("--csv", help="write speeds, r.m.s., stable flags and multipliers as CSV")
    p.add_argument("--progress", action="store_true", help="progress bar even when not a tty")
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
