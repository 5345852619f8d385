"""Figures of a logged run (``gearbox log plot``): time histories, spectra, speed maps as PNG.

Drawing only: the data come from :func:`gearbox.runlog.load_run`; matplotlib runs with the
Agg backend (no display needed).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .recorder import TOPIC_OUTPUTS, TOPIC_SPEED_MAP_POINTS
from .runlog import Run

__all__ = ["plot_run", "amplitude_spectrum"]


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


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
    plt = _plt()
    cols = run.columns(TOPIC_OUTPUTS)
    t = cols["t"]
    meshes = run.names("mesh_names")
    gears = run.names("gear_names")
    written = []
    rows = 2 * len(meshes) + 1
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.2 * rows), sharex=True, squeeze=False)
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
    plt.close(fig)
    written.append(path)

    fig, axes = plt.subplots(len(meshes) or 1, 2, figsize=(10, 3 * max(1, len(meshes))),
                             squeeze=False)
    # skip the start-up transient: spectra of the second half of the run
    half = len(t) // 2
    for i, m in enumerate(meshes):
        for j, (key, unit, scale) in enumerate((("dte", "µm", 1e6), ("force", "N", 1.0))):
            f, a = amplitude_spectrum(t[half:], cols[f"{m}.{key}"][half:] * scale)
            ax = axes[i, j]
            if f.size:
                ax.semilogy(f[1:], np.maximum(a[1:], 1e-300), lw=0.8)
            ax.set_xlabel("frequency [Hz]")
            ax.set_ylabel(f"{m} {key} amplitude [{unit}]")
    fig.suptitle("amplitude spectra (second half of the run, Hann window)")
    fig.tight_layout()
    path = out / "spectra.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written


def _steady_state(run: Run, out: Path) -> list[Path]:
    plt = _plt()
    st = run.steady_state()
    rms = st.rms()
    top = [int(i) for i in np.argsort(-rms)[:4] if rms[i] > 0] or [0]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 7))
    t, q = st.time_history(points_per_period=512)
    for i in top:
        a1.plot(t, q[i] - q[i].mean(), lw=0.8, label=st.dof_names[i])
    a1.set_xlabel("t [s] (one period)")
    a1.set_ylabel("q - mean [m, rad]")
    a1.legend(fontsize=7)
    for i in top:
        f, amp = st.spectrum(i)
        a2.semilogy(f[1:], np.maximum(amp[1:], 1e-300), "o", ms=3, label=st.dof_names[i])
    a2.set_xlabel("frequency [Hz]")
    a2.set_ylabel("amplitude [m, rad]")
    a2.legend(fontsize=7)
    fig.suptitle(f"steady state at {st.speed_hz:g} Hz, {len(st.harmonics)} harmonics")
    fig.tight_layout()
    path = out / "steady_state.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def _speed_map(run: Run, out: Path) -> list[Path]:
    """The logged map drawn by the same routine as a computed one (:mod:`gearbox.plots`)."""
    from .plots import plot_speed_maps
    from .speedmaps import SpeedMapResult

    data = run.topic(TOPIC_SPEED_MAP_POINTS)
    dofs = run.solver.get("dofs", [])
    model = run.solver.get("model", "LTV")
    sets = run.solver.get("harmonic_sets", [])
    if not (isinstance(dofs, list) and dofs and all(isinstance(d, str) for d in dofs)
            and isinstance(sets, list) and all(isinstance(h, list) for h in sets)
            and model in ("LTV", "LTI")):
        from .errors import LogError
        raise LogError(f"{run.path}: the speed-map solver settings (dofs, harmonic_sets, model) "
                       "are not valid")
    dofs = tuple(dofs)
    result = SpeedMapResult(data.column("speed_hz"),     # column(): LogError if a field is gone
                            np.column_stack([data.column(f"{d}.rms") for d in dofs]),
                            dofs, tuple(tuple(h) for h in sets), data.column("harmonic_set"),
                            data.column("stable"), data.column("max_multiplier"), model)
    path = out / "speed_map.png"
    plot_speed_maps({model: result}, path, f"speed map, {model} model")
    return [path]


def plot_run(run: Run, out_dir) -> list[Path]:
    """Write the PNG figures of a run into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if run.kind in ("transient", "fmu"):
        return _transient(run, out)
    if run.kind == "steady_state":
        return _steady_state(run, out)
    return _speed_map(run, out)
