"""Published numbers of Vinayak, Singh & Padmanabhan (1995) and comparisons against them.

Analytical columns of Tables 2-4 (natural frequencies [Hz]), the 3-DOF column of Table 2 (§4.2,
Fig. 4b), Table 6's check speeds (§6); the parameter reading behind our side of the comparison is
docs/model.md §7. Data and pure comparison functions only.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TABLE_2 = (0, 656, 1072, 1127, 1350, 1445, 2252, 2268, 3367, 3392, 6150, 7745)
TABLE_3 = (0, 0, 0, 0, 83, 107, 110, 110, 155, 202, 431, 431, 445, 445, 1361, 1675, 1675, 2459)
TABLE_4 = (0, 0, 91, 102, 110, 110, 110, 112, 283, 304, 430, 430, 444, 445, 1431, 1489, 1803,
           1803, 1885, 1915, 1973, 2046, 2899, 4195)
TABLES = {"config1": ("Table 2", TABLE_2), "config2": ("Table 3", TABLE_3),
          "config3": ("Table 4", TABLE_4)}
RIGID_MODES = {"config1": 1, "config2": 4, "config3": 2}
# Table 2, 3-DOF column (modes 2, 4, 6 of the 12-DOF model), printed to whole hertz
THREE_DOF_CONFIG1_HZ = (656, 1126, 1445)
# Table 6 check speeds of the pinion [Hz] and what they excite (docs/model.md §6, §8 errata)
TABLE_6_SPEEDS_HZ = {8.14: "3 f_m ~ f_n2 (LTV only)", 53.5: "f_m ~ f_n6 (LTI and LTV)",
                     660.0: "f_s ~ f_n2 (shaft orders only)"}


@dataclass(frozen=True)
class Row:
    mode: int
    paper_hz: float
    ours_hz: float
    kind: str

    @property
    def error_percent(self) -> float:
        """Relative error [%]; for rigid modes the absolute frequency [Hz] is reported instead."""
        if self.paper_hz == 0:
            return float("nan")
        return 100.0 * (self.ours_hz - self.paper_hz) / self.paper_hz


def compare(config: str, modal_result) -> list[Row]:
    """Row-by-row comparison of our modes with the paper's table for an embedded config."""
    _, table = TABLES[config]
    return [Row(k + 1, float(p), float(m.frequency_hz), m.kind)
            for k, (p, m) in enumerate(zip(table, modal_result.modes))]


def format_rows(title: str, rows: list[Row]) -> str:
    lines = [title, f"{'mode':>4} {'paper [Hz]':>10} {'ours [Hz]':>10} {'error':>8}  kind"]
    for r in rows:
        err = "rigid" if r.paper_hz == 0 else f"{r.error_percent:+.2f}%"
        lines.append(f"{r.mode:>4} {r.paper_hz:>10.0f} {r.ours_hz:>10.1f} {err:>8}  {r.kind}")
    worst = max((abs(r.error_percent) for r in rows if r.paper_hz), default=0.0)
    lines.append(f"largest error {worst:.2f} %")
    return "\n".join(lines)


def max_error_percent(rows: list[Row]) -> float:
    return float(np.nanmax([abs(r.error_percent) for r in rows if r.paper_hz] or [0.0]))
