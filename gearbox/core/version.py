"""The installed version of gearbox (what logs, FMUs and ``--version`` record)."""
from importlib.metadata import PackageNotFoundError, version

try:
    VERSION = version("gearbox")
except PackageNotFoundError:  # running from a source tree or inside an FMU
    VERSION = "0.1.0"
