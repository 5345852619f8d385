"""Mesh deflection per unit STE against frequency, through the gearbox FMU's STE input.

The FMU runs configuration 1 as an LTI model with ``ste_mode = "replace"``: the mesh's STE is
exactly the ``mesh.ste`` input, a sine of amplitude 1 um from the signal-source FMU (its
``torque`` channel, connected to ``mesh.ste``). After the transient the mesh deflection
w0 q = dte + e (the dynamic factor's numerator: |w0 q / e| is 1 for a rigid mount, large at
resonance) is a sine at the same frequency; its amplitude is compared with the receptance of
the mean system,

    q = (K - w^2 M + i w C)^-1 W^T S [e, 0]

solved here directly (no stepper). The input is held over each communication step (zero-order
hold), which scales a sine's fundamental by sinc(w h / 2) and delays it by h/2; the comparison
includes that factor. The deflection is rebuilt from the outputs as dte(t_k+1) + e held over
the step ending there (the source's output at t_k), since ``mesh.dte`` subtracts the held STE.
The resonance is the 656 Hz torsion/mesh mode (docs/model.md §7).

    python examples/fmu_ste_study.py [--quick] [--show] [--out DIR]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

AMPLITUDE = 1e-6    # STE amplitude [m]
STEP = 2e-5         # communication step [s]
DURATION = 0.04     # per frequency [s]; the transient (c_d = 1e-4 s) decays in ~10 ms


def receptance_deflection(system, frequency_hz: float) -> float:
    """|w0 q| per unit STE amplitude of the mean system at one frequency [m/m]."""
    mesh = system.meshes[0]
    w = 2 * np.pi * frequency_hz
    force = mesh.W.T @ mesh.S_mean()[:, 0]           # eq. (11) per unit e
    q = np.linalg.solve(system.mean_stiffness() - w ** 2 * system.M
                        + 1j * w * system.mean_damping(), force)
    return float(abs(mesh.W[0] @ q))


def _amplitude(t, y, frequency_hz) -> float:
    """Least-squares sine amplitude at a known frequency."""
    w = 2 * np.pi * frequency_hz
    basis = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t)])
    c = np.linalg.lstsq(basis, y, rcond=None)[0]
    return float(np.hypot(c[0], c[1]))


def run(out_dir, show: bool = False, quick: bool = False, fmu=None) -> dict:
    """Sweep the STE frequency; returns frequencies, FMU and receptance deflection ratios."""
    from gearbox.fmi.build import build_fmu
    from gearbox.fmi.cosim import build_signal_source_fmu, run_with_fmpy
    from gearbox.io import description_file as description_io
    from gearbox.model import settings as model

    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    fmu = Path(fmu) if fmu else build_fmu(out)
    source = build_signal_source_fmu(out)
    frequencies = np.array([400.0, 656.0, 900.0] if quick else
                           [200, 300, 400, 500, 560, 600, 630, 656, 680, 720, 800, 1000, 1300])
    system = model.build(description_io.load("config1"), model.ModelSettings(model="LTI",
                                                                              damping=1e-4))
    measured, expected = [], []
    for f in frequencies:
        parameters = {("drive", "torque_waveform"): 3, ("drive", "torque_amplitude"): AMPLITUDE,
                      ("drive", "torque_frequency"): float(f), ("drive", "speed_offset"): 30.0,
                      ("gearbox", "model"): "LTI", ("gearbox", "damping"): 1e-4,
                      ("gearbox", "ste_mode"): "replace"}
        result = run_with_fmpy({"drive": source, "gearbox": fmu},
                               [("drive", "speed", "gearbox", "speed"),
                                ("drive", "torque", "gearbox", "mesh.ste")],
                               parameters, [("drive", "torque"), ("gearbox", "mesh.dte")],
                               STEP, DURATION)
        t = result["time"][1:]
        deflection = result["gearbox.mesh.dte"][1:] + result["drive.torque"][:-1]
        late = t > DURATION / 2
        measured.append(_amplitude(t[late], deflection[late], f) / AMPLITUDE)
        hold = np.sinc(f * STEP)                      # numpy sinc(x) = sin(pi x)/(pi x)
        expected.append(receptance_deflection(system, f) * hold)
    measured, expected = np.array(measured), np.array(expected)
    figure = out / "fmu_ste_study.png"
    _plot(frequencies, measured, expected, figure, show)
    print("STE frequency [Hz], mesh deflection per STE: FMU vs receptance")
    for f, a, b in zip(frequencies, measured, expected):
        print(f"  {f:7.1f}  {a:9.5f}  {b:9.5f}")
    print(f"  plot: {figure}")
    return {"frequencies_hz": frequencies, "fmu_deflection_per_ste": measured,
            "receptance_deflection_per_ste": expected, "plot": figure, "fmu": fmu}


def _plot(frequencies, measured, expected, path, show):
    import matplotlib
    if not show:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(frequencies, measured, "o", label="FMU (STE input, fmpy)")
    ax.semilogy(frequencies, expected, "-", label="receptance of the mean system")
    ax.set_xlabel("STE frequency [Hz]")
    ax.set_ylabel("mesh deflection per STE, |w0 q / e|")
    ax.set_title("Configuration 1, LTI, c_d = 1e-4 s")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    if show:
        plt.show()
    plt.close(fig)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/fmu_ste_study")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--show", action="store_true")
    args = parser.parse_args()
    run(args.out, show=args.show, quick=args.quick)
