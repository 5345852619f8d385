"""Reading transmission descriptions from TOML files or text (I/O only; the rules live in
:mod:`gearbox.model.validation`).

The embedded default is the paper's configuration 1 (``gearbox/data/config1.toml``), so the
CLI, the FMU and replays work without any file of the user's.
"""
from __future__ import annotations

import hashlib
import tomllib
from importlib import resources
from pathlib import Path

from ..core.errors import Problem, SpecError
from ..model.description import Transmission
from ..model.validation import transmission_from_dict

EMBEDDED = ("config1", "config2", "config3")
DEFAULT = "config1"


def embedded_text(name: str = DEFAULT) -> str:
    """TOML text of an embedded description (``config1`` = the paper's gear pair)."""
    if name not in EMBEDDED:
        raise SpecError([Problem("description", "unknown embedded description (known: "
                                 + ", ".join(EMBEDDED) + ")", name)])
    return resources.files("gearbox").joinpath("data", f"{name}.toml").read_text(encoding="utf-8")


def description_text(source: str | Path) -> tuple[str, str]:
    """(TOML text, label) of a file path or an embedded name ("config1", "embedded:config1")."""
    s = str(source)
    name = s.split(":", 1)[1] if s.startswith("embedded:") else s
    if name in EMBEDDED and not Path(s).exists():
        return embedded_text(name), f"embedded:{name}"
    p = Path(s)
    if not p.is_file():
        raise SpecError([Problem("description", "no such file (nor an embedded name: "
                                 + ", ".join(EMBEDDED) + ")", s)])
    try:
        return p.read_text(encoding="utf-8"), str(p)
    except (OSError, UnicodeDecodeError) as err:
        raise SpecError([Problem("description", f"cannot read file: {err}", s)]) from None


def base_dir_of(label: str) -> str | None:
    """The folder that relative excitation ``file`` names resolve against: the folder of the
    description file ``label`` (None for embedded descriptions and texts: the working folder)."""
    if label.startswith("embedded:") or label.startswith("<"):
        return None
    p = Path(label)
    return str(p.resolve().parent) if p.is_file() else None


def parse_text(text: str, label: str = "<text>", base_dir: str | None = None) -> Transmission:
    """Validate a TOML text into a Transmission; TOML syntax errors name line and column.

    Excitation tables (``file = ...``) are read here, relative to ``base_dir``, or, when it is
    None, to the folder of the file ``label`` names (:func:`base_dir_of`).
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SpecError([Problem(label, "is not valid TOML", str(err))]) from None
    except (UnicodeError, ValueError) as err:          # e.g. lone surrogates
        raise SpecError([Problem(label, "is not valid TOML text", str(err))]) from None
    return transmission_from_dict(data, base_dir=base_dir if base_dir is not None
                                  else base_dir_of(label))


def load(source: str | Path = DEFAULT) -> Transmission:
    """Load and validate a description from a path or an embedded name; excitation tables are
    read relative to the description's folder."""
    text, label = description_text(source)
    return parse_text(text, label)


def text_hash(text: str) -> str:
    """SHA-256 of the exact description text (recorded in logs and the FMU)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()
