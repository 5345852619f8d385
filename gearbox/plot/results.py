"""Drawing of results (matplotlib): the natural frequencies, Fig. 5, steady states, speed maps.

Every function draws into the axes it is given (or into a new figure) and returns the figure;
it saves only when given a ``path``. No backend is chosen and pyplot is not used, so nothing
here changes a user's matplotlib set-up, and files are written without a display.

This module imports no other stage of gearbox (the results are read through their public
attributes), so the result types' ``.plot()`` methods can use it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["new_figure", "draw_modes", "draw_steady_state", "draw_speed_map", "plot_fig5",
           "plot_modes_table", "plot_speed_maps", "plot_response", "save"]

MODE_COLOURS = {"rigid": "0.6", "torsion": "C0", "bending_along_loa": "C1",
                "bending_normal_loa": "C2", "rocking": "C3", "axial": "C4"}


def new_figure(figsize=(8, 4.5)):
    """A new matplotlib figure, made without pyplot and without choosing a backend."""
    from matplotlib.figure import Figure
    return Figure(figsize=figsize)


def save(fig, path) -> Path:
    """Write a figure (PNG, PDF, SVG by the file ending); returns the path."""
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _axes(ax, **kw):
    if ax is None:
        return new_figure(**kw).subplots()
    return ax


def draw_modes(result, ax=None):
    """Natural frequencies of a modal analysis, one row per mode type (eq. 30, §4).

    ``result``: a :class:`~gearbox.solve.modes.ModalResult`. Returns the axes.
    """
    ax = _axes(ax)
    kinds = [k for k in MODE_COLOURS if any(m.kind == k for m in result.modes)]
    kinds += sorted({m.kind for m in result.modes} - set(kinds))
    for m in result.modes:
        row = kinds.index(m.kind)
        ax.vlines(m.frequency_hz, row - 0.35, row + 0.35, colors=MODE_COLOURS.get(m.kind, "k"),
                  lw=2)
    ax.set_yticks(range(len(kinds)), [k.replace("_", " ") for k in kinds])
    ax.set_ylim(-0.6, len(kinds) - 0.4)
    ax.set_xlabel("natural frequency [Hz]")
    ax.set_title(f"{len(result.modes)} modes ({result.rigid_modes} rigid), by dominant "
                 "kinetic energy")
    ax.grid(True, axis="x", alpha=0.3)
    return ax


def draw_speed_map(result, ax=None, label: str = "", dofs=None):
    """r.m.s. against speed, log-log (paper Figs. 16-17), one line per DOF.

    Points flagged parametrically unstable are drawn apart, as red crosses at their
    (meaningless) harmonic-balance value, so the reader sees where the steady state does not
    exist. ``result``: a :class:`~gearbox.solve.speed_map.SpeedMapResult`. Returns the axes.
    """
    ax = _axes(ax)
    style = {"LTV": "-", "LTI": ":"}.get(result.model, "-")
    prefix = f"{label} " if label else f"{result.model} "
    for dof in (dofs or result.dofs):
        ax.loglog(result.speeds_hz, result.rms_of(dof), style, lw=1.0, label=prefix + dof)
        bad = result.stable == 0.0
        if bad.any():
            ax.loglog(result.speeds_hz[bad], result.rms_of(dof)[bad], "rx", ms=4,
                      label=f"{prefix}parametrically unstable")
    ax.set_xlabel("reference-gear speed [Hz]")
    ax.set_ylabel("r.m.s. of the dynamic response [m or rad]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def draw_steady_state(steady, dof: str, axes=None, verify=None):
    """Order spectrum and time history of one DOF at one speed (paper Figs. 10-15).

    ``steady``: a :class:`~gearbox.solve.harmonic_sets.SteadyState`; ``axes``: two axes
    (spectrum, time history). ``verify``: optional (t [s], values) of a time integration over
    whole periods, compared with the harmonic balance (its spectrum over the same whole
    periods is drawn too). Returns the two axes.
    """
    if axes is None:
        axes = new_figure((11, 4)).subplots(1, 2)
    a1, a2 = axes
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
    return a1, a2


# ---------------------------------------------------------------------------------------------
# whole figures, as the CLI and the reports write them
# ---------------------------------------------------------------------------------------------
def plot_fig5(maps: dict, stiffness_ratios, path=None):
    """Fig. 5: f_n / f^_n1 against Kbar for each gear ratio, log-log, one panel per ratio.
    Returns the figure (saved to ``path`` when given)."""
    fig = new_figure((4.2 * len(maps), 4))
    axes = fig.subplots(1, len(maps), sharey=True)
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
    if path is not None:
        save(fig, path)
    return fig


def plot_modes_table(rows_by_config: dict, path=None):
    """Ours against the paper's Tables 2-4, one panel per configuration. Returns the figure."""
    fig = new_figure((5 * len(rows_by_config), 4))
    axes = fig.subplots(1, len(rows_by_config))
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
    if path is not None:
        save(fig, path)
    return fig


def plot_speed_maps(results: dict, path=None, title: str = ""):
    """Several labelled speed maps on one log-log axes (:func:`draw_speed_map`). Returns the
    figure (saved to ``path`` when given)."""
    fig = new_figure()
    ax = fig.subplots()
    for label, r in results.items():
        draw_speed_map(r, ax, label=label)
    ax.set_title(title)
    if path is not None:
        save(fig, path)
    return fig


def plot_response(steady, dof: str, path=None, verify=None, title: str = ""):
    """Spectrum and time history of one steady state (:func:`draw_steady_state`). Returns
    the figure (saved to ``path`` when given)."""
    fig = new_figure((11, 4))
    axes = fig.subplots(1, 2)
    draw_steady_state(steady, dof, axes, verify=verify)
    fig.suptitle(title or f"{dof} at {steady.speed_hz:g} Hz")
    if path is not None:
        save(fig, path)
    return fig
