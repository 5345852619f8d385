"""Tables 2-4 of Vinayak, Singh & Padmanabhan (1995) side by side with ours, and Fig. 5.

    python examples/paper_tables.py [OUT_DIR]

Prints, for each of the paper's three configurations (examples/config*.toml), every mode:
the paper's analytical frequency, ours, the error in % and our mode type; then the 3-DOF model
of configuration 1. With OUT_DIR it also writes Fig. 5 (fig5.png) there.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from gearbox.io.description_file import load
from gearbox.reports import published as paper
from gearbox.solve.modes import modal_analysis
from gearbox.solve.reduced import frequency_map, pair_model

HERE = Path(__file__).resolve().parent


def run(out_dir=None, show: bool = True) -> dict:
    """Compare every table row; returns {config: [Row, ...]} and the 3-DOF frequencies."""
    rows = {}
    for name, (title, _) in paper.TABLES.items():
        result = modal_analysis(load(HERE / f"{name}.toml"))
        rows[name] = paper.compare(name, result)
        if show:
            print(paper.format_rows(f"{name}: {title} (rigid modes {result.rigid_modes})",
                                    rows[name]) + "\n")
    f3 = pair_model(load(HERE / "config1.toml")).natural_frequencies_hz()
    if show:
        print("3-DOF model of config1 (Fig. 4b): " + ", ".join(f"{f:.1f} Hz" for f in f3))
    out = {"rows": rows, "three_dof_hz": f3}
    if out_dir is not None:
        from gearbox.plot.results import plot_fig5
        kbar = np.logspace(-2, 2, 200)
        maps = {r: frequency_map(r, kbar) for r in (1.0, 1.25, 5.0)}
        out["fig5"] = Path(out_dir) / "fig5.png"
        plot_fig5(maps, kbar, out["fig5"])
        if show:
            print(f"written {out['fig5']}")
    return out


if __name__ == "__main__":
    run(sys.argv[1] if len(sys.argv) > 1 else None)
