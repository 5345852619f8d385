"""The native FMI 2.0 layer of the gearbox FMUs: compile it and put it into a built FMU.

pythonfmu writes the model description and the slave's ``resources/``; its prebuilt binary is
replaced by ``fmu_src/native/gearbox_fmi2.c``, compiled here with the system C compiler (``cc``,
or ``$CC``) against the headers of the building interpreter, which needs no Python in the host
process, no ``LD_PRELOAD`` and finalises safely (see docs/fmu.md, "The native layer"). Next to it
the FMU receives ``resources/gearbox_fmi2_bridge.py`` (the FMI state machine and checks) and
``resources/gearbox_fmi2.cfg``: the interpreter the FMU runs with when the host has none, as
recorded at build time (Python version, shared libpython, executable, ``sys.path`` of an
isolated start of the building interpreter), the GUID, and the slave's module and class.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from ..core.errors import GearboxError
from .source_files import SOURCES

__all__ = ["NATIVE_DIR", "CONFIG_FILE", "BRIDGE_FILE", "compile_native", "python_config",
           "install_native_layer"]

NATIVE_DIR = SOURCES / "native"     # fmu_src/native, installed with the package
SOURCE = NATIVE_DIR / "gearbox_fmi2.c"
CONFIG_FILE = "gearbox_fmi2.cfg"
BRIDGE_FILE = "gearbox_fmi2_bridge.py"
PLATFORM = "linux64"


def python_config() -> dict:
    """The interpreter an FMU built now runs with in a host without Python.

    ``paths`` is ``sys.path`` of ``python -I`` (isolated: no PYTHONPATH, no user site, no
    current folder): the standard library and the environment's site-packages.
    """
    done = subprocess.run([sys.executable, "-I", "-c", "import sys; print('\\n'.join(sys.path))"],
                          capture_output=True, text=True, timeout=60)
    if done.returncode != 0:
        raise GearboxError(f"cannot read sys.path of {sys.executable}: {done.stderr.strip()}")
    paths = [p for p in done.stdout.splitlines() if p and Path(p).exists()]
    # the interpreter's own shared library; a statically linked interpreter may still have the
    # distribution's libpython of the same version next to it (Debian: package libpython3.X)
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    names = [sysconfig.get_config_var("INSTSONAME"), f"libpython{version}.so.1.0"]
    folders = [sysconfig.get_config_var("LIBDIR"),
               f"/usr/lib/{sysconfig.get_config_var('MULTIARCH') or 'x86_64-linux-gnu'}"]
    candidates = [Path(f) / n for f in folders if f for n in names if n and n.endswith(".0")]
    libpython = next((str(c) for c in candidates if c.is_file()), "")
    return {"python_version": version,
            "libpython": libpython, "executable": sys.executable, "paths": paths}


def compile_native(out: Path, timeout: float = 120.0) -> Path:
    """Compile the native layer into the shared library ``out``; check it needs no Python symbol."""
    if not SOURCE.is_file():
        raise GearboxError(f"native FMI layer not found at {SOURCE}; it ships with the source "
                           "tree, not with an installed wheel")
    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").is_file():
        raise GearboxError(f"Python.h not found in {include}: building the FMU needs the headers "
                           f"of Python {sys.version.split()[0]} (Debian: apt-get install "
                           f"python3-dev)")
    compiler = os.environ.get("CC", "cc")
    if shutil.which(compiler) is None:
        raise GearboxError(f"C compiler {compiler!r} not found: building the FMU needs one "
                           "(Debian: apt-get install gcc), or set CC")
    command = [compiler, "-shared", "-fPIC", "-O2", "-std=gnu11", "-fvisibility=hidden",
               "-I", include, "-I", str(NATIVE_DIR), "-o", str(out), str(SOURCE),
               "-ldl", "-lpthread"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
    if done.returncode != 0:
        raise GearboxError("compiling the native FMI layer failed:\n" + " ".join(command) + "\n"
                           + done.stderr.strip()[-3000:])
    nm = shutil.which("nm")
    if nm is not None:
        listed = subprocess.run([nm, "-D", "--undefined-only", str(out)], capture_output=True,
                                text=True, timeout=60).stdout.split()
        python = sorted({s for s in listed if s.startswith(("Py", "_Py"))})
        if python:
            raise GearboxError(f"the native FMI layer references Python symbols {python}; it "
                               "must resolve them at run time")
    return out


def _config_text(guid: str, module: str, cls: str, config: dict) -> str:
    lines = ["# Read by binaries/linux64/*.so (fmu_src/native/gearbox_fmi2.c) at fmi2Instantiate.",
             "# When the host process has no Python, libpython and sys.path come from here",
             "# (overridden by GEARBOX_FMU_LIBPYTHON and GEARBOX_FMU_PYTHONPATH).",
             f"python_version={config['python_version']}", f"libpython={config['libpython']}",
             f"executable={config['executable']}", f"guid={guid}", f"module={module}",
             f"class={cls}", f"bridge={BRIDGE_FILE}"]
    lines += [f"path={path}" for path in config["paths"] if "\n" not in path]
    return "\n".join(lines) + "\n"


def install_native_layer(fmu) -> Path:
    """Replace a pythonfmu FMU's binaries by the native layer (in place); returns the FMU path."""
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as z:
        entries = {i.filename: z.read(i) for i in z.infolist() if not i.is_dir()}
    root = ET.fromstring(entries["modelDescription.xml"])
    cs = root.find("CoSimulation")
    if cs is None:
        raise GearboxError(f"{fmu} is not a co-simulation FMU")
    model_identifier, guid = cs.get("modelIdentifier"), root.get("guid")
    module = entries["resources/slavemodule.txt"].decode().strip()
    with tempfile.TemporaryDirectory(prefix="gearbox_fmi2_") as work:
        library = compile_native(Path(work) / f"{model_identifier}.so")
        text = _config_text(guid, module, model_identifier, python_config())
        staged = Path(work) / "out.fmu"
        with zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as z:
            for name, data in entries.items():
                if name.startswith("binaries/"):
                    continue   # pythonfmu's prebuilt wrappers (linux64 and win64)
                z.writestr(name, data)
            z.write(library, f"binaries/{PLATFORM}/{model_identifier}.so")
            z.write(NATIVE_DIR / BRIDGE_FILE, f"resources/{BRIDGE_FILE}")
            z.writestr(f"resources/{CONFIG_FILE}", text)
        shutil.move(str(staged), fmu)
    return fmu
