"""Run-up of configuration 1 through the gearbox FMU, driven by the signal-source FMU under fmpy.

The source ramps the pinion speed linearly through the primary resonance (f_m = 27 f_s crosses
the 656 Hz torsion/mesh mode at 24.3 Hz); the FMU (transient mode, LTV, the paper's case I
excitation, c_d = 1e-4 s) logs the run to MCAP. The slow sweep is nearly quasi-static, so the
r.m.s. of the dynamic mesh force in short windows follows the harmonic-balance speed map of the
same system, computed here independently of the FMU.

Command line: ``python examples/fmu_runup.py [--quick] [--show] [--out DIR]``; the main job
(:mod:`gearbox.reports.demo`) runs it too.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

CASE = {"case": "I", "damping": 1e-4}
STEP = 1e-4  # communication step [s]


def run(out_dir, show: bool = False, quick: bool = False, fmu=None) -> dict:
    """Run the run-up; returns arrays, the peak speeds and the files written."""
    from gearbox.fmi.build import build_fmu
    from gearbox.fmi.cosim import build_signal_source_fmu, run_with_fmpy
    from gearbox.io import description_file as description_io
    from gearbox.model import settings as model
    from gearbox.model.assembly import mesh_base_orders
    from gearbox.solve import harmonic_balance as hb

    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    fmu = Path(fmu) if fmu else build_fmu(out)
    f0, f1, duration = (18.0, 30.0, 0.6) if quick else (5.0, 50.0, 4.0)
    log = out / "fmu_runup.mcap"
    fmus = {"drive": build_signal_source_fmu(out), "gearbox": fmu}
    parameters = {("drive", "speed_waveform"): 1, ("drive", "speed_offset"): f0,
                  ("drive", "speed_amplitude"): f1 - f0, ("drive", "speed_duration"): duration,
                  **{("gearbox", k): v for k, v in CASE.items()},
                  ("gearbox", "log_path"): str(log)}
    result = run_with_fmpy(fmus, [("drive", "speed", "gearbox", "speed")], parameters,
                           [("drive", "speed"), ("gearbox", "mesh.force"),
                            ("gearbox", "mesh.dte")], STEP, duration)
    t, speed, force = result["time"], result["drive.speed"], result["gearbox.mesh.force"]
    # r.m.s. of the force fluctuation in windows of 10 ms (8 mesh cycles at 30 Hz)
    n = int(round(0.01 / STEP))
    k = (len(t) - 1) // n
    windows = force[1:1 + k * n].reshape(k, n)
    window_speed = speed[1:1 + k * n].reshape(k, n).mean(axis=1)
    window_rms = windows.std(axis=1)
    # the same system's steady state by harmonic balance, at the window speeds
    tx = description_io.load("config1")
    system = model.build(tx, model.ModelSettings(model="LTV", damping=CASE["damping"],
                                                 case=CASE["case"]))
    o = mesh_base_orders(tx)["mesh"]
    harmonics = hb.HarmonicSet.paper(8, 0, o["mesh"], (o["shaft_i"], o["shaft_j"]))
    steady_rms = np.array([_force_rms(hb.solve(system, f, harmonics), system)
                           for f in window_speed])
    settled = window_speed > f0 + 0.1 * (f1 - f0)
    peak = float(window_speed[settled][np.argmax(window_rms[settled])])
    peak_steady = float(window_speed[settled][np.argmax(steady_rms[settled])])
    figure = out / "fmu_runup.png"
    waterfall = order_map(t, speed, force)
    _plot(window_speed, window_rms, steady_rms, waterfall, figure, show)
    print(f"run-up {f0:g} -> {f1:g} Hz in {duration:g} s: mesh-force r.m.s. peak at {peak:.2f} Hz "
          f"(harmonic balance {peak_steady:.2f} Hz)\n  plot: {figure}\n  MCAP log: {log}")
    return {"time": t, "speed": speed, "force": force, "window_speed": window_speed,
            "window_rms": window_rms, "steady_rms": steady_rms, "settled": settled,
            "peak_speed_hz": peak, "steady_peak_speed_hz": peak_steady, "plot": figure,
            "log": log, "fmu": fmu, "order_map": waterfall}


def _force_rms(steady, system) -> float:
    """r.m.s. of the dynamic mesh force of a steady state (sampled over one mesh period set),
    with the stepper's own formula for the mesh force."""
    from gearbox.transient.step_io import mesh_outputs
    t, q = steady.time_history(points_per_period=4096)
    _, v = steady.time_history(t, derivative=1)
    mesh, theta = system.meshes[0], 2 * np.pi * steady.speed_hz * t
    vals = np.stack([mesh.a0(theta), mesh.a1(theta), mesh.a2(theta), mesh.ste(theta)],
                    axis=-1)[:, None, :]
    w = np.concatenate([mesh.W @ q, mesh.W @ v]).T                  # (n_t, 4)
    _, force = mesh_outputs(w, vals, np.zeros((t.size, 1)), True, np.array([mesh.damping]))
    return float(force.std())


def order_map(t, speed, signal, revs_per_window: float = 4.0, max_order: float = 120.0):
    """Waterfall of a run-up by computed order tracking: amplitude of ``signal`` by order and
    speed (:func:`gearbox.core.order_tracking.order_map`).

    The signal is resampled at equal steps of pinion angle (the integral of ``speed``) and
    analysed in Hann windows of ``revs_per_window`` revolutions with 50 % overlap, so an
    order is a sharp line (resolution 1 / revs_per_window) at every speed, where time windows
    smear it (0.05 revolutions in 10 ms at 5 Hz). Orders are kept up to ``max_order`` or the
    time-domain Nyquist limit at the top speed, whichever is lower. Returns (window speeds
    [Hz], orders, amplitude (n_windows, n_orders)).
    """
    from ..core.order_tracking import order_map as angle_order_map
    top = 0.5 / (t[1] - t[0]) / float(np.max(speed))
    return angle_order_map(t, speed, signal, revs_per_window=revs_per_window,
                           samples_per_rev=256, max_order=min(max_order, 0.999 * top))


def _plot(speed, rms, steady, waterfall, path, show):
    if show:          # a window: pyplot, with the user's backend
        import matplotlib.pyplot as plt
        fig = plt.figure(figsize=(13, 4.2))
    else:
        from ..plot.results import new_figure
        fig = new_figure((13, 4.2))
    ax, ax2 = fig.subplots(1, 2)
    ws, orders, amp = waterfall
    level = 20 * np.log10(np.maximum(amp.T, amp.max() * 1e-5))
    mesh = ax2.pcolormesh(ws, orders, level, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax2, label="mesh force amplitude [dB re 1 N]")
    ax2.set_xlabel("pinion speed [Hz]")
    ax2.set_ylabel("order (multiples of the pinion speed)")
    ax2.set_title("order map of the run-up (angle-domain resampling)")
    ax.semilogy(speed, rms, label="FMU run-up (10 ms windows)")
    ax.semilogy(speed, steady, "--", label="harmonic balance, steady state")
    ax.set_xlabel("pinion speed [Hz]")
    ax.set_ylabel("dynamic mesh force r.m.s. [N]")
    ax.set_title("Configuration 1, case I, c_d = 1e-4 s")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    if show:
        plt.show()

