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


def plot_speed_maps(results: dict, path: Path, title: str = "") -> Path:
    """r.m.s. against speed, log-log, one line per labelled map (paper Figs. 16-17).

    Points flagged parametrically unstable are drawn as red crosses at their (meaningless)
    harmonic-balance value, so the reader sees where the steady state does not exist.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    styles = {"LTV": "-", "LTI": ":"}
    for label, r in results.items():
        for dof in r.dofs:
            ax.loglog(r.speeds_hz, r.rms_of(dof), styles.get(r.model, "-"), lw=1.0,
                      label=f"{label} {dof}")
            bad = r.stable == 0.0
            if bad.any():
                ax.loglog(r.speeds_hz[bad], r.rms_of(dof)[bad], "rx", ms=4,
                          label=f"{label}: parametrically unstable")
    ax.set_xlabel("reference-gear speed [Hz]")
    ax.set_ylabel("r.m.s. of the dynamic response [m or rad]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_response(steady, dof: str, path: Path, verify=None, title: str = "") -> Path:
    """Order spectrum and time history of one DOF at one speed (paper Figs. 10-15).

    ``verify``: optional (t [s], values) of a time integration over whole periods, compared
    with the harmonic balance (its spectrum over the same whole periods is drawn too).
    """
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    f, amp = steady.spectrum(dof)
    orders = f / steady.speed_hz
    keep = (orders > 0) & (amp > 0)
    a1.semilogy(orders[keep], amp[keep], "o", mfc="none", label="harmonic balance")
    if verify is not None:
        t, x = verify
        X = np.fft.rfft(x - x.mean()) / x.size * 2
        fo = np.fft.rfftfreq(x.size, t[1] - t[0]) / steady.speed_hz
        big = np.abs(X) > 1e-6 * np.abs(X).max()
        a1.semilogy(fo[big][1:], np.abs(X)[big][1:], "+", label="time integration")
    a1.set_xlabel("order (multiples of the reference-gear speed)")
    a1.set_ylabel(f"amplitude of {dof}")
    a1.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=8)
    # two reference revolutions, 40 points per cycle of the highest harmonic
    revs = 2.0
    per_rev = max(steady.harmonics.max() / steady.period_revs, 1.0)
    n = int(min(200_000, max(400, 40 * per_rev * revs)))
    t_hb = np.linspace(0.0, revs / steady.speed_hz, n)
    _, q = steady.time_history(t_hb)
    i = steady.dof_names.index(dof)
    a2.plot(steady.speed_hz * t_hb, q[i], "-", lw=1.0, label="harmonic balance")
    if verify is not None:
        t, x = verify
        a2.plot(steady.speed_hz * (t - t[0]), x, "--", lw=0.8, label="time integration")
    a2.set_xlabel("reference-gear revolutions")
    a2.set_ylabel(dof)
    a2.set_xlim(0, revs)
    a2.grid(alpha=0.3)
    a2.legend(fontsize=8)
    fig.suptitle(title or f"{dof} at {steady.speed_hz:g} Hz")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
