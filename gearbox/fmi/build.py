"""Build the gearbox FMI 2.0 co-simulation FMU (``Gearbox.fmu``) from ``fmu_src/gearbox_fmu.py``.

The FMU's ``resources/`` receives the ``gearbox`` package (so the FMU runs the code it was built
from), the chosen transmission description as ``gearbox_fmu_description.toml`` with any
excitation table it references, and ``gearbox_fmu.json``: the description's label and SHA-256
and its gear and mesh names, which fix the FMU's variables (:mod:`gearbox.fmi.variables`).
The build runs pythonfmu's ``FmuBuilder`` in a child process (it imports the slave script and
edits ``sys.path``) with ``canGetAndSetFMUstate``, ``canSerializeFMUstate`` and
``needsExecutionTool=false``; the slave is staged under the unique module name
``gearbox_fmu_slave`` because all pythonfmu FMUs of a process share ``sys.modules``.

The slave script ships with the source tree (like the signal source of :mod:`gearbox.fmi.cosim`),
not with an installed wheel.
"""
from __future__ import annotations

import datetime
import hashlib
import json
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

from ..core.errors import GearboxError, Problem, SpecError
from ..io.description_file import description_text, parse_text, text_hash
from .source_files import SOURCES

__all__ = ["GEARBOX_FMU_SCRIPT", "MODULE_NAME", "BUILD_INFO", "DESCRIPTION_FILE", "build_fmu",
           "fmu_sha256", "write_build_info", "model_identifier"]

GEARBOX_FMU_SCRIPT = SOURCES / "gearbox_fmu.py"
MODULE_NAME = "gearbox_fmu_slave"
BUILD_INFO = "gearbox_fmu.json"
DESCRIPTION_FILE = "gearbox_fmu_description.toml"
DEFAULT_DESCRIPTION = "embedded:config1"

_BUILD_CODE = """\
import sys
from pythonfmu import FmuBuilder
path = FmuBuilder.build_FMU(sys.argv[1], dest=sys.argv[2], project_files=sys.argv[3:],
                            canGetAndSetFMUstate=True, canSerializeFMUstate=True,
                            needsExecutionTool=False)
print(path)
"""


def fmu_sha256(path) -> str:
    """SHA-256 of an .fmu file (as recorded in run logs)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _excitation_files(text: str, label: str) -> list[tuple[Path, str]]:
    """(source file, relative path) of every excitation table a description references."""
    data = tomllib.loads(text)
    base = Path(label).resolve().parent if not label.startswith("embedded:") else None
    out, problems = [], []
    for k, mesh in enumerate(data.get("meshes", [])):
        name = (mesh.get("excitation") or {}).get("file")
        if name is None:
            continue
        rel = Path(name)
        if rel.is_absolute() or ".." in rel.parts or base is None:
            problems.append(Problem(f"meshes[{k}].excitation.file", "must be a path relative "
                                    "to the description's folder, inside it, to ship in the FMU",
                                    name))
            continue
        if not (base / rel).is_file():
            problems.append(Problem(f"meshes[{k}].excitation.file", "no such file", str(base / rel)))
            continue
        out.append((base / rel, rel.as_posix()))
    if problems:
        raise SpecError(problems)
    return out


def write_build_info(folder, description: str | Path = DEFAULT_DESCRIPTION) -> dict:
    """Write ``gearbox_fmu.json`` and the description into ``folder`` (an FMU's resources).

    The description is validated and assembled here, so a broken one fails the build rather
    than the first simulation. Returns the build info (label, SHA-256, gear and mesh names).
    """
    from ..core.version import VERSION
    from ..model.settings import build

    text, label = description_text(description)
    tx = parse_text(text, label)
    build(tx, base_dir=None if label.startswith("embedded:") else str(Path(label).resolve().parent))
    info = {"label": label if label.startswith("embedded:") else Path(label).name,
            "description_file": DESCRIPTION_FILE, "description_sha256": text_hash(text),
            "gear_names": list(tx.gear_names), "mesh_names": [m.name for m in tx.meshes],
            "gearbox_version": VERSION,
            "built_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    folder = Path(folder)
    (folder / BUILD_INFO).write_text(json.dumps(info, indent=1), encoding="utf-8")
    (folder / DESCRIPTION_FILE).write_text(text, encoding="utf-8")
    return info


def model_identifier(description: str | Path = DEFAULT_DESCRIPTION) -> str:
    """The FMU's modelIdentifier (and file name) for a description: ``Gearbox`` for the
    embedded default, ``Gearbox_<name>`` (the description's ``name``, made a C identifier)
    otherwise, so FMUs of different trains do not collide in one system simulation."""
    import re
    text, label = description_text(description)
    if label == DEFAULT_DESCRIPTION:
        return "Gearbox"
    name = re.sub(r"\W", "_", parse_text(text, label).name or Path(label).stem, flags=re.ASCII)
    return f"Gearbox_{name}".rstrip("_")


def build_fmu(dest="dist", description: str | Path = DEFAULT_DESCRIPTION,
              timeout: float = 180.0) -> Path:
    """Build ``<model identifier>.fmu`` (:func:`model_identifier`: ``Gearbox.fmu`` for the
    embedded default) for a transmission description.

    Parameters
    ----------
    dest : path-like
        Folder that receives ``Gearbox.fmu`` (created if missing; an existing FMU is replaced).
    description : str or path-like
        ``"embedded:config1"`` (default, the paper's configuration 1), another embedded name, or
        a TOML file. It is validated and assembled once here, so a broken description fails the
        build, not the first simulation.
    timeout : float
        Seconds before the child build process is abandoned.

    Returns
    -------
    Path
        The FMU file.

    Raises
    ------
    SpecError
        Invalid description (every problem listed).
    GearboxError
        The slave script is missing (not a source tree) or the build failed.
    """
    if not GEARBOX_FMU_SCRIPT.is_file():
        raise GearboxError(f"FMU slave script not found at {GEARBOX_FMU_SCRIPT}: the installation "
                           "is incomplete (reinstall gearbox)")
    text, label = description_text(description)
    tables = _excitation_files(text, label)
    dest = Path(dest).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    package = Path(__file__).resolve().parents[1]      # the gearbox package
    with tempfile.TemporaryDirectory(prefix="gearbox_fmu_build_") as work:
        stage = Path(work)
        script = stage / f"{MODULE_NAME}.py"
        shutil.copy2(GEARBOX_FMU_SCRIPT, script)
        ident = model_identifier(description)
        if ident != "Gearbox":
            # pythonfmu names the FMU and its modelIdentifier after the slave class
            script.write_text(script.read_text(encoding="utf-8").replace(
                "class Gearbox(Fmi2Slave):", f"class {ident}(Fmi2Slave):"), encoding="utf-8")
        shutil.copytree(package, stage / "gearbox",
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        write_build_info(stage, description)
        files = [stage / "gearbox", stage / BUILD_INFO, stage / DESCRIPTION_FILE]
        for source, rel in tables:
            # pythonfmu copies project files flat into resources/: keep only top-level tables
            if "/" in rel:
                raise SpecError([Problem("excitation.file", "tables shipped in the FMU must sit "
                                         "next to the description", rel)])
            shutil.copy2(source, stage / rel)
            files.append(stage / rel)
        # the build instantiates the slave with resources = the script's folder, so the build
        # info sits next to the staged script
        completed = subprocess.run([sys.executable, "-c", _BUILD_CODE, str(script), str(dest),
                                    *map(str, files)], cwd=work, capture_output=True, text=True,
                                   timeout=timeout)
    if completed.returncode != 0:
        tail = "\n".join((completed.stdout + completed.stderr).strip().splitlines()[-30:])
        raise GearboxError(f"building the gearbox FMU failed:\n{tail}")
    fmu = dest / f"{ident}.fmu"
    if not fmu.is_file():
        raise GearboxError(f"the build printed no FMU at {fmu}:\n{completed.stdout}")
    from .native import install_native_layer
    return install_native_layer(fmu)
