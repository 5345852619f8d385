"""The main job on the embedded defaults: the paper's eigen results side by side, and Fig. 5.

Writes into a folder: ``tables.txt`` (Tables 2-4, paper vs ours, % error, mode type),
``modes_config1.json``, ``tables.png`` and ``fig5.png``; prints where everything went.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..io.description_file import load
from ..solve.modes import modal_analysis
from ..solve.reduced import frequency_map, pair_model
from . import published as paper

FIG5_RATIOS = (1.0, 1.25, 5.0)


def tables_text() -> tuple[str, dict]:
    """Tables 2-4 side by side as text, plus the rows by configuration."""
    blocks, rows_by = [], {}
    for name, (title, _) in paper.TABLES.items():
        result = modal_analysis(load(name))
        rows = paper.compare(name, result)
        rows_by[name] = (title, rows)
        blocks.append(paper.format_rows(f"{name} vs {title} (rigid modes: ours "
                                        f"{result.rigid_modes}, paper {paper.RIGID_MODES[name]})",
                                        rows))
    pm = pair_model(load("config1"))
    f3 = pm.natural_frequencies_hz()
    blocks.append("3-DOF pair model of config1 (Fig. 4b): " + ", ".join(f"{f:.1f}" for f in f3)
                  + " Hz (paper, Table 2: " + ", ".join(f"{f}" for f in paper.THREE_DOF_CONFIG1_HZ)
                  + f"); f^_n1 = {pm.torsional_estimate_hz:.1f} Hz, Kbar = {pm.k / pm.k_s1:.3f}")
    return "\n\n".join(blocks), rows_by


def run(out: Path, quick: bool = False, progress=None) -> dict:
    """Write the tables, the modes of configuration 1 and Fig. 5 into ``out``; print the
    tables and where the files went. ``progress(done, 4)`` is called after each of the four
    stages (tables, Fig. 5 map, and the two figures, which take most of the time); the text
    is printed after the last, so that a progress bar on stderr ends before it."""
    from ..plot import results as plots
    tick = progress or (lambda done, total: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tick(0, 4)
    text, rows_by = tables_text()
    (out / "tables.txt").write_text(text + "\n")
    (out / "modes_config1.json").write_text(json.dumps(modal_analysis(load("config1")).as_dict(),
                                                       indent=1))
    tick(1, 4)
    kbar = np.logspace(-2, 2, 60 if quick else 200)
    maps = {r: frequency_map(r, kbar) for r in FIG5_RATIOS}
    tick(2, 4)
    written = {"tables": out / "tables.txt", "modes": out / "modes_config1.json",
               "tables_png": out / "tables.png", "fig5": out / "fig5.png"}
    plots.plot_modes_table(rows_by, written["tables_png"])
    tick(3, 4)
    plots.plot_fig5(maps, kbar, written["fig5"])
    tick(4, 4)
    print(text)
    print("\nwritten:\n" + "\n".join(f"  {k}: {v}" for k, v in written.items()))
    return written
