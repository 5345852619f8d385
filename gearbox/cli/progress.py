"""Progress bars on stderr and output-path checks made before any work starts.

A bar is drawn only when stderr is a terminal, or when the user asks (``--progress``), so
pipes and log files get no carriage-return noise.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from ..core.errors import Problem, SpecError


class Progress:
    """A one-line progress bar on stderr: ``label [#####.....] done/total  elapsed``.

    Call it as ``progress(done, total)``; it redraws at most 10 times a second and ends the
    line when done == total. It writes to stderr only, so JSON or CSV on stdout stays clean.
    """

    def __init__(self, label: str, enabled: bool):
        self.label, self.enabled = label, enabled
        self._start = time.monotonic()
        self._last = -1.0

    @classmethod
    def for_args(cls, label: str, args) -> "Progress":
        return cls(label, bool(getattr(args, "progress", False)) or sys.stderr.isatty())

    def __call__(self, done, total):
        if not self.enabled or total <= 0:
            return
        now = time.monotonic()
        if done < total and now - self._last < 0.1:
            return
        self._last = now
        width = 30
        n = int(width * min(done, total) / total)
        # done may be fractional (a speed map counts each pass over its speeds in part)
        sys.stderr.write(f"\r{self.label} [{'#' * n}{'.' * (width - n)}] "
                         f"{int(done)}/{int(total)}  {now - self._start:.0f} s")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def check_output_paths(**paths) -> None:
    """Every named output file must be writable where it is asked for: its folder exists and
    is writable and the path is not a folder. Checked before the computation, so a typo does
    not cost a long run. ``paths``: option name -> path or None."""
    problems = []
    for option, path in paths.items():
        if not path:
            continue
        p = Path(path)
        parent = p.parent if str(p.parent) else Path(".")
        if p.is_dir():
            problems.append(Problem(f"--{option.replace('_', '-')}", "is a folder, not a file",
                                    str(path)))
        elif not parent.is_dir():
            problems.append(Problem(f"--{option.replace('_', '-')}", "folder does not exist",
                                    str(path)))
        elif not os.access(parent, os.W_OK):
            problems.append(Problem(f"--{option.replace('_', '-')}", "folder is not writable",
                                    str(path)))
    if problems:
        raise SpecError(problems)
