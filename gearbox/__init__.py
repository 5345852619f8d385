"""gearbox: linear vibration of multi-mesh transmissions of external, rigid gears.

Implements Vinayak, Singh & Padmanabhan, J. Sound Vib. 185(1), 1-32 (1995): rigid 6-DOF gears,
mesh stiffness distributed along the contact line, Euler-beam shafts on bearings, LTI modes and
LTV forced response by multi-term harmonic balance, verified by shooting and time integration.

The public Python API (a worked example is in docs/python_api.md)::

    import gearbox as gb
    tx = gb.load_description("config1")                  # or a TOML file of your own
    modes = gb.modal_analysis(tx)                         # eq. 30, the paper's §4
    settings = gb.ModelSettings(model="LTV", case="I")
    steady = gb.steady_state(tx, settings, speed_hz=30.0)  # harmonic balance, eqs. 31-37
    result = gb.speed_map(tx, settings, gb.speed_grid(1, 1800, 400), ["pinion.y"])
    result.plot()

Stages, lowest first (each a sub-package; a module imports only from its own stage or lower):
``core`` (errors, Fourier series) <- ``excitation`` (mesh functions) <- ``model`` (description,
validation, kinematics, assembly, the LTV system) <- ``transient`` (time steppers) <- ``solve``
(modes, harmonic balance, shooting, stability, speed maps) <- ``io`` (descriptions, MCAP logs,
replay) <- ``fmi`` (the FMU) <- ``cli``, ``reports``; ``plot`` draws.
"""
from .core.errors import GearboxError, LogError, SolverError, SpecError
from .core.version import VERSION as __version__
from .io.description_file import load as load_description
from .io.description_file import parse_text as parse_description
from .io.replay import ReplayReport, replay
from .io.run_read import Run, load_run
from .io.runlog import TransientLog, log_speed_map, log_steady_state, simulate
from .model.description import Bearing, Gear, GearSeat, Mesh, Shaft, Transmission
from .model.settings import ModelSettings
from .model.settings import build as build_system
from .model.system import LTVSystem
from .solve.harmonic_sets import HarmonicSet, SteadyState, paper_harmonic_set
from .solve.modal_result import ModalResult
from .solve.modes import modal_analysis
from .solve.shooting import periodic_solution
from .solve.speed_map import (SpeedMapResult, speed_grid, speed_map, speed_map_of_system,
                              steady_state)
from .transient.methods import METHODS, create_stepper
from .transient.step_io import StepInputs, StepOutputs
from .transient.stepper import Stepper

__all__ = [
    # errors
    "GearboxError", "SpecError", "SolverError", "LogError",
    # descriptions and the equations of motion
    "load_description", "parse_description", "Transmission", "Gear", "Shaft", "Bearing",
    "GearSeat", "Mesh", "ModelSettings", "build_system", "LTVSystem",
    # analyses
    "modal_analysis", "ModalResult", "HarmonicSet", "paper_harmonic_set", "SteadyState",
    "steady_state", "speed_map", "speed_map_of_system", "SpeedMapResult", "periodic_solution",
    "speed_grid",
    # time integration
    "create_stepper", "METHODS", "Stepper", "StepInputs", "StepOutputs",
    # run logs
    "TransientLog", "simulate", "log_steady_state", "log_speed_map", "load_run", "Run",
    "replay", "ReplayReport",
    "__version__",
]

