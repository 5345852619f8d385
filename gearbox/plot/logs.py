"""Figures of a logged run (``gearbox log plot``): time histories, spectra, speed maps and order
tracks as PNG.

Drawing only: the data come from :func:`gearbox.io.run_read.load_run`; figures are made without
pyplot and without choosing a backend (:func:`gearbox.plot.results.new_figure`), so no display
is needed and a user's matplotlib set-up is left alone.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.recorder import TOPIC_OUTPUTS
from ..io.run_read import Run
from .results import new_figure

__all__ = ["plot_run", "amplitude_spectrum"]


def amplitude_spectrum(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Single-sided peak amplitude spectrum of a uniformly sampled signal (mean removed,
    Hann window, amplitude-corrected): (frequencies [Hz], amplitudes [units of x])."""
    n = len(x)
    if n < 4:
        return np.zeros(0), np.zeros(0)
    dt = (t[-1] - t[0]) / (n - 1)
    w = np.hanning(n)
    spec = np.fft.rfft((x - x.mean()) * w)
    amp = 2.0 * np.abs(spec) / w.sum()
    return np.fft.rfftfreq(n, dt), amp


def _transient(run: Run, out: Path) -> list[Path]:
    cols = run.columns(TOPIC_OUTPUTS)
    t = cols["t"]
    meshes = run.names("mesh_names")
    gears = run.names("gear_names")
    written = []
    rows = 2 * len(meshes) + 1
    fig = new_figure((9, 2.2 * rows))
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)
    axes = axes[:, 0]
    for i, m in enumerate(meshes):
        axes[2 * i].plot(t, cols[f"{m}.dte"] * 1e6, lw=0.8)
        axes[2 * i].set_ylabel(f"{m} DTE [µm]")
        axes[2 * i + 1].plot(t, cols[f"{m}.force"], lw=0.8, color="C1")
        axes[2 * i + 1].set_ylabel(f"{m} force [N]")
    for g in gears:
        name = f"{g}.theta_z"
        if name in cols:
            axes[-1].plot(t, cols[name] * 1e6, lw=0.8, label=name)
    axes[-1].set_ylabel("theta_z [µrad]")
    axes[-1].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{run.kind} run, {run.description_label}: time histories")
    fig.tight_layout()
    path = out / "time_history.png"
    fig.savefig(path, dpi=110)
    written.append(path)

    fig = new_figure((10, 3 * max(1, len(meshes))))
    axes = fig.subplots(len(meshes) or 1, 2, squeeze=False)
    speed = cols.get("speed_hz")
    varying = speed is not None and np.ptp(speed) > 1e-6 * max(np.max(np.abs(speed)), 1e-300)
    if varying and np.all(speed > 0):
        # a run-up is not stationary in time: order spectra by angle-domain resampling
        from ..core.order_tracking import order_map
        for i, m in enumerate(meshes):
            for j, (key, unit, scale) in enumerate((("dte", "µm", 1e6), ("force", "N", 1.0))):
                ax = axes[i, j]
                try:
                    ws, orders, amp = order_map(t, speed, cols[f"{m}.{key}"] * scale,
                                                revs_per_window=4.0, samples_per_rev=256)
                except ValueError:
                    ws = np.zeros(0)
                if ws.size:
                    level = 20 * np.log10(np.maximum(amp.T, np.nanmax(amp) * 1e-5))
                    im = ax.pcolormesh(ws, orders, level, shading="nearest", cmap="viridis")
                    fig.colorbar(im, ax=ax, label=f"dB re 1 {unit}")
                ax.set_xlabel("reference speed [Hz]")
                ax.set_ylabel(f"{m} {key}: order")
        fig.suptitle("order maps (angle-domain resampling, 4-revolution Hann windows)")
    else:
        # skip the start-up transient: spectra of the second half of the run
        half = len(t) // 2
        for i, m in enumerate(meshes):
            for j, (key, unit, scale) in enumerate((("dte", "µm", 1e6), ("force", "N", 1.0))):
                f, a = amplitude_spectrum(t[half:], cols[f"{m}.{key}"][half:] * scale)
                ax = axes[i, j]
                if f.size:
                    _log_lines(ax, f[1:], a[1:])
                ax.set_xlabel("frequency [Hz]")
                ax.set_ylabel(f"{m} {key} amplitude [{unit}]")
        fig.suptitle("amplitude spectra (second half of the run, Hann window)")
    fig.tight_layout()
    path = out / "spectra.png"
    fig.savefig(path, dpi=110)
    written.append(path)
    return written


def _log_lines(ax, x, y, style="-", **kw):
    """y against x on a log y axis without its zeros and rounding (values below 1e-10 of the
    largest), which would stretch the axis over hundreds of decades."""
    y = np.asarray(y, dtype=float)
    top = np.nanmax(y, initial=0.0)
    if not top > 0:
        return
    ax.semilogy(x, np.where(y > 1e-10 * top, y, np.nan), style, **kw)
    ax.set_ylim(bottom=max(np.nanmin(np.where(y > 1e-10 * top, y, np.nan)), 1e-10 * top) / 2)


def _steady_state(run: Run, out: Path) -> list[Path]:
    """Time histories and spectra of the largest DOFs, translations [m] and rotations [rad] on
    separate axes (a reduced system's shaft modal coordinates are neither: not drawn)."""
    st = run.steady_state()
    rms = st.rms()
    tails = [d.rpartition(".")[2] for d in st.dof_names]
    groups = [("translations", "m", [i for i, t in enumerate(tails) if t in ("x", "y", "z")]),
              ("rotations", "rad", [i for i, t in enumerate(tails) if t.startswith("theta_")])]
    # the largest four of each kind; DOFs below 1e-6 of the largest are rounding (a spur pair
    # has no axial response), drawn they would stretch the log axis over tens of decades
    groups = [(name, unit, [i for i in sorted(idx, key=lambda i: -rms[i])[:4]
                            if rms[i] > 1e-6 * max(rms[idx])])
              for name, unit, idx in groups if any(rms[i] > 0 for i in idx)] \
        or [("translations", "m", [0])]
    fig = new_figure((11, 3.4 * len(groups)))
    axes = fig.subplots(len(groups), 2, squeeze=False)
    t, q = st.time_history(points_per_period=512)
    for (name, unit, idx), (a1, a2) in zip(groups, axes):
        for i in idx:
            if rms[i] > 0:
                a1.plot(t, q[i] - q[i].mean(), lw=0.8, label=st.dof_names[i])
        a1.set_xlabel("t [s] (one period)")
        a1.set_ylabel(f"{name}: q - mean [{unit}]")
        a1.legend(fontsize=7)
        for i in idx:
            if rms[i] > 0:
                f, amp = st.spectrum(i)
                _log_lines(a2, f[1:], amp[1:], "o", ms=3, label=st.dof_names[i])
        a2.set_xlabel("frequency [Hz]")
        a2.set_ylabel(f"{name}: amplitude [{unit}]")
        a2.legend(fontsize=7)
    fig.suptitle(f"steady state at {st.speed_hz:g} Hz, {len(st.harmonics)} harmonics")
    fig.tight_layout()
    path = out / "steady_state.png"
    fig.savefig(path, dpi=110)
    return [path]


def _speed_map(run: Run, out: Path, tick) -> list[Path]:
    """The logged map drawn by the same routines as a computed one (:mod:`gearbox.plot.results`):
    r.m.s. of every output, and the order tracks of each output when the log has them."""
    from .results import plot_order_tracks, plot_speed_maps

    result = run.speed_map()
    total = 1 + (len(result.dofs) if result.order_labels else 0)
    tick(0, total)
    label = f" ({run.description_label})" if run.description_label else ""
    path = out / "speed_map.png"
    plot_speed_maps({result.model: result}, path, f"speed map, {result.model} model{label}")
    written = [path]
    tick(1, total)
    if result.order_labels:
        for name in result.dofs:
            safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in name)
            path = out / f"order_tracks_{safe}.png"
            plot_order_tracks(result, path, f"order tracks of {name}, {result.model} model"
                              f"{label}", outputs=[name])
            written.append(path)
            tick(len(written), total)
    return written


def plot_run(run: Run, out_dir, progress=None) -> list[Path]:
    """Write the PNG figures of a run into ``out_dir``; returns their paths.
    ``progress(done, total)`` is called as the figures are written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tick = progress or (lambda done, total: None)
    if run.kind == "speed_map":
        return _speed_map(run, out, tick)
    tick(0, 1)
    written = _transient(run, out) if run.kind in ("transient", "fmu") else \
        _steady_state(run, out)
    tick(1, 1)
    return written
