"""Where the FMUs' sources are: fmu_src/ of the source tree, installed with the package as the
package data ``gearbox.fmi.sources`` (slave scripts, the native layer's C sources)."""
import importlib.util
from pathlib import Path

SOURCES = Path(importlib.util.find_spec("gearbox.fmi.sources").submodule_search_locations[0])
