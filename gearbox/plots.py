"""Plots (matplotlib, Agg backend): the only module that draws. Numerics never import it."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_fig5(maps: dict, stiffness_ratios, path: Path) -> Path:
    """Fig. 5: f_n / f^_n1 against Kbar for each gear ratio, log-log, one panel per ratio."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(maps), figsize=(4.2 * len(maps), 4), sharey=True)
    axes = np.atleast_1d(axes)
    styles = ("-", "--", "-.")
    for ax, (ratio, fmap) in zip(axes, maps.items()):
        for k in range(fmap.shape[1]):
            ax.loglog(stiffness_ratios, fmap[:, k], styles[k], label=f"f_n{k + 1} / f^_n1")
        ax.axhline(1.0, color="grey", lw=0.8, ls=":", label="pure torsion estimate")
        ax.set_title(f"gear ratio m_g = {ratio:g}")
        ax.set_xlabel("Kbar = k / k_sb")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("f_n / f^_n1")
    axes[0].legend(fontsize=8)
    fig.suptitle("Natural-frequency map of the 3-DOF pair model (paper Fig. 5)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_modes_table(rows_by_config: dict, path: Path) -> Path:
    """Ours against the paper's Tables 2-4, one panel per configuration."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(rows_by_config), figsize=(5 * len(rows_by_config), 4))
    axes = np.atleast_1d(axes)
    for ax, (name, (title, rows)) in zip(axes, rows_by_config.items()):
        idx = [r.mode for r in rows]
        ax.plot(idx, [r.paper_hz for r in rows], "o", mfc="none", label="paper (analytical)")
        ax.plot(idx, [r.ours_hz for r in rows], "x", label="gearbox")
        ax.set_title(f"{name}: {title}")
        ax.set_xlabel("mode")
        ax.set_ylabel("natural frequency [Hz]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
