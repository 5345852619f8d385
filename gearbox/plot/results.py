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
           "plot_modes_table", "plot_speed_maps", "plot_response", "save", "add_speed_axes",
           "draw_order_tracks", "plot_order_tracks", "draw_excitation", "plot_excitation",
           "draw_mode_shape", "plot_mode_shapes"]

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


def _unit_of(result, name) -> str:
    units = getattr(result, "units", ())
    names = getattr(result, "dofs", None) or getattr(result, "names", None) or ()
    if units and name in names:
        return units[list(names).index(name)]
    return "rad" if ".theta_" in name else "m"


def _mesh_order_per_rev(result):
    """Order (per reference revolution) of the first mesh's fundamental, from the tracked
    orders of a speed map (None when the map tracks none)."""
    for lab, k in zip(getattr(result, "order_labels", ()), getattr(result, "order_base", ())):
        if lab.startswith("1x mesh"):
            return lab[len("1x mesh"):].strip(), k / result.period_revs
    return None


def add_speed_axes(ax, result):
    """Secondary axes on a reference-speed [Hz] axis: rpm on top and, when the map knows the
    mesh order, the first mesh's frequency just above it."""
    rpm = ax.secondary_xaxis("top", functions=(lambda f: 60.0 * f, lambda r: r / 60.0))
    rpm.set_xlabel("reference-gear speed [rpm]", fontsize=8, labelpad=1)
    rpm.tick_params(labelsize=8)
    mesh = _mesh_order_per_rev(result)
    if mesh is not None:
        name, order = mesh
        sec = ax.secondary_xaxis(1.24, functions=(lambda f: order * f, lambda g: g / order))
        sec.set_xlabel(f"mesh frequency{' of ' + name if name else ''} [Hz]", fontsize=8,
                       labelpad=1)
        sec.tick_params(labelsize=8)
    return ax


def _mark_contact_loss(ax, result, name, values):
    lost = result.contact_loss().get(name) if hasattr(result, "contact_loss") else None
    if lost is not None and len(lost):
        bad = np.isin(result.speeds_hz, lost)
        ax.loglog(result.speeds_hz[bad], values[bad], "o", color="orange", ms=3, mfc="none",
                  label="contact loss: dynamic force > static load (linear model invalid)")


def _stable_parts(result, values):
    """values with unstable speeds masked (NaN breaks the line there) and the unstable points."""
    bad = result.stable == 0.0
    return np.where(bad, np.nan, values), bad


def _shade_unstable(ax, result, prefix: str = "") -> None:
    """The bisected unstable speed ranges (``unstable_intervals``) as light red bands: they
    hold tongues narrower than the grid too."""
    for k, (a, b) in enumerate(getattr(result, "unstable_intervals", ()) or ()):
        ax.axvspan(a, b, color="red", alpha=0.15, lw=0,
                   label=f"{prefix}unstable speed range (Floquet)" if k == 0 else None)


def draw_speed_map(result, ax=None, label: str = "", dofs=None):
    """r.m.s. against speed, log-log (paper Figs. 16-17), one line per output.

    Speeds flagged parametrically unstable are not part of the curves: the line breaks there
    and the (meaningless) harmonic-balance values are drawn apart as red crosses, so the reader
    sees where the steady state does not exist. ``result``: a
    :class:`~gearbox.solve.speed_map.SpeedMapResult`. Returns the axes.
    """
    ax = _axes(ax)
    style = {"LTV": "-", "LTI": ":"}.get(result.model, "-")
    prefix = f"{label} " if label else f"{result.model} "
    names = list(dofs or result.dofs)
    for dof in names:
        line, bad = _stable_parts(result, result.rms_of(dof))
        ax.loglog(result.speeds_hz, line, style, lw=1.0, label=prefix + dof)
        if bad.any():
            ax.loglog(result.speeds_hz[bad], result.rms_of(dof)[bad], "rx", ms=4,
                      label=f"{prefix}parametrically unstable (no steady state)")
        _mark_contact_loss(ax, result, dof, result.rms_of(dof))
    _shade_unstable(ax, result, prefix)
    ax.set_xlabel("reference-gear speed [Hz]")
    units = sorted({_unit_of(result, d) for d in names})
    ax.set_ylabel(f"r.m.s. of the dynamic part [{' or '.join(units)}]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def draw_order_tracks(result, output: str, ax=None, top: int | None = 6):
    """Order tracks of one output: the r.m.s. of each tracked mesh/shaft order against speed,
    with the total r.m.s. (black) for comparison; unstable speeds break the lines. ``top``: the
    largest orders drawn (by their peak), None for all. Returns the axes."""
    ax = _axes(ax)
    i = result.dofs.index(output)
    unit = _unit_of(result, output)
    total, bad = _stable_parts(result, result.rms[:, i])
    ax.loglog(result.speeds_hz, total, "k-", lw=1.4, label="total r.m.s.")
    tracks = result.order_rms[:, i, :]
    ok = np.where(bad[:, None], 0.0, tracks)
    order = np.argsort(-ok.max(axis=0))
    if top is not None:
        order = order[:top]
    for k in order:
        if not np.any(ok[:, k] > 0):
            continue
        line = np.where(bad | (tracks[:, k] <= 0), np.nan, tracks[:, k])
        ax.loglog(result.speeds_hz, line, lw=0.9,
                  label=f"{result.order_labels[k]} (order {result.orders_per_rev[k]:.4g})")
    rest = np.sqrt(np.clip(result.rms[:, i] ** 2 - np.sum(tracks ** 2, axis=1), 0.0, None))
    if np.any(rest > 1e-3 * np.nanmax(total, initial=0.0)):
        # what the named orders do not explain (sidebands, higher products of the excitation)
        ax.loglog(result.speeds_hz, np.where(bad | (rest <= 0), np.nan, rest), "--",
                  color="0.5", lw=0.9, label="all other orders")
    if bad.any():
        ax.loglog(result.speeds_hz[bad], result.rms[bad, i], "rx", ms=4,
                  label="parametrically unstable (no steady state)")
    _mark_contact_loss(ax, result, output, result.rms[:, i])
    _shade_unstable(ax, result)
    ax.set_xlabel("reference-gear speed [Hz]")
    ax.set_ylabel(f"r.m.s. of {output} [{unit}]")
    ax.grid(True, which="both", alpha=0.3)
    # beside the axes: inside, the legend of up to nine curves hides resonances
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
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
    # amplitudes below 1e-9 of the largest are rounding, not content: a log axis would
    # otherwise span tens of decades
    keep = (orders > 0) & (amp > 1e-9 * amp[orders > 0].max(initial=0.0))
    a1.semilogy(orders[keep], amp[keep], "o", mfc="none", label="harmonic balance")
    if verify is not None:
        t, x = verify
        x = x[steady.dof_names.index(dof)] if np.ndim(x) == 2 else x
        X = np.fft.rfft(x - x.mean()) / x.size * 2
        fo = np.fft.rfftfreq(x.size, t[1] - t[0]) / steady.speed_hz
        # the mean bin is not a harmonic; every other bin above 1e-6 of the largest is
        big = (np.abs(X) > 1e-6 * np.abs(X).max()) & (fo > 0)
        a1.semilogy(fo[big], np.abs(X)[big], "+", label="time integration")
    a1.set_xlabel("order (multiples of the reference-gear speed)")
    unit = _unit_of(steady, dof)
    a1.set_ylabel(f"amplitude of {dof} [{unit}]")
    a1.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=8)
    # two reference revolutions, 40 points per cycle of the highest harmonic
    revs = 2.0
    if verify is not None:
        # the span of the time integration, so the two curves can be compared by eye
        revs = min(revs, max(steady.speed_hz * float(verify[0][-1] - verify[0][0]), 1e-3))
    per_rev = max(steady.harmonics.max() / steady.period_revs, 1.0)
    n = int(min(200_000, max(400, 40 * per_rev * revs)))
    t_hb = np.linspace(0.0, revs / steady.speed_hz, n)
    _, q = steady.time_history(t_hb)
    i = steady.dof_names.index(dof)
    a2.plot(steady.speed_hz * t_hb, q[i], "-", lw=1.0, label="harmonic balance")
    if verify is not None:
        t, x = verify
        x = x[i] if np.ndim(x) == 2 else x
        a2.plot(steady.speed_hz * (t - t[0]), x, "--", lw=0.8, label="time integration")
    a2.set_xlabel("reference-gear revolutions")
    a2.set_ylabel(f"{dof} [{unit}]")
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
    """Speed maps on log-log axes, one panel per output (outputs have different units), every
    labelled map (e.g. LTI and LTV) in each, with rpm and mesh-frequency axes on top. Returns
    the figure (saved to ``path`` when given)."""
    first = next(iter(results.values()))
    names = list(first.dofs)
    fig = new_figure((8, 1.2 + 3.6 * len(names)))
    axes = np.atleast_1d(fig.subplots(len(names), 1, squeeze=False)[:, 0])
    for ax, name in zip(axes, names):
        for label, r in results.items():
            draw_speed_map(r, ax, label=label, dofs=[name])
        ax.set_ylabel(f"r.m.s. of {name} [{_unit_of(first, name)}]")
        add_speed_axes(ax, first)
    fig.suptitle(title)
    if path is not None:
        save(fig, path)
    return fig


def plot_order_tracks(result, path=None, title: str = "", top: int | None = 6, outputs=None):
    """Order tracks of every output of a speed map (or of ``outputs``) (:func:`draw_order_tracks`),
    one panel per output, with rpm and mesh-frequency axes. Returns the figure."""
    names = list(outputs or result.dofs)
    fig = new_figure((10.5, 1.2 + 3.8 * len(names)))
    axes = np.atleast_1d(fig.subplots(len(names), 1, squeeze=False)[:, 0])
    for ax, name in zip(axes, names):
        draw_order_tracks(result, name, ax, top=top)
        add_speed_axes(ax, result)
    fig.suptitle(title)
    if path is not None:
        save(fig, path)
    return fig


def plot_response(steady, dofs, path=None, verify=None, title: str = ""):
    """Spectrum and time history of one steady state, one row per output
    (:func:`draw_steady_state`; ``steady`` a SteadyState or the OutputHarmonics of
    :mod:`gearbox.solve.outputs`). Returns the figure (saved to ``path`` when given)."""
    names = [dofs] if isinstance(dofs, str) else list(dofs)
    fig = new_figure((11, 0.6 + 3.4 * len(names)))
    axes = fig.subplots(len(names), 2, squeeze=False)
    for row, name in zip(axes, names):
        draw_steady_state(steady, name, row, verify=verify)
    fig.suptitle(title or f"{', '.join(names)} at {steady.speed_hz:g} Hz")
    if path is not None:
        save(fig, path)
    return fig


# ---------------------------------------------------------------------------------------------
# excitation
# ---------------------------------------------------------------------------------------------
def draw_excitation(contact_length, offset, ste, mesh_order: float, axes=None, cycles: int = 3,
                    name: str = ""):
    """Mesh functions of one mesh (docs/excitation.md): Gamma(theta) and h(theta) and e(theta)
    over ``cycles`` mesh cycles, e(theta) over the whole common period, and the STE spectrum.

    ``contact_length``, ``offset``, ``ste``: FourierSeries in the reference angle [m];
    ``mesh_order``: mesh events per reference revolution. ``axes``: four axes. Returns them.
    """
    if axes is None:
        axes = new_figure((11, 6.5)).subplots(2, 2).ravel()
    a_g, a_e, a_full, a_s = axes
    N = ste.period_revs
    kmax = max(int(f.orders.max(initial=1)) for f in (contact_length, offset, ste))
    # one mesh cycle is 2 pi / mesh_order of the reference angle; 200 points per cycle of the
    # highest harmonic, at least 600 over the window
    window = 2 * np.pi * cycles / mesh_order
    th = np.linspace(0.0, window, max(600, int(200 * kmax * cycles / (mesh_order * N)) + 1))
    x = th * mesh_order / (2 * np.pi)
    a_g.plot(x, contact_length(th) * 1e3, "C0-", label="contact length Γ")
    a_g.set_ylabel("Γ [mm]", color="C0")
    a_h = a_g.twinx()
    a_h.plot(x, offset(th) * 1e3, "C1--", label="offset h")
    a_h.set_ylabel("h [mm]", color="C1")
    a_g.set_xlabel("mesh cycles")
    a_g.set_title(f"{name}: contact length and offset" if name else "contact length and offset")
    a_g.grid(alpha=0.3)
    # the mesh-periodic part (orders that are multiples of the mesh order): runout and pitch
    # errors would hide the tooth-to-tooth shape over a few cycles
    M = int(round(mesh_order * N))
    mesh_part = ste.restricted(ste.orders[ste.orders % M == 0]) if M > 0 else ste
    a_e.plot(x, mesh_part(th) * 1e6, "C2-")
    a_e.set_xlabel("mesh cycles")
    a_e.set_ylabel("STE e, mesh-periodic part [µm]")
    a_e.set_title("static transmission error: tooth-to-tooth shape")
    a_e.grid(alpha=0.3)
    thf = np.linspace(0.0, 2 * np.pi * N, min(400_000, max(2000, 16 * kmax)) + 1)
    a_full.plot(thf / (2 * np.pi), ste(thf) * 1e6, "C2-", lw=0.4)
    a_full.set_xlabel(f"reference-gear revolutions (common period {N})")
    a_full.set_ylabel("STE e [µm]")
    a_full.set_title("STE over the common period (shaft-order content)")
    a_full.grid(alpha=0.3)
    k, c = ste.orders, ste.coefficients
    amp = 2.0 * np.abs(c)
    keep = (k > 0) & (amp > 1e-9 * max(amp.max(initial=0.0), 1e-300))
    if np.any(keep):
        order = k[keep] / N
        floor = amp[keep].min() * 1e6 / 3
        a_s.vlines(order, floor, amp[keep] * 1e6, colors="C2", lw=1.2)
        a_s.plot(order, amp[keep] * 1e6, "C2o", ms=3)
        a_s.set_xscale("log")
        a_s.set_yscale("log")
        a_s.set_ylim(floor, amp[keep].max() * 1e6 * 3)
        for n in range(1, int(order.max() / mesh_order) + 1):
            a_s.axvline(n * mesh_order, color="0.6", lw=0.6, ls=":")
        a_s.text(mesh_order, amp[keep].max() * 1e6 * 1.5, " 1x mesh", fontsize=8, color="0.4")
    a_s.set_xlabel("order (per reference-gear revolution); dotted: mesh harmonics")
    a_s.set_ylabel("STE amplitude (peak) [µm]")
    a_s.set_title(f"STE spectrum (mesh order {mesh_order:g} per reference rev)")
    a_s.grid(True, which="both", alpha=0.3)
    return axes


def plot_excitation(functions: dict, mesh_orders: dict, path=None, title: str = ""):
    """:func:`draw_excitation` for every mesh, ``functions`` ``{mesh: (Gamma, h, e)}`` and
    ``mesh_orders`` ``{mesh: mesh order per reference revolution}``. Returns the figure."""
    fig = new_figure((11, 0.6 + 6.0 * len(functions)))
    axes = fig.subplots(2 * len(functions), 2)
    for i, (name, (G, h, e)) in enumerate(functions.items()):
        draw_excitation(G, h, e, mesh_orders[name], axes[2 * i:2 * i + 2].ravel(), name=name)
    fig.suptitle(title)
    if path is not None:
        save(fig, path)
    return fig


# ---------------------------------------------------------------------------------------------
# mode shapes
# ---------------------------------------------------------------------------------------------
_DOF_COLOURS = {"x": "C0", "y": "C1", "z": "C4", "theta_x": "C3", "theta_y": "C5",
                "theta_z": "C2"}


def draw_mode_shape(result, mode, ax=None):
    """One mode shape as bars by gear and DOF, translations and rotations each scaled to
    their own largest component (a mass-normalised shape mixes m/sqrt(kg) and
    rad/sqrt(kg m^2)); ``mode`` is the 1-based mode index. Returns the axes."""
    ax = _axes(ax)
    m = result.modes[int(mode) - 1]
    names = list(result.dof_names)
    v = np.asarray(m.shape, dtype=float)
    rot = np.array([".theta_" in n for n in names])
    scaled = v.copy()
    for sel in (rot, ~rot):
        top = np.abs(v[sel]).max(initial=0.0)
        if top > 0:
            scaled[sel] = v[sel] / top
    gears = list(dict.fromkeys(n.split(".")[0] for n in names))
    width = 0.8 / 6
    for j, lab in enumerate(("x", "y", "z", "theta_x", "theta_y", "theta_z")):
        vals = [scaled[names.index(f"{g}.{lab}")] for g in gears]
        ax.bar(np.arange(len(gears)) + (j - 2.5) * width, vals, width, color=_DOF_COLOURS[lab],
               label=lab)
    ax.set_xticks(np.arange(len(gears)), gears, fontsize=8)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylim(-1.1, 1.1)
    label = m.label.replace(" motion, ", ", ").replace(" of the strain energy", " of strain")
    ax.set_title(f"mode {m.index}: {m.frequency_hz:.1f} Hz\n{label}", fontsize=7)
    ax.set_ylabel("component / largest of its kind", fontsize=8)
    ax.grid(True, axis="y", alpha=0.3)
    return ax


def plot_mode_shapes(result, modes=None, path=None):
    """Natural frequencies (:func:`draw_modes`) and the shapes of ``modes`` (1-based; default
    the first eight elastic modes), three per row. Returns the figure."""
    if modes is None:
        modes = [m.index for m in result.modes if m.kind != "rigid"][:8]
    modes = list(modes)
    cols = 3
    rows = 1 + -(-len(modes) // cols)
    fig = new_figure((12, 2.9 * rows + 0.5))
    grid = fig.add_gridspec(rows, cols)
    draw_modes(result, fig.add_subplot(grid[0, :]))
    handles = labels = None
    for k, idx in enumerate(modes):
        ax = fig.add_subplot(grid[1 + k // cols, k % cols])
        draw_mode_shape(result, idx, ax)
        if k == 0:
            handles, labels = ax.get_legend_handles_labels()
    if handles:
        if len(modes) % cols:        # a free slot in the last row holds the DOF legend
            k = len(modes)
            spare = fig.add_subplot(grid[1 + k // cols, k % cols])
            spare.axis("off")
            spare.legend(handles, labels, loc="center", ncol=2, title="DOF")
        else:
            fig.axes[1].legend(handles, labels, fontsize=6, ncol=6, loc="upper center")
    if path is not None:
        save(fig, path)
    return fig
