"""gearbox: linear vibration of multi-mesh transmissions of external, rigid gears.

Implements Vinayak, Singh & Padmanabhan, J. Sound Vib. 185(1), 1-32 (1995): rigid 6-DOF gears,
mesh stiffness distributed along the contact line, Euler-beam shafts on bearings, LTI modes and
LTV forced response by multi-term harmonic balance, verified by shooting and time integration.
"""
from importlib.metadata import PackageNotFoundError, version as _version

from .core.errors import GearboxError, LogError, SolverError, SpecError

try:
    __version__ = _version("gearbox")
except PackageNotFoundError:  # running from a source tree or inside an FMU
    __version__ = "0.1.0"

__all__ = ["GearboxError", "SpecError", "SolverError", "LogError", "__version__"]
