"""Sub-command ``gearbox study``: run a parameter study, and ``gearbox study plot``.

Registered by :mod:`gearbox.cli.main`. ``gearbox study STUDY.toml --out DIR`` runs a study on
a local Dask cluster of every core (or ``--scheduler tcp://host:port``, or
``$GEARBOX_DASK_SCHEDULER``), ``--resume`` finishes an interrupted one; ``gearbox study plot
DIR`` draws every kept result (docs/study.md).
"""
from __future__ import annotations

import sys
from pathlib import Path

from ..core.errors import Problem, SpecError


def _say(msg: str) -> None:
    print(msg, file=sys.stderr)


def cmd_study(args) -> int:
    if args.study == "plot":
        return _plot(args)
    if args.folder is not None:
        raise SpecError([Problem("study", "takes one study file (or: gearbox study plot DIR)",
                                 args.folder)])
    from ..study import api
    problems = []
    if args.out is None:
        problems.append(Problem("--out", "is required: the folder of the results", None))
    if args.workers is not None and args.workers < 1:
        problems.append(Problem("--workers", "must be >= 1", args.workers))
    if args.batch_size is not None and args.batch_size < 1:
        problems.append(Problem("--batch-size", "must be >= 1", args.batch_size))
    try:
        study = api.read(args.study)
    except SpecError as err:
        raise SpecError(problems + err.problems) from None
    if problems:
        raise SpecError(problems)
    df = api.run(study, args.out, scheduler=args.scheduler, resume=args.resume,
                 serial=args.serial, workers=args.workers, batch_size=args.batch_size,
                 progress=args.progress or sys.stderr.isatty(), echo=_say)
    failed = df[df["status"] != "ok"]
    print(f"{study.name}: {len(df)} samples, {len(df) - len(failed)} ok, {len(failed)} failed; "
          f"results in {Path(args.out) / 'results.parquet'}")
    for status, group in failed.groupby("status"):
        print(f"  {status}: {len(group)} (e.g. sample {int(group['sample'].iloc[0])}: "
              f"{group['reason'].iloc[0][:160]})")
    return 0


def _plot(args) -> int:
    from ..study import api
    from ..study.plots import plot_study
    if args.folder is None:
        raise SpecError([Problem("plot", "needs the study folder: gearbox study plot DIR", None)])
    df = api.results(args.folder)
    out = Path(args.out) if args.out else Path(args.folder) / "plots"
    names = args.result or None
    if names:
        unknown = [n for n in names if n not in df.columns]
        if unknown:
            raise SpecError([Problem("--result", "not a column of the results (known: "
                                     + ", ".join(df.columns) + ")", n) for n in unknown])
    from .progress import Progress
    for p in plot_study(df, out, names, progress=Progress.for_args("study plot", args)):
        print(f"written {p}")
    return 0


def register(sub):
    p = sub.add_parser("study", help="parameter study on Dask (gearbox study plot DIR: pictures)",
                       description="gearbox study STUDY.toml --out DIR [--scheduler ADDR] "
                       "[--resume]  |  gearbox study plot DIR [--out PLOTS] [--result NAME]")
    p.add_argument("study", help="study TOML file, or 'plot'")
    p.add_argument("folder", nargs="?", help="with plot: the study's output folder")
    p.add_argument("--out", help="results folder (plot: picture folder, default DIR/plots)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler, "
                   "tcp://host:port (default: $GEARBOX_DASK_SCHEDULER, else a local cluster "
                   "of every core)")
    p.add_argument("--resume", action="store_true",
                   help="finish an interrupted study in --out: compute only missing samples")
    p.add_argument("--serial", action="store_true", help="compute in this process, no Dask")
    p.add_argument("--workers", type=int, help="local cluster size (default: every core)")
    p.add_argument("--batch-size", type=int, help="samples per task (default: about four "
                   "batches per worker, at most 64, at most 400 batches)")
    p.add_argument("--progress", action="store_true",
                   help="progress bar even when not a tty (a study and its plots)")
    p.add_argument("--result", action="append", help="plot: only this result (repeatable)")
    p.set_defaults(func=cmd_study)
