"""Sub-commands for run logs: ``log info|recover|plot``, ``replay`` and ``simulate``.

Registered by :mod:`gearbox.cli.main`. Every unreadable, foreign, truncated or altered log raises
:class:`~gearbox.core.errors.LogError`, which the CLI prints (exit status 2, no traceback).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from .arguments import add_gyroscopic_argument, add_shaft_cutoff_argument, gyroscopic_setting


def cmd_log_info(args) -> int:
    from ..io.log_salvage import format_info, log_info
    info = log_info(args.log)
    if args.json:
        print(json.dumps(info, indent=1, default=str))
    else:
        print(format_info(info))
    return 0


def cmd_log_recover(args) -> int:
    from ..io.log_salvage import recover
    r = recover(args.src, args.dst)
    end = "none" if r["end_time_ns"] is None else f"{r['end_time_ns'] * 1e-9:.9g} s"
    print(f"{args.dst}: {r['messages']:,} messages in {r['chunks']} chunk(s) salvaged, "
          f"{r['bytes_salvaged']:,} of {r['bytes_total']:,} bytes, last message at {end} "
          f"(scan stopped: {r['stopped_because']})")
    for topic, n in sorted(r["messages_per_topic"].items()):
        print(f"  {topic}: {n:,}")
    for repair in r["repairs"]:
        print(f"  repair: {repair}")
    return 0


def cmd_log_plot(args) -> int:
    from ..io.run_read import load_run
    from ..plot.logs import plot_run
    from .progress import Progress
    out = Path(args.out) if args.out else Path(args.log).with_suffix("")
    for path in plot_run(load_run(args.log), out,
                         progress=Progress.for_args("log plot (figures)", args)):
        print(path)
    return 0


def cmd_replay(args) -> int:
    from ..io.replay import replay
    from .progress import Progress
    report = replay(args.log, progress=Progress.for_args("replay", args))
    print(report.format())
    if report.within(args.rtol):
        return 0
    print(f"gearbox replay: the largest relative difference {report.max_rel:.3e} exceeds "
          f"--rtol {args.rtol:g}", file=sys.stderr)
    return 1


def cmd_simulate(args) -> int:
    from ..io.description_file import description_text, parse_text
    from ..io.runlog import simulate
    from ..model.settings import ModelSettings, build
    from .progress import Progress, check_output_paths

    check_output_paths(log=args.log)
    text, label = description_text(args.spec)
    base_dir = None if label.startswith("embedded:") else str(Path(label).resolve().parent)
    settings = ModelSettings(model=args.model, damping=args.damping, case=args.case,
                             gyroscopic=gyroscopic_setting(args),
                             shaft_cutoff_hz=args.shaft_cutoff)
    options = {}
    names = [n.strip() for n in (args.out or "").split(",") if n.strip()]
    tx = system = None
    if args.start != "rest" or names:
        tx = parse_text(text, label)
        system = build(tx, settings, base_dir=base_dir)
    if names:
        from ..solve.outputs import define_outputs
        define_outputs(tx, system, names)       # unknown names: an error before the run
    if args.start != "rest":
        from ..solve.initial_state import initial_state
        steady = None
        if args.start == "steady":
            from ..solve.speed_map import steady_state
            steady = steady_state(tx, settings, args.speed, mesh_harmonics=args.mesh_harmonics,
                                  shaft_harmonics=args.shaft_harmonics, system=system)
            print(f"start on the harmonic-balance steady state at {args.speed:g} Hz "
                  f"({len(steady.harmonics)} orders, eq. 37 residual {steady.residual_norm:.1e})")
        q0, qdot0 = initial_state(system, args.speed, args.start, steady=steady)
        options = {"q0": q0, "qdot0": qdot0}
    summary = simulate(args.log, text, speed_hz=args.speed, duration_s=args.duration,
                       step_s=args.step, method=args.method, model_settings=settings,
                       description_label=label, base_dir=base_dir,
                       flush_interval_s=args.flush_interval, options=options,
                       progress=Progress.for_args("simulate", args))
    final = summary.final
    dte = ", ".join(f"{v:.4e}" for v in final.transmission_error)
    print(f"{summary.path}: {summary.points} communication points to t = {summary.t_end:g} s "
          f"in {summary.wall_time_s:.2f} s wall (start: {args.start}); final DTE [m]: {dte}")
    if names:
        _simulated_outputs(summary.path, tx, system, names, args.speed)
    return 0


def _simulated_outputs(path, tx, system, names, speed) -> None:
    """Selected outputs of a logged run, from its displacements and velocities: r.m.s.
    about the mean, peak, and the mesh forces' contact loss (dynamic force > static load)."""
    import numpy as np

    from ..io.run_read import load_run
    from ..solve.outputs import (define_outputs, derivatives_needed, evaluate_outputs,
                                 state_derivatives)
    outs = define_outputs(tx, system, names)
    run = load_run(path)
    t, theta, q, v = _states(run, system.dof_names)
    # bearing forces of "timoshenko" shafts need q'' (and q''' with dampers) at the bearing
    # nodes (gearbox.solve.node_recovery): from the equations of motion, as the run had no
    # input but its constant speed
    more = state_derivatives(system, theta, speed, q, v, derivatives_needed(outs))
    y = evaluate_outputs(outs, theta, q, v, *more, speed_hz=speed)
    print(f"{'output':>28} {'mean':>12} {'r.m.s.':>12} {'peak |y|':>12}")
    for o, row in zip(outs, y):
        print(f"{o.name:>28} {row.mean():>12.4e} {row.std():>12.4e} {np.abs(row).max():>12.4e}"
              f" {o.unit}")
        if o.kind == "mesh_force" and o.static_load != 0:
            lost = np.sign(o.static_load) * (o.static_load + row) < 0
            if lost.any():
                print(f"warning: {o.name}: the dynamic mesh force exceeds the static load "
                      f"{abs(o.static_load):.4g} N at {int(lost.sum())} of {row.size} points "
                      f"(first at t = {t[np.argmax(lost)]:.6g} s): the teeth lose contact and the "
                      "linear model does not hold", file=sys.stderr)


def _states(run, dof_names):
    """(t, theta, q (n_dof, n_t), qdot) of a transient log's points (the state topic holds
    the displacements and velocities, the output topic the angle at the same points)."""
    import numpy as np

    from ..io.recorder import TOPIC_OUTPUTS, TOPIC_STATE
    out, state = run.columns(TOPIC_OUTPUTS), run.columns(TOPIC_STATE)
    q = np.array([state[d] for d in dof_names])
    v = np.array([state[f"{d}_dot"] for d in dof_names])
    return out["t"], out["theta"], q, v


def register(sub) -> None:
    p = sub.add_parser("log", help="inspect, salvage and plot MCAP run logs")
    logsub = p.add_subparsers(dest="log_command", required=True)
    q = logsub.add_parser("info", help="summary of a log, finished or not")
    q.add_argument("log", help="MCAP log")
    q.add_argument("--json", action="store_true", help="print a JSON object")
    q.set_defaults(func=cmd_log_info)
    q = logsub.add_parser("recover", help="salvage the complete chunks of an interrupted log")
    q.add_argument("src", help="interrupted MCAP log")
    q.add_argument("dst", help="new, finished and indexed log (never the source)")
    q.set_defaults(func=cmd_log_recover)
    q = logsub.add_parser("plot", help="time histories, spectra, speed maps and order tracks "
                          "as PNG")
    q.add_argument("log", help="MCAP log")
    q.add_argument("--out", help="output folder (default: the log's name without .mcap)")
    q.add_argument("--progress", action="store_true", help="progress bar even when not a tty")
    q.set_defaults(func=cmd_log_plot)

    p = sub.add_parser("replay", help="rebuild the model from a log, re-drive it, compare")
    p.add_argument("log", help="MCAP log of a gearbox run")
    p.add_argument("--rtol", type=float, default=1e-9,
                   help="largest relative difference accepted (default 1e-9; the same version "
                        "is expected to be bit-identical)")
    p.add_argument("--progress", action="store_true", help="progress bar even when not a tty")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("simulate", help="logged time integration at constant speed")
    p.add_argument("spec", help="TOML file or embedded name (config1, config2, config3)")
    p.add_argument("--speed", type=float, required=True, help="reference-gear speed [Hz]")
    p.add_argument("--duration", type=float, required=True, help="simulated time [s]")
    p.add_argument("--step", type=float, required=True, help="communication step [s]")
    p.add_argument("--method", default="fast", choices=("fast", "rk45", "dop853"),
                   help="time integrator (default fast)")
    p.add_argument("--case", choices=("I", "II", "III", "IV"),
                   help="the paper's Table 5 excitation case for every mesh")
    p.add_argument("--model", default="LTV", choices=("LTV", "LTI"))
    p.add_argument("--damping", type=float, help="mesh damping c_d of every mesh [s]")
    add_gyroscopic_argument(p)
    add_shaft_cutoff_argument(p)
    p.add_argument("--log", required=True, help="MCAP log to write")
    p.add_argument("--flush-interval", type=float, default=1.0,
                   help="largest wall time between flushes of the log [s] (default 1)")
    p.add_argument("--start", default="rest", choices=("rest", "static", "steady"),
                   help="initial state: at rest (default), the static deflection at theta = 0, "
                        "or the harmonic-balance steady state at the speed")
    p.add_argument("--mesh-harmonics", type=int, default=4,
                   help="n_m of eq. 38 for --start steady (default 4)")
    p.add_argument("--shaft-harmonics", type=int, default=4,
                   help="n_s of eq. 38 for --start steady (default 4)")
    p.add_argument("--out", help="outputs to summarise, comma separated (as speedmap --out)")
    p.add_argument("--progress", action="store_true", help="progress bar even when not a tty")
    p.set_defaults(func=cmd_simulate)
