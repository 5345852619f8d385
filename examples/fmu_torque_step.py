"""Torque step on the pinion of configuration 1 through the gearbox FMU (fmpy + signal source).

The output gear is free, so a pinion torque step T accelerates the whole train (the rigid mode
the stepper integrates as it is) and, once the torsion/mesh transient has decayed, the mesh
carries the constant force that accelerates the gear's inertia. With the mesh acting at the
moment arms r1, r2 (and bearings stiff in bending), rigid-body dynamics give the closed form

    F = T / r1 * (J2 / r2**2) / (J1 / r1**2 + J2 / r2**2),

and theta_z of the pinion grows as T / (2 (J1 + J2 r1**2 / r2**2)) t**2 after the step. The
LTI model (mean stiffness, no STE) isolates this response.

    python examples/fmu_torque_step.py [--quick] [--show] [--out DIR]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

TORQUE = 1.0        # step height [N m]
STEP_TIME = 0.005   # [s]
STEP = 1e-4         # communication step [s]


def run(out_dir, show: bool = False, quick: bool = False, fmu=None) -> dict:
    """Run the step; returns arrays, the settled mesh force and its closed form."""
    from gearbox.fmi.build import build_fmu
    from gearbox.fmi.cosim import build_signal_source_fmu, run_with_fmpy
    from gearbox.io import description_file as description_io
    from gearbox.model import settings as model

    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    fmu = Path(fmu) if fmu else build_fmu(out)
    duration = 0.05 if quick else 0.2
    fmus = {"drive": build_signal_source_fmu(out), "gearbox": fmu}
    parameters = {("drive", "torque_waveform"): 2, ("drive", "torque_amplitude"): TORQUE,
                  ("drive", "torque_start_time"): STEP_TIME, ("drive", "speed_offset"): 30.0,
                  ("gearbox", "model"): "LTI", ("gearbox", "damping"): 1e-4}
    result = run_with_fmpy(fmus, [("drive", "speed", "gearbox", "speed"),
                                  ("drive", "torque", "gearbox", "pinion.torque")], parameters,
                           [("gearbox", "mesh.force"), ("gearbox", "mesh.dte"),
                            ("gearbox", "pinion.theta_z")], STEP, duration)
    t, force = result["time"], result["gearbox.mesh.force"]
    tx = description_io.load("config1")
    system = model.build(tx, model.ModelSettings(model="LTI", damping=1e-4))
    r1, r2 = tx.gear("pinion").base_radius, tx.gear("gear").base_radius
    J1 = system.M[system.dof_index("pinion.theta_z")][system.dof_index("pinion.theta_z")]
    J2 = system.M[system.dof_index("gear.theta_z")][system.dof_index("gear.theta_z")]
    expected = TORQUE / r1 * (J2 / r2 ** 2) / (J1 / r1 ** 2 + J2 / r2 ** 2)
    settled = t > STEP_TIME + 0.6 * (duration - STEP_TIME)
    measured = float(np.mean(force[settled]))
    figure = out / "fmu_torque_step.png"
    _plot(t, force, expected, figure, show)
    print(f"torque step {TORQUE:g} N m on the pinion: settled mesh force {measured:.5f} N, "
          f"closed form {expected:.5f} N\n  plot: {figure}")
    return {"time": t, "force": force, "theta_z": result["gearbox.pinion.theta_z"],
            "settled_force": measured, "expected_force": expected,
            "inertia": (J1, J2), "radii": (r1, r2), "plot": figure, "fmu": fmu}


def _plot(t, force, expected, path, show):
    import matplotlib
    if not show:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t * 1e3, force, label="FMU mesh force")
    ax.axhline(expected, ls="--", color="k", label="rigid-body closed form")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("dynamic mesh force [N]")
    ax.set_title("Configuration 1, LTI: 1 N m pinion torque step, free output")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    if show:
        plt.show()
    plt.close(fig)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/fmu_torque_step")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--show", action="store_true")
    args = parser.parse_args()
    run(args.out, show=args.show, quick=args.quick)
