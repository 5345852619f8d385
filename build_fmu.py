"""Build dist/Gearbox.fmu, the FMI 2.0 co-simulation FMU of the gearbox library.

    python build_fmu.py                          # the paper's configuration 1 (embedded)
    python build_fmu.py --description my.toml    # another transmission description
    python build_fmu.py --dest build             # another output folder

The description, the gearbox package and the slave ship inside the FMU (see docs/fmu.md).
"""
from __future__ import annotations

import argparse
import sys

try:
    import pythonfmu  # noqa: F401 - the build needs it; say so here rather than half-way

    from gearbox.cli.main import print_problems
    from gearbox.core.errors import GearboxError, SpecError
    from gearbox.fmi.build import DEFAULT_DESCRIPTION, build_fmu, fmu_sha256
except ModuleNotFoundError as missing:
    # a Python without the project's dependencies: say what to run instead of a traceback
    sys.exit(f"build_fmu.py: this Python ({sys.executable}) lacks {missing.name!r}, which "
             "the FMU build needs.\nRun, in this folder:\n    make install\n    "
             ".venv/bin/python build_fmu.py\n(or: python -m pip install -e . in the Python "
             "you want to use)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--description", default=DEFAULT_DESCRIPTION,
                        help="TOML file or embedded name (default: embedded:config1)")
    parser.add_argument("--dest", default="dist", help="output folder (default: dist)")
    args = parser.parse_args(argv)
    try:
        fmu = build_fmu(args.dest, args.description)
    except SpecError as err:
        print_problems("build_fmu", err)
        return 2
    except GearboxError as err:
        print(f"build_fmu: {err}", file=sys.stderr)
        return 1
    print(f"{fmu}  sha256 {fmu_sha256(fmu)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
