"""Sub-commands for run logs: ``log info|recover|plot``, ``replay`` and ``simulate``.

Registered by :mod:`gearbox.cli`. Every unreadable, foreign, truncated or altered log raises
:class:`~gearbox.errors.LogError`, which the CLI prints (exit status 2, no traceback).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path


def cmd_log_info(args) -> int:
    from .logfile import format_info, log_info
    info = log_info(args.log)
    if args.json:
        print(json.dumps(info, indent=1, default=str))
    else:
        print(format_info(info))
    return 0


def cmd_log_recover(args) -> int:
    from .logfile import recover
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
    from .log_plots import plot_run
    from .runlog import load_run
    out = Path(args.out) if args.out else Path(args.log).with_suffix("")
    for path in plot_run(load_run(args.log), out):
        print(path)
    return 0


def cmd_replay(args) -> int:
    from .replay import replay
    report = replay(args.log)
    print(report.format())
    if report.within(args.rtol):
        return 0
    print(f"gearbox replay: the largest relative difference {report.max_rel:.3e} exceeds "
          f"--rtol {args.rtol:g}", file=sys.stderr)
    return 1


def cmd_simulate(args) -> int:
    from .description_io import description_text
    from .model import ModelSettings
    from .runlog import simulate

    text, label = description_text(args.spec)
    base_dir = None if label.startswith("embedded:") else str(Path(label).resolve().parent)
    settings = ModelSettings(model=args.model, damping=args.damping, case=args.case)
    summary = simulate(args.log, text, speed_hz=args.speed, duration_s=args.duration,
                       step_s=args.step, method=args.method, model_settings=settings,
                       description_label=label, base_dir=base_dir,
                       flush_interval_s=args.flush_interval)
    final = summary.final
    dte = ", ".join(f"{v:.4e}" for v in final.transmission_error)
    print(f"{summary.path}: {summary.points} communication points to t = {summary.t_end:g} s "
          f"in {summary.wall_time_s:.2f} s wall; final DTE [m]: {dte}")
    return 0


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
    q = logsub.add_parser("plot", help="time histories, spectra or speed maps as PNG")
    q.add_argument("log", help="MCAP log")
    q.add_argument("--out", help="output folder (default: the log's name without .mcap)")
    q.set_defaults(func=cmd_log_plot)

    p = sub.add_parser("replay", help="rebuild the model from a log, re-drive it, compare")
    p.add_argument("log", help="MCAP log of a gearbox run")
    p.add_argument("--rtol", type=float, default=1e-9,
                   help="largest relative difference accepted (default 1e-9; the same version "
                        "is expected to be bit-identical)")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("simulate", help="logged time integration at constant speed from rest")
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
    p.add_argument("--log", required=True, help="MCAP log to write")
    p.add_argument("--flush-interval", type=float, default=1.0,
                   help="largest wall time between flushes of the log [s] (default 1)")
    p.set_defaults(func=cmd_simulate)
