"""The main job, end to end on the embedded default (the paper's configuration 1).

Stage 1: the paper's eigen results (Tables 2-4 side by side, Fig. 5). Each later stage adds to
the same folder and prints where its files went.
"""
from __future__ import annotations

from pathlib import Path

from . import paper_report


def run(out: Path, quick: bool = False) -> dict:
    out = Path(out)
    written = {}
    print("== modes: the paper's Tables 2-4 and Fig. 5 ==")
    written.update(paper_report.run(out / "modes", quick=quick))
    print(f"\nall results in {out.resolve()}")
    return written
