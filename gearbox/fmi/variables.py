"""Names, units and order of the gearbox FMU's variables, from a train's gear and mesh names.

One naming for every path (FMU, scripts, MCAP logs, replay): the DOF names of the library
(``pinion.x`` ... ``pinion.theta_z``, see :func:`gearbox.model.assembly.dof_names`) are the FMU's
displacement outputs, ``pinion.x_dot`` ... their velocities, and so on. The slave registers the
variables in the order of :func:`fmu_variables`; hosts must still read value references from the
model description (``modelDescription.xml``), never from this order.

Pure Python (no numpy, no pythonfmu): the slave and host-side code both import it.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DOF_LABELS", "FmuVariable", "PARAMETERS", "fmu_variables", "input_names",
           "output_names", "displacement_names", "velocity_names", "parameter"]

#: The 6 DOFs of a rigid gear, in the library's order (docs/model.md §1).
DOF_LABELS = ("x", "y", "z", "theta_x", "theta_y", "theta_z")
_DOF_UNITS = ("m", "m", "m", "rad", "rad", "rad")


@dataclass(frozen=True)
class FmuVariable:
    """One FMI scalar variable of the gearbox FMU.

    Attributes
    ----------
    name : str
        Structured name (``pinion.theta_z``, ``mesh.dte``, ``speed``).
    type : {"Real", "Integer", "Boolean", "String"}
    causality : {"input", "output", "parameter"}
    unit : str
        SI unit ("" for dimensionless or text).
    description : str
    start : float | int | bool | str | None
        Start value of inputs and parameters.
    """

    name: str
    type: str
    causality: str
    unit: str
    description: str
    start: object = None


#: Parameters, all fixed after initialisation: (name, type, start, unit, description).
PARAMETERS = (
    ("description", "String", None, "",
     "transmission description: the build-time one (its label, default), 'embedded:configN' "
     "or a TOML file path; must have the build-time gear and mesh names"),
    ("damping", "Real", -1.0, "s",
     "mesh damping c_d of every mesh (eq. 21); negative keeps the description's"),
    ("model", "String", "LTV", "", "LTV (periodic mesh stiffness) or LTI (mean stiffness)"),
    ("case", "String", "", "",
     "'' uses the description's excitation; I, II, III or IV the paper's Table 5 case"),
    ("mode", "String", "transient", "",
     "transient (time integration) or steady_state (harmonic balance at the current speed, "
     "sampled at the current reference angle)"),
    ("method", "String", "fast", "", "time integrator: fast (exponential collocation) or rk45"),
    ("max_step", "Real", 1e-4, "s", "largest internal step of the integrator"),
    ("rtol", "Real", 1e-8, "", "relative tolerance of rk45 (unused by fast)"),
    ("ste_mode", "String", "add", "",
     "add: STE inputs add to the model's STE; replace: they replace it"),
    ("n_mesh_harmonics", "Integer", 8, "", "steady_state: mesh harmonics n_m of eq. 38"),
    ("n_shaft_harmonics", "Integer", 0, "",
     "steady_state: shaft harmonics n_s of eq. 38 (raise it when the excitation has shaft "
     "orders; the cost grows fast)"),
    ("log_path", "String", "", "", "MCAP log of the run ('' = no log)"),
    ("start", "String", "rest", "",
     "transient initial state: rest, static (static deflection at the start angle) or steady "
     "(harmonic-balance steady state at the speed input at initialisation)"),
    ("log_overwrite", "Boolean", False, "",
     "replace an existing file at log_path that this instance did not create (a symbolic "
     "link at log_path is never followed)"),
    ("gyroscopic", "String", "", "",
     "'' the model's rule (on for timoshenko shafts, off for massless ones), on or off: the "
     "gyroscopic term of the spinning gears and shafts"),
    ("shaft_cutoff_hz", "Real", 20000.0, "Hz",
     "timoshenko shafts: fixed-interface shaft modes below this frequency are kept by the "
     "Craig-Bampton reduction (internal states, not outputs); 0 none, inf all"),
)


def parameter(name: str) -> tuple:
    """The :data:`PARAMETERS` row called ``name``."""
    for row in PARAMETERS:
        if row[0] == name:
            return row
    raise KeyError(f"no FMU parameter {name!r}; known: {[r[0] for r in PARAMETERS]}")


def displacement_names(gear_names) -> list[str]:
    """``<gear>.x`` ... ``<gear>.theta_z`` for every gear: the library's DOF names."""
    return [f"{g}.{d}" for g in gear_names for d in DOF_LABELS]


def velocity_names(gear_names) -> list[str]:
    """``<gear>.x_dot`` ... ``<gear>.theta_z_dot`` for every gear."""
    return [f"{g}.{d}_dot" for g in gear_names for d in DOF_LABELS]


def input_names(gear_names, mesh_names) -> list[str]:
    """``speed``, then ``<gear>.torque`` per gear, then ``<mesh>.ste`` per mesh."""
    return (["speed"] + [f"{g}.torque" for g in gear_names]
            + [f"{m}.ste" for m in mesh_names])


def output_names(gear_names, mesh_names) -> list[str]:
    """``theta``, displacements, velocities, then ``<mesh>.dte`` and ``<mesh>.force`` per mesh."""
    return (["theta"] + displacement_names(gear_names) + velocity_names(gear_names)
            + [f"{m}.{k}" for m in mesh_names for k in ("dte", "force")])


def fmu_variables(gear_names, mesh_names, description_default: str) -> list[FmuVariable]:
    """Every variable of the FMU in registration order: inputs, outputs, parameters.

    Parameters
    ----------
    gear_names, mesh_names : sequence of str
        As in the transmission description (and ``LTVSystem.gear_names``, mesh names).
    description_default : str
        Start value of the ``description`` parameter (the build-time description's label).
    """
    gear_names, mesh_names = list(gear_names), list(mesh_names)
    clash = set(gear_names) & set(mesh_names)
    if clash:
        raise ValueError(f"gear and mesh names must differ for FMU variable names: {sorted(clash)}")
    out = [FmuVariable("speed", "Real", "input", "Hz",
                       "reference-gear speed, held over each communication step", 0.0)]
    out += [FmuVariable(f"{g}.torque", "Real", "input", "N.m",
                        f"torque pulsation on gear {g} about its shaft axis z", 0.0)
            for g in gear_names]
    out += [FmuVariable(f"{m}.ste", "Real", "input", "m",
                        f"STE of mesh {m} along its line of action (positive compresses)", 0.0)
            for m in mesh_names]
    out.append(FmuVariable("theta", "Real", "output", "rad",
                           "reference-gear angle, integral of the speed"))
    for g in gear_names:
        out += [FmuVariable(f"{g}.{d}", "Real", "output", u, f"displacement {d} of gear {g}")
                for d, u in zip(DOF_LABELS, _DOF_UNITS)]
    for g in gear_names:
        out += [FmuVariable(f"{g}.{d}_dot", "Real", "output", f"{u}/s",
                            f"velocity {d} of gear {g}") for d, u in zip(DOF_LABELS, _DOF_UNITS)]
    for m in mesh_names:
        out.append(FmuVariable(f"{m}.dte", "Real", "output", "m",
                               f"dynamic transmission error of mesh {m} (w0 q - e)"))
        out.append(FmuVariable(f"{m}.force", "Real", "output", "N",
                               f"dynamic mesh force of mesh {m}"))
    for name, kind, start, unit, text in PARAMETERS:
        out.append(FmuVariable(name, kind, "parameter", unit, text,
                               description_default if name == "description" else start))
    return out
